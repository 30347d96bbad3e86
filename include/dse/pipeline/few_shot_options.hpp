#pragma once
// The options of a few-shot experiment (dse/pipeline/few_shot_experiment.hpp): what its weight
// searches minimise, the oracles' form, and the sampling, search and scoring settings.

#include <cstdint>
#include <ostream>

#include "dse/batch.hpp"
#include "dse/ceres/weight_search.hpp"
#include "dse/diffusion/corrector.hpp"

namespace dse {

// What the weight search minimises.
enum class SearchObjective {
  // Every demonstration, from its own start, against rollouts of a composition whose few-shot
  // member never saw it (the member of the fold that holds it out), by MMD^2_u-FK to that one
  // demonstration: the cross-validated kernel score of the composed conditional distribution,
  // stacking's criterion. The vanilla composition, whose members saw no demonstration, is scored
  // alike. DSE's default.
  kHeldOut,
  // As kHeldOut, but each demonstration's rollouts start from every demonstration's start (cycled),
  // not its own: the cross-validated kernel score of the composed marginal, the form of the
  // evaluation (rollouts from fresh starts against a reference set). The starts are inputs; no
  // fold's member is scored against a demonstration it saw.
  kHeldOutMarginal,
  // The paper's: MMD^2_u-FK of rollouts from the demonstrations' starts (cycled) to the
  // demonstrations the few-shot member was trained on. A member that reproduces them wins.
  kInSample,
};

[[nodiscard]] inline const char* searchObjectiveName(SearchObjective o) {
  switch (o) {
    case SearchObjective::kHeldOut:
      return "held-out";
    case SearchObjective::kHeldOutMarginal:
      return "held-out-marginal";
    case SearchObjective::kInSample:
      break;
  }
  return "in-sample";
}

// The objective of FewShotExperiment's oracles: DSE's held-out one (options.objective's form) on
// the oracle's set, or the bound's (MMD-FK of options.rollouts rollouts from the scoring starts
// against the whole set, at the score's gamma): searched on an independent set of the
// reference's size, the latter shows how much of the bound's gain is fitted to the reference.
enum class OracleForm { kDse, kBound };

struct FewShotOptions {
  Index rollouts = 50;  // samples per method and score (the paper's 50); also the search's budget
  // x0 clipping bound in the model's units (0 turns it off): standardised coefficients for the
  // pipeline's DCT basis (docs/reproduction.md); 1 for the identity basis' min-max waypoints.
  double clip = 4.0;
  // 0: DDPM over every training step (fixed_small); n > 0: DDIM (eta = 0) over n trailing steps.
  int inference_steps = 10;
  SearchObjective objective = SearchObjective::kHeldOut;
  bool bound = true;  // with a reference, search the bound
  // Held-out DSE: keep the member alone unless the weights found score below it on each of
  // member_check_tapes tapes of their own (FewShotTape::kMemberCheck).
  bool check_against_member = true;
  Index member_check_tapes = 3;
  // Held-out DSE: scale the priors' weights by the folds' share of the demonstrations, m / n (the
  // member's weight takes the rest). A fold's member saw m < n demonstrations, so its held-out
  // search gives the priors the weight an m-demo member needs; where the member's own error
  // dominates the priors' bias, that weight falls as 1 / m (docs/reproduction.md).
  bool fold_size_correction = true;
  OracleForm oracle_form = OracleForm::kDse;  // of the oracles given to run
  // A sparse search over a large library: keep only the screen_priors priors whose held-out score
  // alone, on every demonstration (priorScores: they saw none), is lowest, for every method that
  // composes priors (0: keep every prior). The searches' cost grows with the members.
  Index screen_priors = 0;
  WeightSearchOptions search{};  // starts, iterations, seed of the random starts
  // MCMC corrector of the rollouts that are scored and returned (dse/diffusion/corrector.hpp);
  // the weight searches sample without one (their gradient is the plain sampler's).
  CorrectorOptions corrector{};
  std::uint64_t seed = 1;       // of every noise tape
  std::ostream* log = nullptr;  // search summaries
};

}  // namespace dse
