#pragma once
// One few-shot experiment (paper §IV-D): given the base policies, a policy trained on the few
// demonstrations of a new skill, the demonstrations and optionally a held-out reference set of
// the skill, it produces the three policies the paper compares and scores them:
//   vanilla composition   the priors only, weights found by minimising MMD-FK to the demos
//   fine-tuned policy     the demo policy alone
//   DSE                   priors + the demo policy, weights found the same way
// Each is scored against a held-out reference set of the skill by the policy-quality gate
// (dse/pipeline/policy_quality.hpp: MMD^2_u-FK with its permutation p-value, roughness ratio and
// flange-path error) of `rollouts` samples, and by the MSE [rad^2] to the demonstrations of samples
// drawn from the demonstrations' own initial configurations.
//
// What reaches which step, so that the held-out set never informs a fit:
//   search gamma   the median heuristic over the distinct pairs of the demos; both searches use it
//   DSE's search   with `folds`, cross-fitted: the mean over the folds of MMD-FK between the priors
//                  composed with the fold's few-shot policy and the demos that policy did not see
//                  (dse/search/mean_objective.hpp); the weights then serve the policy trained on all
//                  demos. Without folds, MMD-FK to the demos the few-shot member was trained on,
//                  as the paper: a member that reproduces its training demos wins that objective.
//   score gamma    the median heuristic over the distinct pairs of the reference, one for all methods
//   scoring starts the initial configurations of `fresh`, an independent set of the skill: rollouts
//                  conditioned on the reference's own starts would correlate the two samples and
//                  bias MMD^2_u low. `fresh` scored against the reference is the floor, what a
//                  perfect learner scores. Without `fresh`, the reference's starts (cycled).
//
// Sampling is DDPM over every training step (fixed_small) or DDIM over fewer steps, with x0
// clipped to +-clip in the model's space: near T the x0 estimate divides the noise prediction's error
// by sqrt(alphaBar) ~ 1e-3, and unclipped it throws samples far out of the data's range. Every
// noise tape is seeded from options.seed, so a result is a deterministic function of its inputs.

#include <chrono>
#include <cmath>
#include <concepts>
#include <cstdint>
#include <limits>
#include <ostream>
#include <string>
#include <utility>
#include <vector>

#include "dse/ceres/weight_search.hpp"
#include "dse/data/normalizer.hpp"
#include "dse/data/trajectory_dataset.hpp"
#include "dse/diffusion/any_score_model.hpp"
#include "dse/diffusion/sampling_plan.hpp"
#include "dse/error.hpp"
#include "dse/kinematics/kinematic_chain.hpp"
#include "dse/mmd/fk_features.hpp"
#include "dse/mmd/fk_kernel.hpp"
#include "dse/mmd/median_heuristic.hpp"
#include "dse/mmd/mmd.hpp"
#include "dse/mmd/rational_quadratic_kernel.hpp"
#include "dse/pipeline/policy_quality.hpp"
#include "dse/search/composed_mmd_objective.hpp"
#include "dse/search/mean_objective.hpp"

namespace dse {

struct NamedPolicy {
  std::string name;
  AnyScoreModel<float> model;
};

// One fold of DSE's cross-fitted search: a few-shot policy trained on the demos less `held_out`.
struct CrossFitFold {
  AnyScoreModel<float> few_shot;
  TrajectoryDataset held_out;  // >= 2 demos
};

struct FewShotOptions {
  Index rollouts = 50;  // samples per method and score (the paper's 50)
  // x0 clipping bound in the model's units (0 turns it off): standardised coefficients for the
  // pipeline's DCT basis, where +-4 bounds the data and tames the first steps' x0 estimates
  // (docs/reproduction.md); use 1 for the identity basis' min-max normalised waypoints.
  double clip = 4.0;
  // 0: DDPM over every training step (fixed_small); n > 0: DDIM (eta = 0) over n trailing steps,
  // T/n times cheaper for the search (Diffusion Policy deploys 8-step DDIM). On the CircleX prior
  // 10 DDIM steps matched 100 DDPM steps in MMD-FK to the training data (0.032 vs 0.052).
  int inference_steps = 10;
  WeightSearchOptions search{};  // starts, iterations, seed of the random starts
  std::uint64_t seed = 1;        // of every noise tape
  std::ostream* log = nullptr;   // search summaries
};

struct MethodResult {
  std::string name;
  std::vector<std::string> members;
  Eigen::VectorXd weights;
  double search_cost = std::numeric_limits<double>::quiet_NaN();  // MMD-FK to the demos
  long evaluations = 0;                                           // of the objective during the search
  double search_seconds = 0.0;
  double mmd_fk = std::numeric_limits<double>::quiet_NaN();  // against the reference; NaN without one
  PolicyQuality quality;                                     // against the reference (score gamma); NaNs without one
  double mse = 0.0;                                          // to the demos, from their initial configurations
  Batch<double> rollouts;  // joint space: rollouts x horizon * dof (from the scoring starts)
  Batch<double> replays;   // joint space: one per demo, from its initial configuration
};

struct FewShotResult {
  double search_gamma = 0.0;          // of the RQ kernel in the searches, 1/m^2 (from the demos)
  double gamma = 0.0;                 // of the scores, 1/m^2 (from the reference; the demos without one)
  PolicyQuality floor;                // `fresh` against the reference; NaNs without them
  std::vector<MethodResult> methods;  // vanilla, fine-tuned, DSE
  double seconds = 0.0;
};

// Chain: any double-precision chain with control-point Jacobians (the search's gradient) and a
// tip (the quality gate's flange paths), e.g. SerialChain<double>.
template <class Chain>
requires DifferentiableKinematicChain<Chain> && ManipulatorChain<Chain> && std::same_as<typename Chain::Scalar, double>
class FewShotExperiment {
 public:
  using Kernel = RationalQuadraticKernel<double>;
  using Objective = ComposedMmdObjective<float, Chain, Kernel>;

