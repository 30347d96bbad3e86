#pragma once
// How a few-shot experiment samples compositions and measures them: the sampling plan its options
// set (DDPM over every training step, or DDIM over fewer, x0 clipped), rollouts of a weighted
// composition from the starts of a set of trajectories, and the MMD-FK objectives of those
// rollouts that its weight searches minimise (against a whole set, or held out, each
// demonstration against its own rollouts). Every rollout is drawn from the noise tape of a given
// seed, so it is a deterministic function of its inputs.

#include <algorithm>
#include <cmath>
#include <concepts>
#include <cstdint>
#include <utility>
#include <vector>

#include "dse/data/normalizer.hpp"
#include "dse/data/trajectory_dataset.hpp"
#include "dse/diffusion/any_score_model.hpp"
#include "dse/diffusion/composition.hpp"
#include "dse/diffusion/noise_tape.hpp"
#include "dse/diffusion/sampler.hpp"
#include "dse/diffusion/sampling_plan.hpp"
#include "dse/error.hpp"
#include "dse/kinematics/kinematic_chain.hpp"
#include "dse/mmd/fk_features.hpp"
#include "dse/mmd/fk_kernel.hpp"
#include "dse/mmd/grouped_mmd.hpp"
#include "dse/mmd/median_heuristic.hpp"
#include "dse/mmd/mmd.hpp"
#include "dse/mmd/rational_quadratic_kernel.hpp"
#include "dse/pipeline/few_shot_options.hpp"
#include "dse/search/composed_mmd_objective.hpp"

namespace dse {

// Chain: any double-precision chain with control-point Jacobians (the objectives' gradient), e.g.
// SerialChain<double>.
template <class Chain>
requires DifferentiableKinematicChain<Chain> && std::same_as<typename Chain::Scalar, double>
class FewShotSampling {
 public:
  using Kernel = RationalQuadraticKernel<double>;
  using Objective = ComposedMmdObjective<float, Chain, Kernel>;
  using HeldOutObjective = ComposedMmdObjective<float, Chain, Kernel, GroupedMmdFkObjective<Kernel>>;

  // The chain must outlive this; the schedule is the members' (it sets the plan). InvalidArgument
  // for bad sampling options (rollouts, clip, inference_steps, corrector).
  template <NoiseSchedule S>
  FewShotSampling(const Chain& chain, Normalizer normalizer, const S& schedule, FewShotOptions options)
      : chain_(&chain), options_(std::move(options)), normalizer_(std::move(normalizer)) {
    if (options_.rollouts < 2)
      throw InvalidArgument(formatMessage("FewShotExperiment: rollouts = ", options_.rollouts, " < 2"));
    if (!(options_.clip >= 0.0) || !std::isfinite(options_.clip))
      throw InvalidArgument(formatMessage("FewShotExperiment: clip = ", options_.clip, " is not >= 0"));
    if (options_.inference_steps < 0 || options_.inference_steps > schedule.numTrainSteps())
      throw InvalidArgument(formatMessage("FewShotExperiment: inference_steps = ", options_.inference_steps,
                                          " is outside [0, T = ", schedule.numTrainSteps(), "]"));
    const SampleClipping clip{.enabled = options_.clip > 0.0, .lower = -options_.clip, .upper = options_.clip};
    plan_ = options_.inference_steps == 0 ? makeDdpmPlan(schedule, {.clip = clip})
                                          : makeDdimPlan(schedule, {.num_inference_steps = options_.inference_steps,
                                                                    .spacing = TimestepSpacing::kTrailing,
                                                                    .clip = clip});
    // The sampler's own checks of the corrector, now rather than at the first rollout (MALA needs
    // members that state their energy, which policies do not).
    SamplerOptions sampling;
    sampling.corrector = options_.corrector;
    (void)Sampler<DynamicComposition<float>>(plan_, sampling);
  }

  [[nodiscard]] const SamplingPlan& plan() const { return plan_; }
  [[nodiscard]] const Normalizer& normalizer() const { return normalizer_; }
  [[nodiscard]] const FewShotOptions& options() const { return options_; }

