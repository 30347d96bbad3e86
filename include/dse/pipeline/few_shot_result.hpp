#pragma once
// What a few-shot experiment returns (dse/pipeline/few_shot_experiment.hpp): per method its
// members, weights, search figures, scores and rollouts; the floor's draws; the methods in table
// order.

#include <cstddef>
#include <limits>
#include <string>
#include <vector>

#include "dse/batch.hpp"
#include "dse/pipeline/few_shot_options.hpp"
#include "dse/pipeline/policy_quality.hpp"

namespace dse {

struct MethodResult {
  static constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  std::string name;
  // A short name to key files and groups on: vanilla, trained, fine-tuned, dse, bound, oracle-<k>
  // (k from 1, in the oracles' order).
  std::string id;
  std::vector<std::string> members;
  Eigen::VectorXd weights;
  // The weight search; NaN for a single policy.
  double search_cost = kNaN;        // the objective at the weights found, on the search's noise tape
  double search_cost_fresh = kNaN;  // the same objective at those weights, on another tape
  std::size_t best_start = 0;       // which of weightSearchStarts won
  Eigen::VectorXd best_initial;     // its initial weights
  long evaluations = 0;             // of the objective during the search
  double search_seconds = 0.0;
  // DSE's check against its member alone (FewShotOptions::check_against_member): the held-out cost
  // of the weights found and of the member's vertex, mean over the check's tapes, and whether the
  // vertex won.
  double check_cost = kNaN, check_cost_member = kNaN;
  bool took_member = false;
  double fold_size_ratio = 1.0;  // m / n of FewShotOptions::fold_size_correction (1: not applied)
  double held_out_cost = kNaN;   // the bound: DSE's held-out objective at its weights, on DSE's search tape
  // Against the reference (score gamma); NaN without one.
  double mmd_fk = kNaN;
  PolicyQuality quality;
  double mse = 0.0;  // to the demos, from their initial configurations [rad^2]
  // Mean distance of the flange at each scoring rollout's first waypoint from the flange at the
  // configuration it was conditioned on [m]: MMD-FK compares path distributions and cannot see a
  // policy that does not start where the robot is.
  double start_offset = kNaN;
  Batch<double> rollouts;  // joint space: rollouts x horizon * dof (from the scoring starts)
  Batch<double> replays;   // joint space: one per demo, from its initial configuration
};

// Independent sets of the skill scored against the reference: what a perfect learner scores.
struct FloorDraws {
  std::vector<PolicyQuality> draws;
  double mean = std::numeric_limits<double>::quiet_NaN();  // of their MMD-FK
  double sd = std::numeric_limits<double>::quiet_NaN();    // sample sd; NaN for fewer than 2 draws
};

struct FewShotResult {
  double search_gamma = 0.0;  // of the RQ kernel in the searches, 1/m^2 (from the demos)
  double gamma = 0.0;         // of the scores, 1/m^2 (from the reference; the demos without one)
  SearchObjective objective = SearchObjective::kHeldOut;
  FloorDraws floor;
  MethodResult vanilla, trained, fine_tuned, dse, bound;
  bool has_bound = false;
  std::vector<MethodResult> oracles;  // one per oracle set given to run, in its order
  double seconds = 0.0;

  // The methods in table order (vanilla, trained, fine-tuned, DSE), then the bound if searched,
  // then the oracles.
  [[nodiscard]] std::vector<const MethodResult*> methods() const {
    std::vector<const MethodResult*> all{&vanilla, &trained, &fine_tuned, &dse};
    if (has_bound) all.push_back(&bound);
    for (const MethodResult& o : oracles) all.push_back(&o);
    return all;
  }
};

}  // namespace dse