  // The chain must outlive the experiment; the schedule is the members' (it sets the plan).
  // InvalidArgument for bad options.
  template <NoiseSchedule S>
  FewShotExperiment(const Chain& chain, Normalizer normalizer, const S& schedule, FewShotOptions options)
      : chain_(&chain), normalizer_(std::move(normalizer)), options_(std::move(options)) {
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
  }

  [[nodiscard]] const SamplingPlan& plan() const { return plan_; }
  [[nodiscard]] const Normalizer& normalizer() const { return normalizer_; }

  // The median-heuristic gamma over the distinct pairs of a set of trajectories.
  [[nodiscard]] double medianGamma(const TrajectoryDataset& set) const {
    const FkFeatures f = computeFkFeatures(*chain_, set.trajectories(), set.horizon());
    return medianHeuristicGamma(f);
  }

  // MMD^2_u-FK against `target` of `count` samples of sum_i w_i members_i, conditioned on the
  // initial configurations of `starts` (the target's when null; cycled), drawn with the noise tape
  // of `seed`; the samples (joint space) into *samples when given.
  double composedMmd(const std::vector<AnyScoreModel<float>>& members, const Eigen::VectorXd& weights,
                     const TrajectoryDataset& target, double gamma, Index count, std::uint64_t seed,
                     Batch<double>* samples = nullptr, const TrajectoryDataset* starts = nullptr) const {
    Objective f = objective(members, target, gamma, count, seed, starts ? *starts : target);
    const double value = f.value(weights);
    if (samples) *samples = f.lastSamples();
    return value;
  }

