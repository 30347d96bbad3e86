#pragma once
// One few-shot experiment (paper §IV-D): given the base policies, the policies the demonstrations
// of a new skill teach, the demonstrations and a held-out reference set of the skill, it finds the
// composition weights and scores every method against the reference:
//   vanilla composition   the priors only, weights found by the weight search
//   trained on the demos  a policy trained from scratch on the demos (the paper's baseline)
//   fine-tuned            a base policy fine-tuned on the demos
//   DSE                   the priors and the few-shot member, weights found by the weight search
//   bound                 DSE's members with the weights the same search finds against the
//                         reference itself: what these members can reach, reported only as a bound
//   oracles               DSE's members with the weights DSE's held-out objective (or the bound's,
//                         OracleForm) finds on an independent set of the skill that no member saw
//                         (`oracles`, optional): what a search of that form can find from that many
//                         trajectories when nothing is lost to cross-fitting; a diagnostic, never a
//                         method
// Scores are the policy-quality gate's (dse/pipeline/policy_quality.hpp: MMD^2_u-FK with its
// permutation p-value, roughness ratio, flange-path error) of `rollouts` samples drawn from the
// starts of the first `fresh` set (an independent set of the skill), and the MSE [rad^2] to the
// demonstrations of samples drawn from their own starts. Each `fresh` set scored against the
// reference is a draw of the floor, what a learner that samples the skill itself scores.
//
// What reaches which step, so that the reference never informs a fit:
//   search gamma  the median heuristic over the distinct pairs of the demos; every search uses it
//   search        SearchObjective below; the vanilla composition and DSE are searched alike
//   score gamma   the median heuristic over the distinct pairs of the reference, one for all methods
//   bound         searched against the reference on another noise tape, then scored as the others
//
// Sampling is DDPM over every training step (fixed_small) or DDIM over fewer steps, with x0
// clipped to +-clip in the model's space. Every noise tape is seeded from options.seed and its
// purpose (FewShotTape), so a result is a deterministic function of its inputs; every method is
// scored on the same tape (common random numbers), so their differences are paired.

#include <chrono>
#include <cmath>
#include <concepts>
#include <cstdint>
#include <limits>
#include <ostream>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "dse/ceres/weight_search.hpp"
#include "dse/data/normalizer.hpp"
#include "dse/data/trajectory_dataset.hpp"
#include "dse/diffusion/any_score_model.hpp"
#include "dse/diffusion/composition.hpp"
#include "dse/diffusion/corrector.hpp"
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
#include "dse/pipeline/policy_quality.hpp"
#include "dse/search/composed_mmd_objective.hpp"
#include "dse/search/mean_objective.hpp"

namespace dse {

struct NamedPolicy {
  std::string name;
  AnyScoreModel<float> model;
};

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

// One fold of the held-out search: the few-shot member's recipe applied to the demonstrations
// less `held_out` (indices into them).
struct CrossFitFold {
  AnyScoreModel<float> few_shot;
  std::vector<Index> held_out;
};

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

// The purposes of the noise tapes, each seeded apart (fewShotTapeSeed).
enum class FewShotTape : std::uint64_t {
  kVanillaSearch = 1,
  kDseSearch,
  kBoundSearch,
  kRescore,  // the searches' costs again, at the weights found
  kScore,    // every method's scoring rollouts
  kReplay,   // rollouts from the demonstrations' own starts (the MSE)
  kPriorScore,
  kStepScore,    // the fine-tuned policy's step-count search (dse/pipeline/few_shot_members.hpp)
  kMemberCheck,  // DSE's weights against its member alone
  kOracleSearch,
};

// The tape seed of `purpose`, part `part` (a fold of the held-out search), for options.seed `seed`.
[[nodiscard]] inline std::uint64_t fewShotTapeSeed(std::uint64_t seed, FewShotTape purpose, std::uint64_t part = 0) {
  return seed * 1'000'000 + static_cast<std::uint64_t>(purpose) * 10'000 + part;
}

struct MethodResult {
  static constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  std::string name;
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

// Chain: any double-precision chain with control-point Jacobians (the search's gradient) and a
// tip (the quality gate's flange paths), e.g. SerialChain<double>.
template <class Chain>
requires DifferentiableKinematicChain<Chain> && ManipulatorChain<Chain> && std::same_as<typename Chain::Scalar, double>
class FewShotExperiment {
 public:
  using Kernel = RationalQuadraticKernel<double>;
  using Objective = ComposedMmdObjective<float, Chain, Kernel>;
  using HeldOutObjective = ComposedMmdObjective<float, Chain, Kernel, GroupedMmdFkObjective<Kernel>>;