  // The median-heuristic gamma over the distinct pairs of a set of trajectories.
  [[nodiscard]] double medianGamma(const TrajectoryDataset& set) const {
    const FkFeatures f = computeFkFeatures(*chain_, set.trajectories(), set.horizon());
    return medianHeuristicGamma(f);
  }

  // Rollouts per held-out demonstration in the held-out objective: the search's budget of
  // options.rollouts samples spread over the n demonstrations, at least 2 (MMD^2_u needs two).
  [[nodiscard]] Index rolloutsPerDemo(Index n) const {
    return std::max<Index>(2, (options_.rollouts + n - 1) / std::max<Index>(n, 1));
  }

  // `count` samples of sum_i w_i members_i (joint space, count x horizon * dof), conditioned on the
  // initial configurations of `starts` (cycled), drawn with the noise tape of `seed` and
  // options().corrector.
  [[nodiscard]] Batch<double> sample(const std::vector<AnyScoreModel<float>>& members, const Eigen::VectorXd& weights,
                                     const TrajectoryDataset& starts, Index count, std::uint64_t seed) const {
    ComposedSamplingSetup<float> s = setup(members, starts, cycledStarts(starts, count), starts.horizon(), seed);
    const DynamicComposition<float> composition(s.members, weights);
    TemporalBasis basis = s.basis.empty() ? TemporalBasis::identity(s.horizon) : s.basis;
    if (composition.actionDim() != basis.numCoefficients() * chain_->dof())
      throw DimensionMismatch(formatMessage("FewShotExperiment::sample: action dimension ", composition.actionDim(),
                                            " is not ", basis.numCoefficients(), " coefficients x dof ",
                                            chain_->dof()));
    const NoiseTape<float> tape(s.plan, count, composition.actionDim(), seed);
    Batch<float> x(count, composition.actionDim());
    SamplerOptions sampling;
    sampling.corrector = options_.corrector;
    Sampler<DynamicComposition<float>>(s.plan, sampling).sample(composition, tape, s.observations, x);
    const Batch<double> coefficients = x.cast<double>();
    Batch<double> joints(count, s.horizon * chain_->dof());
    basis.decode<double>(coefficients, joints);
    normalizer_.denormalize<double>(joints);
    return joints;
  }

  // MMD^2_u-FK against `target` of `count` samples of sum_i w_i members_i from the starts of
  // `starts` (the target's when null; cycled), on the tape of `seed`; the samples (joint space)
  // into *samples when given. With options().corrector the samples are corrected ones.
  double composedMmd(const std::vector<AnyScoreModel<float>>& members, const Eigen::VectorXd& weights,
                     const TrajectoryDataset& target, double gamma, Index count, std::uint64_t seed,
                     Batch<double>* samples = nullptr, const TrajectoryDataset* starts = nullptr) const {
    if (options_.corrector.enabled()) {  // the objective samples without a corrector
      Batch<double> x = sample(members, weights, starts ? *starts : target, count, seed);
      const FkFeatures target_features = computeFkFeatures(*chain_, target.trajectories(), target.horizon());
      const MmdFkObjective<Kernel> mmd(FkKernel<Kernel>(Kernel(gamma), target_features), target_features.positions);
      const double value = mmd.value(computeFkFeatures(*chain_, x, target.horizon()).positions);
      if (samples) *samples = std::move(x);
      return value;
    }
    Objective f = marginalObjective(members, target, gamma, count, seed, starts ? *starts : target);
    const double value = f.value(weights);
    if (samples) *samples = f.lastSamples();
    return value;
  }

