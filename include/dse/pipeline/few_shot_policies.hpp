#pragma once
// The policies a few-shot experiment composes and compares (dse/pipeline/few_shot_experiment.hpp):
// the priors, the two baselines, DSE's few-shot member and its cross-fitting folds.

#include <string>
#include <vector>

#include "dse/batch.hpp"
#include "dse/diffusion/any_score_model.hpp"

namespace dse {

struct NamedPolicy {
  std::string name;
  AnyScoreModel<float> model;
};

// One fold of the held-out search: the few-shot member's recipe applied to the demonstrations
// less `held_out` (indices into them).
struct CrossFitFold {
  AnyScoreModel<float> few_shot;
  std::vector<Index> held_out;
};

// The policies of one experiment.
struct FewShotPolicies {
  std::vector<NamedPolicy> priors;
  NamedPolicy trained;     // trained on the demonstrations from scratch
  NamedPolicy fine_tuned;  // a base policy fine-tuned on the demonstrations
  NamedPolicy member;      // DSE's few-shot member (often one of the two above)
  // kHeldOut: the member's recipe without each fold's demonstrations; every demonstration is held
  // out by exactly one fold.
  std::vector<CrossFitFold> folds;
};

}  // namespace dse
