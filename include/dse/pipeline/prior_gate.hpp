#pragma once
// The policy-quality gate of a prior of the library (dse/pipeline/policy_quality.hpp): its 50
// rollouts (sampled as the few-shot experiments sample) against 50 held-out trajectories of the
// prior, conditioned on the starts of another 50, which also give the floor. A few-shot comparison
// means nothing if the priors it composes fail it.

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

#include "dse/batch.hpp"
#include "dse/kinematics/fr3.hpp"
#include "dse/motion/demonstration_generator.hpp"
#include "dse/motion/skill_mixture.hpp"
#include "dse/pipeline/few_shot_experiment.hpp"
#include "dse/pipeline/policy_quality.hpp"
#include "dse/pipeline/prior_library.hpp"
#include "dse/pipeline/seed_plan.hpp"

namespace dse {

struct PriorGate {
  std::string name;
  PolicyQuality quality;
  Batch<double> data, rollouts;  // the prior's training data and its rollouts
};

// The held-out sets' and the tape's seeds are the plan's (FewShotSeedPlan::priorReference,
// priorFresh, priorGateTape of options.seed).
template <class Chain>
[[nodiscard]] PriorGate gatePrior(PriorLibrary& library, const Chain& chain, const std::string& name,
                                  const FewShotOptions& options) {
  const auto& names = library.allNames();
  const auto i = static_cast<std::uint64_t>(std::find(names.begin(), names.end(), name) - names.begin());
  DemonstrationOptions demo = library.options().demonstrations;
  demo.seed = FewShotSeedPlan::priorReference(i);
  const TrajectoryDataset reference = generateDemonstrations(chain, fr3ReadyPose(), mixtureByName(name), 50, demo);
  demo.seed = FewShotSeedPlan::priorFresh(i);
  const TrajectoryDataset fresh = generateDemonstrations(chain, fr3ReadyPose(), mixtureByName(name), 50, demo);
  const FewShotExperiment experiment(chain, library.normalizer(), library.schedule(), options);
  PriorGate gate{name, {}, library.data(name).trajectories(), {}};
  gate.rollouts = experiment.sample({library.policy(name)}, Eigen::VectorXd::Ones(1), fresh, 50,
                                    FewShotSeedPlan::priorGateTape(options.seed, i));
  gate.quality = assessPolicyQuality(chain, gate.rollouts, reference.trajectories(), &fresh.trajectories());
  return gate;
}

// The gates as a markdown table, with a note on how they were scored.
[[nodiscard]] inline std::string priorGateTable(const std::vector<PriorGate>& gates) {
  std::string md =
      "| prior | roughness ratio | path error [mm] (floor) | MMD-FK (floor) | p-value (floor) | gate |\n"
      "|---|---|---|---|---|---|\n";
  char row[256];
  for (const PriorGate& g : gates) {
    const PolicyQuality& q = g.quality;
    std::snprintf(row, sizeof row, "| %s | %.2f | %.1f (%.1f) | %.4f (%.4f) | %.3f (%.3f) | %s |\n", g.name.c_str(),
                  q.roughness_ratio, 1e3 * q.path_error, 1e3 * q.path_error_floor, q.mmd, q.mmd_floor, q.p_value,
                  q.p_value_floor, q.passes() ? "passes" : "FAILS");
    md += row;
  }
  return md +
         "\nEach prior's 50 rollouts (DDIM as the experiments) against 50 held-out trajectories of the prior, "
         "conditioned on the starts of another 50 held-out trajectories, which scored the same way give the "
         "floor. Gate: roughness ratio <= 3 and permutation p > 0.05 (1000 permutations).\n";
}

}  // namespace dse