  // The held-out objective of `members` on the demonstrations `held_out` (indices into `demos`):
  // rolloutsPerDemo(demos.count()) rollouts from each one's start (`marginal`: from every
  // demonstration's start, cycled from its own), each group against its own demonstration; their
  // mean.
  [[nodiscard]] HeldOutObjective heldOutObjective(const std::vector<AnyScoreModel<float>>& members,
                                                  const TrajectoryDataset& demos, const std::vector<Index>& held_out,
                                                  double gamma, std::uint64_t seed, bool marginal = false) const {
    if (held_out.empty()) throw InvalidArgument("FewShotExperiment: a held-out objective of no demonstrations");
    const Index r = rolloutsPerDemo(demos.count());
    std::vector<Index> rows;
    std::vector<typename GroupedMmdFkObjective<Kernel>::Group> groups;
    const FkFeatures all = computeFkFeatures(*chain_, demos.trajectories(), demos.horizon());
    const FkKernel<Kernel> kernel(Kernel(gamma), all);
    for (const Index j : held_out) {
      if (j < 0 || j >= demos.count())
        throw InvalidArgument(formatMessage("FewShotExperiment: held-out index ", j, " is not a demonstration (0..",
                                            demos.count() - 1, ")"));
      for (Index a = 0; a < r; ++a) rows.push_back(marginal ? (j + a) % demos.count() : j);
      groups.push_back(
          {MmdFkObjective<Kernel>(kernel, all.positions.row(j)), r, 1.0 / static_cast<double>(held_out.size())});
    }
    ComposedSamplingSetup<float> s = setup(members, demos, rows, demos.horizon(), seed);
    return HeldOutObjective(std::move(s), *chain_, GroupedMmdFkObjective<Kernel>(std::move(groups)));
  }

  // The held-out score of `members` at `weights` on the demonstrations `held_out`.
  [[nodiscard]] double heldOutScore(const std::vector<AnyScoreModel<float>>& members, const Eigen::VectorXd& weights,
                                    const TrajectoryDataset& demos, const std::vector<Index>& held_out, double gamma,
                                    std::uint64_t seed) const {
    HeldOutObjective f = heldOutObjective(members, demos, held_out, gamma, seed);
    return f.value(weights);
  }

 protected:
  // MMD^2_u-FK of `count` rollouts from the starts of `starts` (cycled) against `target`.
  Objective marginalObjective(const std::vector<AnyScoreModel<float>>& members, const TrajectoryDataset& target,
                              double gamma, Index count, std::uint64_t seed, const TrajectoryDataset& starts) const {
    if (target.dof() != chain_->dof())
      throw DimensionMismatch(
          formatMessage("FewShotExperiment: the target set has ", target.dof(), " joints, the chain ", chain_->dof()));
    const FkFeatures target_features = computeFkFeatures(*chain_, target.trajectories(), target.horizon());
    const FkKernel<Kernel> kernel(Kernel(gamma), target_features);
    return Objective(setup(members, starts, cycledStarts(starts, count), target.horizon(), seed), *chain_,
                     MmdFkObjective<Kernel>(kernel, target_features.positions));
  }

  const Chain* chain_;
  FewShotOptions options_;

 private:
  static std::vector<Index> cycledStarts(const TrajectoryDataset& starts, Index count) {
    std::vector<Index> rows(static_cast<std::size_t>(count));
    for (Index i = 0; i < count; ++i) rows[static_cast<std::size_t>(i)] = i % starts.count();
    return rows;
  }

  // The sampling setup of `members` conditioned on the starts of `starts` rows `rows`, in order.
  ComposedSamplingSetup<float> setup(const std::vector<AnyScoreModel<float>>& members, const TrajectoryDataset& starts,
                                     const std::vector<Index>& rows, Index horizon, std::uint64_t seed) const {
    if (starts.dof() != chain_->dof())
      throw DimensionMismatch(
          formatMessage("FewShotExperiment: the starts have ", starts.dof(), " joints, the chain ", chain_->dof()));
    ComposedSamplingSetup<float> s;
    s.members = members;
    s.plan = plan_;
    s.normalizer = normalizer_;
    s.horizon = horizon;
    for (const auto& m : members)  // the objective checks that every member declares the same one
      if (const TemporalBasis* basis = m.declaredBasis()) {
        s.basis = *basis;
        break;
      }
    Batch<double> obs(static_cast<Index>(rows.size()), chain_->dof());
    for (std::size_t i = 0; i < rows.size(); ++i)
      obs.row(static_cast<Index>(i)) = starts.trajectories().row(rows[i]).leftCols(chain_->dof());
    normalizer_.normalize<double>(obs);
    s.observations = obs.cast<float>();
    s.seed = seed;
    return s;
  }

  Normalizer normalizer_;
  SamplingPlan plan_;
};

}  // namespace dse