  // The three methods on one skill; `reference` may be null (then the scores stay NaN and gamma
  // is the search gamma), and `fresh` too (see the header comment). Needs >= 2 demos.
  FewShotResult run(const std::vector<NamedPolicy>& priors, const NamedPolicy& few_shot, const TrajectoryDataset& demos,
                    const TrajectoryDataset* reference, const TrajectoryDataset* fresh = nullptr,
                    const std::vector<CrossFitFold>& folds = {}) const {
    const auto start = std::chrono::steady_clock::now();
    if (demos.count() < 2)
      throw InvalidArgument(
          formatMessage("FewShotExperiment::run: ", demos.count(), " demonstrations; MMD^2_u needs >= 2"));
    if (priors.empty()) throw InvalidArgument("FewShotExperiment::run: no prior policies");
    FewShotResult result;
    result.search_gamma = medianGamma(demos);
    result.gamma = reference ? medianGamma(*reference) : result.search_gamma;
    const PolicyQualityOptions scoring{.gamma = result.gamma};
    if (reference && fresh)
      result.floor = assessPolicyQuality(*chain_, fresh->trajectories(), reference->trajectories(), nullptr, scoring);
    std::vector<AnyScoreModel<float>> prior_models;
    std::vector<std::string> prior_names;
    for (const auto& p : priors) prior_models.push_back(p.model), prior_names.push_back(p.name);

    result.methods.resize(3);
    MethodResult& vanilla = result.methods[0];
    MethodResult& tuned = result.methods[1];
    MethodResult& dse = result.methods[2];
    vanilla.name = "Vanilla composition";
    vanilla.members = prior_names;
    tuned.name = "Fine-tuned policy";
    tuned.members = {few_shot.name};
    tuned.weights = Eigen::VectorXd::Ones(1);
    dse.name = "Diffusion Score Equilibrium";
    dse.members = prior_names;
    dse.members.push_back(few_shot.name);
    std::vector<AnyScoreModel<float>> dse_models = prior_models;
    dse_models.push_back(few_shot.model);

    {
      Objective f = objective(prior_models, demos, result.search_gamma, options_.rollouts, options_.seed + 20, demos);
      search(vanilla, f);
    }
    if (folds.empty()) {
      Objective f = objective(dse_models, demos, result.search_gamma, options_.rollouts, options_.seed + 20, demos);
      search(dse, f);
    } else {
      std::vector<Objective> parts;
      for (std::size_t k = 0; k < folds.size(); ++k) {
        std::vector<AnyScoreModel<float>> members = prior_models;
        members.push_back(folds[k].few_shot);
        parts.push_back(objective(members, folds[k].held_out, result.search_gamma, options_.rollouts,
                                  options_.seed + 20 + k, folds[k].held_out));
      }
      MeanObjective<Objective> f(std::move(parts));
      search(dse, f);
    }

    const std::vector<AnyScoreModel<float>> tuned_models{few_shot.model};
    const std::vector<AnyScoreModel<float>>* models[] = {&prior_models, &tuned_models, &dse_models};
    for (int m = 0; m < 3; ++m) {
      MethodResult& r = result.methods[static_cast<std::size_t>(m)];
      if (reference) {
        composedMmd(*models[m], r.weights, *reference, result.gamma, options_.rollouts, options_.seed + 30, &r.rollouts,
                    fresh);
        r.quality = assessPolicyQuality(*chain_, r.rollouts, reference->trajectories(), nullptr, scoring);
        r.mmd_fk = r.quality.mmd;
      }
      composedMmd(*models[m], r.weights, demos, result.gamma, demos.count(), options_.seed + 31, &r.replays);
      if (!reference) r.rollouts = r.replays;
      r.mse = (r.replays - demos.trajectories()).squaredNorm() / static_cast<double>(demos.trajectories().size());
    }
    result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return result;
  }

 private:
  Objective objective(const std::vector<AnyScoreModel<float>>& members, const TrajectoryDataset& target, double gamma,
                      Index count, std::uint64_t seed, const TrajectoryDataset& starts) const {
    if (target.dof() != chain_->dof())
      throw DimensionMismatch(
          formatMessage("FewShotExperiment: the target set has ", target.dof(), " joints, the chain ", chain_->dof()));
    const FkFeatures target_features = computeFkFeatures(*chain_, target.trajectories(), target.horizon());
    const FkKernel<Kernel> kernel(Kernel(gamma), target_features);
    ComposedSamplingSetup<float> setup;
    setup.members = members;
    setup.plan = plan_;
    setup.normalizer = normalizer_;
    setup.horizon = target.horizon();
    for (const auto& m : members)  // the objective checks that every member declares the same one
      if (const TemporalBasis* basis = m.declaredBasis()) {
        setup.basis = *basis;
        break;
      }
    Batch<double> obs(count, chain_->dof());
    for (Index i = 0; i < count; ++i)
      obs.row(i) = starts.trajectories().row(i % starts.count()).leftCols(chain_->dof());
    normalizer_.normalize<double>(obs);
    setup.observations = obs.cast<float>();
    setup.seed = seed;
    return Objective(std::move(setup), *chain_, MmdFkObjective<Kernel>(kernel, target_features.positions));
  }

  template <WeightObjective O>
  void search(MethodResult& r, O& f) const {
    const WeightSearchResult found = searchWeights(f, options_.search);
    r.weights = found.weights;
    r.search_cost = found.cost;
    r.evaluations = found.evaluations;
    r.search_seconds = found.seconds;
    if (options_.log) {
      *options_.log << r.name << ": weights";
      for (Index i = 0; i < r.weights.size(); ++i)
        *options_.log << " " << r.members[static_cast<std::size_t>(i)] << " " << r.weights[i];
      *options_.log << "; MMD-FK to the demos " << found.cost << " (" << found.evaluations << " evaluations, "
                    << found.seconds << " s)\n";
    }
  }

  const Chain* chain_;
  Normalizer normalizer_;
  FewShotOptions options_;
  SamplingPlan plan_;
};

}  // namespace dse