  // The chain must outlive the experiment; the schedule is the members' (it sets the plan).
  // InvalidArgument for bad options.
  template <NoiseSchedule S>
  FewShotExperiment(const Chain& chain, Normalizer normalizer, const S& schedule, FewShotOptions options)
      : chain_(&chain), normalizer_(std::move(normalizer)), options_(std::move(options)) {
    if (options_.rollouts < 2)
      throw InvalidArgument(formatMessage("FewShotExperiment: rollouts = ", options_.rollouts, " < 2"));
    if (options_.member_check_tapes < 1)
      throw InvalidArgument(
          formatMessage("FewShotExperiment: member_check_tapes = ", options_.member_check_tapes, " < 1"));
    if (options_.screen_priors < 0)
      throw InvalidArgument(formatMessage("FewShotExperiment: screen_priors = ", options_.screen_priors, " < 0"));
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

  // Each prior alone, scored on every demonstration (it saw none): the held-out objective at its
  // vertex. The lowest is the closest prior.
  [[nodiscard]] std::vector<double> priorScores(const std::vector<NamedPolicy>& priors, const TrajectoryDataset& demos,
                                                double gamma) const {
    std::vector<double> scores;
    for (std::size_t i = 0; i < priors.size(); ++i)
      scores.push_back(heldOutScore({priors[i].model}, Eigen::VectorXd::Ones(1), demos, allIndices(demos.count()),
                                    gamma, fewShotTapeSeed(options_.seed, FewShotTape::kPriorScore, i)));
    return scores;
  }

  // The experiment on one skill; `reference` may be null (then the scores stay NaN, gamma is the
  // search gamma and there is no bound), `fresh` empty (the scoring rollouts then start from the
  // reference's starts, and there is no floor). Each `oracles` set (trajectories of the skill that
  // neither the demonstrations, the reference nor the fresh sets hold) gets an oracle, searched
  // in options().oracle_form on that set alone. Needs >= 2 demos;
  // kHeldOut needs folds that hold out every demonstration once. InvalidArgument /
  // DimensionMismatch for inputs that do not fit.
  FewShotResult run(const FewShotPolicies& policies, const TrajectoryDataset& demos, const TrajectoryDataset* reference,
                    std::span<const TrajectoryDataset> fresh = {},
                    std::span<const TrajectoryDataset> oracles = {}) const {
    const auto start = std::chrono::steady_clock::now();
    checkInputs(policies, demos, reference, fresh, oracles);
    FewShotResult result;
    result.objective = options_.objective;
    result.search_gamma = medianGamma(demos);
    result.gamma = reference ? medianGamma(*reference) : result.search_gamma;
    const PolicyQualityOptions scoring{.gamma = result.gamma};
    if (reference) result.floor = floorDraws(*reference, fresh, scoring);

    std::vector<NamedPolicy> screened;
    for (const std::size_t i : screenedPriors(policies.priors, demos, result.search_gamma))
      screened.push_back(policies.priors[i]);
    std::vector<AnyScoreModel<float>> priors, dse_members;
    std::vector<std::string> prior_names;
    for (const NamedPolicy& p : screened) priors.push_back(p.model), prior_names.push_back(p.name);
    dse_members = priors;
    dse_members.push_back(policies.member.model);

    MethodResult& vanilla = result.vanilla;
    vanilla.name = "Vanilla composition";
    vanilla.members = prior_names;
    MethodResult& dse = result.dse;
    dse.name = "Diffusion Score Equilibrium";
    dse.members = prior_names;
    dse.members.push_back(policies.member.name);
    const auto single = [](MethodResult& r, const char* name, const NamedPolicy& p) {
      r.name = name;
      r.members = {p.name};
      r.weights = Eigen::VectorXd::Ones(1);
    };
    single(result.trained, "Trained on the demos", policies.trained);
    single(result.fine_tuned, "Fine-tuned", policies.fine_tuned);

    const TrajectoryDataset* starts = fresh.empty() ? reference : &fresh.front();
    if (reference && options_.bound) {
      result.has_bound = true;
      result.bound.name = "Bound (weights searched on the reference)";
      result.bound.members = dse.members;
      search(result.bound, FewShotTape::kBoundSearch, [&](FewShotTape tape) {
        return marginalObjective(dse_members, *reference, result.gamma, options_.rollouts,
                                 fewShotTapeSeed(options_.seed, tape), *starts);
      });
    }

    const std::vector<Index> every = allIndices(demos.count());
    const double g = result.search_gamma;
    result.oracles.reserve(oracles.size());
    for (std::size_t k = 0; k < oracles.size(); ++k) {
      MethodResult& oracle = result.oracles.emplace_back();
      oracle.name = formatMessage("Oracle (", options_.oracle_form == OracleForm::kBound ? "the bound's" : "DSE's",
                                  " search on ", oracles[k].count(), " independent trajectories)");
      oracle.members = dse.members;
      const std::uint64_t part = k + 1;
      if (options_.oracle_form == OracleForm::kBound) {
        search(oracle, FewShotTape::kOracleSearch, [&](FewShotTape tape) {
          return marginalObjective(dse_members, oracles[k], result.gamma, options_.rollouts,
                                   fewShotTapeSeed(options_.seed, tape, part), *starts);
        });
      } else {
        search(oracle, FewShotTape::kOracleSearch, [&](FewShotTape tape) {
          return heldOutObjective(dse_members, oracles[k], allIndices(oracles[k].count()), g,
                                  fewShotTapeSeed(options_.seed, tape, part),
                                  options_.objective == SearchObjective::kHeldOutMarginal);
        });
      }
    }
    if (options_.objective != SearchObjective::kInSample) {
      const bool marginal = options_.objective == SearchObjective::kHeldOutMarginal;
      search(vanilla, FewShotTape::kVanillaSearch, [&](FewShotTape tape) {
        return heldOutObjective(priors, demos, every, g, fewShotTapeSeed(options_.seed, tape), marginal);
      });
      const auto dse_objective = [&](FewShotTape tape, std::uint64_t draw = 0) {
        std::vector<HeldOutObjective> parts;
        std::vector<double> sizes;
        for (std::size_t k = 0; k < policies.folds.size(); ++k) {
          std::vector<AnyScoreModel<float>> members = priors;
          members.push_back(policies.folds[k].few_shot);
          parts.push_back(heldOutObjective(members, demos, policies.folds[k].held_out, g,
                                           fewShotTapeSeed(options_.seed, tape, draw * policies.folds.size() + k),
                                           marginal));
          sizes.push_back(static_cast<double>(policies.folds[k].held_out.size()));
        }
        return MeanObjective<HeldOutObjective>(std::move(parts), std::move(sizes));
      };
      search(dse, FewShotTape::kDseSearch, dse_objective);
      if (options_.fold_size_correction) {
        correctForFoldSize(dse, policies.folds, demos.count());
        if (options_.log)
          *options_.log << "  fold-size correction m/n = " << dse.fold_size_ratio << ": weights "
                        << dse.weights.transpose() << "\n";
      }
      // Where the bound's weights stand in DSE's own objective: whether the search missed them or the
      // demonstrations cannot show their gain.
      if (result.has_bound)
        result.bound.held_out_cost = dse_objective(FewShotTape::kDseSearch).value(result.bound.weights);
      if (options_.check_against_member) {
        // The weights found against the member alone, on a tape neither has seen: a composition
        // that only fits the search's noise does not beat the member there.
        const Eigen::VectorXd vertex = Eigen::VectorXd::Unit(dse.weights.size(), dse.weights.size() - 1);
        dse.check_cost = dse.check_cost_member = 0.0;
        for (Index t = 0; t < options_.member_check_tapes; ++t) {
          auto check = dse_objective(FewShotTape::kMemberCheck, static_cast<std::uint64_t>(t));
          const double found = check.value(dse.weights), member = check.value(vertex);
          dse.check_cost += found / static_cast<double>(options_.member_check_tapes);
          dse.check_cost_member += member / static_cast<double>(options_.member_check_tapes);
          dse.took_member |= member <= found;
        }
        if (dse.took_member) dse.weights = vertex;
        if (options_.log)
          *options_.log << "  check on " << options_.member_check_tapes << " other tape(s): the weights found "
                        << dse.check_cost << ", the member alone " << dse.check_cost_member
                        << (dse.took_member ? ": DSE keeps the member alone\n" : "\n");
      }
    } else {
      search(vanilla, FewShotTape::kVanillaSearch, [&](FewShotTape tape) {
        return marginalObjective(priors, demos, g, options_.rollouts, fewShotTapeSeed(options_.seed, tape), demos);
      });
      // The paper's start: the priors' held-out scores (they saw no demonstration), the member as
      // much as the closest prior; never an in-sample score.
      WeightSearchOptions o = options_.search;
      if (o.initial_weights.empty()) {
        const std::vector<double> scores = priorScores(screened, demos, g);
        Eigen::VectorXd w(static_cast<Index>(scores.size()) + 1);
        for (std::size_t i = 0; i < scores.size(); ++i) w[static_cast<Index>(i)] = 1.0 / std::max(scores[i], 1e-6);
        w[w.size() - 1] = w.head(w.size() - 1).maxCoeff();
        o.initial_weights = {w / w.sum()};
      }
      search(
          dse, FewShotTape::kDseSearch,
          [&](FewShotTape tape) {
            return marginalObjective(dse_members, demos, g, options_.rollouts, fewShotTapeSeed(options_.seed, tape),
                                     demos);
          },
          &o);
    }
    const std::vector<AnyScoreModel<float>> trained{policies.trained.model}, tuned{policies.fine_tuned.model};
    std::vector<std::pair<MethodResult*, const std::vector<AnyScoreModel<float>>*>> scored{
        {&vanilla, &priors}, {&result.trained, &trained}, {&result.fine_tuned, &tuned}, {&dse, &dse_members}};
    if (result.has_bound) scored.emplace_back(&result.bound, &dse_members);
    for (MethodResult& o : result.oracles) scored.emplace_back(&o, &dse_members);
    for (const auto& [r, models] : scored) {
      if (reference) {
        r->rollouts = sample(*models, r->weights, starts ? *starts : *reference, options_.rollouts,
                             fewShotTapeSeed(options_.seed, FewShotTape::kScore));
        r->quality = assessPolicyQuality(*chain_, r->rollouts, reference->trajectories(), nullptr, scoring);
        r->mmd_fk = r->quality.mmd;
        r->start_offset = startOffset(r->rollouts, starts ? *starts : *reference);
      }
      r->replays =
          sample(*models, r->weights, demos, demos.count(), fewShotTapeSeed(options_.seed, FewShotTape::kReplay));
      if (!reference) r->rollouts = r->replays;
      r->mse = (r->replays - demos.trajectories()).squaredNorm() / static_cast<double>(demos.trajectories().size());
    }
    result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return result;
  }

 private:
  // The priors kept by options().screen_priors, in their order: every one, or the lowest scores.
  std::vector<std::size_t> screenedPriors(const std::vector<NamedPolicy>& priors, const TrajectoryDataset& demos,
                                          double gamma) const {
    std::vector<std::size_t> kept(priors.size());
    for (std::size_t i = 0; i < kept.size(); ++i) kept[i] = i;
    const auto K = static_cast<std::size_t>(options_.screen_priors);
    if (K == 0 || K >= priors.size()) return kept;
    const std::vector<double> scores = priorScores(priors, demos, gamma);
    std::stable_sort(kept.begin(), kept.end(), [&](std::size_t a, std::size_t b) { return scores[a] < scores[b]; });
    kept.resize(K);
    std::sort(kept.begin(), kept.end());
    if (options_.log) {
      *options_.log << "  screened " << K << " of " << priors.size() << " priors:";
      for (const std::size_t i : kept) *options_.log << " " << priors[i].name << " " << scores[i];
      *options_.log << "\n";
    }
    return kept;
  }
  static std::vector<Index> allIndices(Index n) {
    std::vector<Index> all(static_cast<std::size_t>(n));
    for (Index i = 0; i < n; ++i) all[static_cast<std::size_t>(i)] = i;
    return all;
  }
  // The priors' weights times the folds' mean share of the demonstrations (the fold sizes' weights).
  static void correctForFoldSize(MethodResult& r, const std::vector<CrossFitFold>& folds, Index n) {
    double held = 0.0;
    for (const CrossFitFold& f : folds)
      held += static_cast<double>(f.held_out.size()) * static_cast<double>(f.held_out.size());
    r.fold_size_ratio = 1.0 - held / (static_cast<double>(n) * static_cast<double>(n));
    const Index last = r.weights.size() - 1;
    r.weights.head(last) *= r.fold_size_ratio;
    r.weights[last] = 1.0 - r.weights.head(last).sum();
  }
  // Mean flange distance between rollout i's first waypoint and the first of starts' row i (cycled).
  double startOffset(const Batch<double>& rollouts, const TrajectoryDataset& starts) const {
    typename Chain::Data data = chain_->makeData();
    const Index n = chain_->dof();
    double sum = 0.0;
    for (Index i = 0; i < rollouts.rows(); ++i) {
      const Eigen::VectorXd q = rollouts.row(i).head(n).transpose();
      const Eigen::VectorXd s = starts.trajectories().row(i % starts.count()).head(n).transpose();
      const Eigen::Vector3d at = chain_->tipPose(data, q).translation();
      sum += (at - chain_->tipPose(data, s).translation()).norm();
    }
    return rollouts.rows() > 0 ? sum / static_cast<double>(rollouts.rows()) : MethodResult::kNaN;
  }
  static std::vector<Index> cycledStarts(const TrajectoryDataset& starts, Index count) {
    std::vector<Index> rows(static_cast<std::size_t>(count));
    for (Index i = 0; i < count; ++i) rows[static_cast<std::size_t>(i)] = i % starts.count();
    return rows;
  }

  void checkInputs(const FewShotPolicies& p, const TrajectoryDataset& demos, const TrajectoryDataset* reference,
                   std::span<const TrajectoryDataset> fresh, std::span<const TrajectoryDataset> oracles) const {
    constexpr const char* kWho = "FewShotExperiment::run";
    if (demos.count() < 2)
      throw InvalidArgument(formatMessage(kWho, ": ", demos.count(), " demonstrations; MMD^2_u needs >= 2"));
    if (p.priors.empty()) throw InvalidArgument(formatMessage(kWho, ": no prior policies"));
    const auto fits = [&](const TrajectoryDataset& set, const char* what) {
      if (set.dof() != chain_->dof() || set.horizon() != demos.horizon())
        throw DimensionMismatch(formatMessage(kWho, ": ", what, " are ", set.horizon(), " waypoints x ", set.dof(),
                                              " joints, the demonstrations ", demos.horizon(), " x ", chain_->dof()));
    };
    fits(demos, "the demonstrations");
    if (reference) fits(*reference, "the reference trajectories");
    for (const TrajectoryDataset& f : fresh) fits(f, "the fresh trajectories");
    if (!oracles.empty() && options_.oracle_form == OracleForm::kBound && !reference)
      throw InvalidArgument(formatMessage(kWho, ": an oracle in the bound's form needs a reference"));
    for (const TrajectoryDataset& o : oracles) {
      fits(o, "the oracle's trajectories");
      if (o.count() < 1) throw InvalidArgument(formatMessage(kWho, ": an oracle set of no trajectories"));
    }
    if (reference)
      for (const TrajectoryDataset& f : fresh)
        if (f.count() < 2) throw InvalidArgument(formatMessage(kWho, ": a fresh set of ", f.count(), " trajectories"));
    if (options_.objective == SearchObjective::kInSample) return;
    std::vector<int> held(static_cast<std::size_t>(demos.count()), 0);
    for (std::size_t k = 0; k < p.folds.size(); ++k)
      for (const Index j : p.folds[k].held_out) {
        if (j < 0 || j >= demos.count())
          throw InvalidArgument(
              formatMessage(kWho, ": fold ", k, " holds out demonstration ", j, " of ", demos.count()));
        ++held[static_cast<std::size_t>(j)];
      }
    for (std::size_t j = 0; j < held.size(); ++j)
      if (held[j] != 1)
        throw InvalidArgument(formatMessage(kWho,
                                            ": the held-out search needs every demonstration held out by one "
                                            "fold; demonstration ",
                                            j, " is held out by ", held[j]));
  }

  FloorDraws floorDraws(const TrajectoryDataset& reference, std::span<const TrajectoryDataset> fresh,
                        const PolicyQualityOptions& scoring) const {
    FloorDraws f;
    for (const TrajectoryDataset& set : fresh)
      f.draws.push_back(assessPolicyQuality(*chain_, set.trajectories(), reference.trajectories(), nullptr, scoring));
    if (f.draws.empty()) return f;
    double sum = 0.0;
    for (const PolicyQuality& q : f.draws) sum += q.mmd;
    f.mean = sum / static_cast<double>(f.draws.size());
    if (f.draws.size() < 2) return f;
    double ss = 0.0;
    for (const PolicyQuality& q : f.draws) ss += (q.mmd - f.mean) * (q.mmd - f.mean);
    f.sd = std::sqrt(ss / static_cast<double>(f.draws.size() - 1));
    return f;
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

  // Searches r's weights on the objective make(tape) and re-scores them on make(kRescore). One
  // member has nothing to search: its weight is 1.
  template <class Make>
  void search(MethodResult& r, FewShotTape tape, Make&& make, const WeightSearchOptions* options = nullptr) const {
    if (r.members.size() == 1) {
      r.weights = Eigen::VectorXd::Ones(1);
      return;
    }
    auto f = make(tape);
    const WeightSearchResult found = searchWeights(f, options ? *options : options_.search);
    r.weights = found.weights;
    r.search_cost = found.cost;
    r.best_start = found.best_start;
    r.best_initial = found.starts[found.best_start].initial;
    r.evaluations = found.evaluations;
    r.search_seconds = found.seconds;
    auto again = make(FewShotTape::kRescore);
    r.search_cost_fresh = again.value(r.weights);
    if (options_.log) {
      *options_.log << r.name << ": weights";
      for (Index i = 0; i < r.weights.size(); ++i)
        *options_.log << " " << r.members[static_cast<std::size_t>(i)] << " " << r.weights[i];
      *options_.log << "; " << searchObjectiveName(options_.objective) << " cost " << found.cost << " (another tape "
                    << r.search_cost_fresh << "; start " << found.best_start << " won; " << found.evaluations
                    << " evaluations, " << found.seconds << " s)\n";
    }
  }
  const Chain* chain_;
  Normalizer normalizer_;
  FewShotOptions options_;
  SamplingPlan plan_;
};

}  // namespace dse
