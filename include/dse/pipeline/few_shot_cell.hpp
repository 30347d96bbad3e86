#pragma once
// One run of a few-shot cell (a skill, a demonstration count, a seed) as the paper's runs make it:
// its demonstrations, its experiment's and members' options seeded from the plan
// (FewShotSeedPlan), the policies it compares, its oracle sets, and a diagnosis of DSE's objective.

#include <algorithm>
#include <cstdint>
#include <string>
#include <vector>

#include "dse/batch.hpp"
#include "dse/data/trajectory_dataset.hpp"
#include "dse/error.hpp"
#include "dse/pipeline/few_shot_experiment.hpp"
#include "dse/pipeline/few_shot_members.hpp"
#include "dse/pipeline/few_shot_skills.hpp"
#include "dse/pipeline/seed_plan.hpp"

namespace dse {

// A seed's demonstrations are nested (the 5 are the first of the 15, which are the first of the
// 40); `label` names the cell's models in the cache.
struct FewShotCell {
  TrajectoryDataset demos;
  FewShotOptions experiment;
  FewShotMemberOptions members;
  std::string label;
};

// Skill `si` of the run (`skill`) at `count` demonstrations, seed `seed`, on the given options.
template <class Chain>
[[nodiscard]] FewShotCell fewShotCell(const Chain& chain, const FewShotSkill& s, std::size_t si, Index count, int seed,
                                      const FewShotOptions& options, const FewShotMemberOptions& members) {
  const Index most = *std::max_element(s.demo_counts.begin(), s.demo_counts.end());
  const TrajectoryDataset pool =
      fewShotSet(chain, s, most, FewShotSeedPlan::demos(si, static_cast<std::uint64_t>(seed)));
  std::vector<Index> first(static_cast<std::size_t>(count));
  for (Index i = 0; i < count; ++i) first[static_cast<std::size_t>(i)] = i;
  FewShotCell c{pool.select(first), options, members, formatMessage("fewshot-", s.name, "-", count, "-seed", seed)};
  const auto cell_seed = [&](auto f) {
    return f(si, static_cast<std::uint64_t>(count), static_cast<std::uint64_t>(seed));
  };
  c.experiment.seed = cell_seed(FewShotSeedPlan::experiment);
  c.experiment.search.seed = c.experiment.seed;
  c.members.trained.seed = cell_seed(FewShotSeedPlan::training);
  c.members.fine_tune.seed = c.members.trained.seed;
  return c;
}

// The policies of a cell, named as its tables name them.
[[nodiscard]] inline FewShotPolicies fewShotPolicies(const std::vector<NamedPolicy>& priors, const FewShotMembers& m,
                                                     const std::string& skill) {
  return {priors,
          {"trained on the demos", m.trained},
          {"fine-tuned " + m.base, m.fine_tuned},
          {skill + " demos (" + fewShotMemberName(m.member) + ")", m.memberPolicy()},
          m.crossFitFolds()};
}

// A cell's oracle sets, one per size: the first k trajectories of one set of the skill, drawn
// apart from every other set of the run (FewShotSeedPlan::oracle).
template <class Chain>
[[nodiscard]] std::vector<TrajectoryDataset> fewShotOracleSets(const Chain& chain, const FewShotSkill& s,
                                                               std::size_t si, int seed,
                                                               const std::vector<Index>& sizes) {
  std::vector<TrajectoryDataset> oracles;
  if (sizes.empty()) return oracles;
  const TrajectoryDataset oracle_pool = fewShotSet(chain, s, *std::max_element(sizes.begin(), sizes.end()),
                                                   FewShotSeedPlan::oracle(si, static_cast<std::uint64_t>(seed)));
  for (const Index k : sizes) {
    std::vector<Index> rows(static_cast<std::size_t>(k));
    for (Index i = 0; i < k; ++i) rows[static_cast<std::size_t>(i)] = i;
    oracles.push_back(oracle_pool.select(rows));
  }
  return oracles;
}

// DSE's objective, each reference trajectory from its own start against the member trained on
// every demo, at DSE's, the bound's and the member's weights: does the held-out form, given enough
// data, prefer the bound's weights?
struct ObjectiveDiagnosis {
  double dse = 0.0, bound = 0.0, member = 0.0;
};

template <class Chain>
[[nodiscard]] ObjectiveDiagnosis diagnoseObjective(const FewShotExperiment<Chain>& experiment,
                                                   const FewShotPolicies& policies, const TrajectoryDataset& reference,
                                                   const FewShotResult& result) {
  std::vector<AnyScoreModel<float>> all_members;
  for (const NamedPolicy& p : policies.priors) all_members.push_back(p.model);
  all_members.push_back(policies.member.model);
  std::vector<Index> every(static_cast<std::size_t>(reference.count()));
  for (Index i = 0; i < reference.count(); ++i) every[static_cast<std::size_t>(i)] = i;
  auto f = experiment.heldOutObjective(all_members, reference, every, result.gamma,
                                       FewShotSeedPlan::objectiveDiagnosisTape(experiment.options().seed));
  const Eigen::VectorXd vertex = Eigen::VectorXd::Unit(result.dse.weights.size(), result.dse.weights.size() - 1);
  return {f.value(result.dse.weights), f.value(result.bound.weights), f.value(vertex)};
}

}  // namespace dse
