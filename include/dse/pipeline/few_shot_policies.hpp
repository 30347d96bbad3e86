#pragma once
// The policies a few-shot experiment composes and compares (dse/pipeline/few_shot_experiment.hpp):
// the priors, the two baselines, DSE's few-shot member and its cross-fitting folds.

#include <algorithm>
#include <string>
#include <vector>

#include "dse/batch.hpp"
#include "dse/diffusion/any_score_model.hpp"
#include "dse/error.hpp"

namespace dse {

struct NamedPolicy {
  std::string name;
  AnyScoreModel<float> model;
};

// The models of `policies`, in their order.
[[nodiscard]] inline std::vector<AnyScoreModel<float>> modelsOf(const std::vector<NamedPolicy>& policies) {
  std::vector<AnyScoreModel<float>> models;
  for (const NamedPolicy& p : policies) models.push_back(p.model);
  return models;
}

// The policies of `names`, in that order; InvalidArgument naming `who` for a name none has.
[[nodiscard]] inline std::vector<NamedPolicy> policiesNamed(const std::vector<NamedPolicy>& policies,
                                                            const std::vector<std::string>& names, const char* who) {
  std::vector<NamedPolicy> out;
  for (const std::string& name : names) {
    const auto it =
        std::find_if(policies.begin(), policies.end(), [&](const NamedPolicy& p) { return p.name == name; });
    if (it == policies.end()) throw InvalidArgument(formatMessage(who, ": no policy is named '", name, "'"));
    out.push_back(*it);
  }
  return out;
}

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
