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

#include <algorithm>
#include <chrono>
#include <cmath>
#include <concepts>
#include <cstdint>
#include <ostream>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "dse/ceres/weight_search.hpp"
#include "dse/data/trajectory_dataset.hpp"
#include "dse/diffusion/any_score_model.hpp"
#include "dse/error.hpp"
#include "dse/kinematics/kinematic_chain.hpp"
#include "dse/pipeline/few_shot_options.hpp"
#include "dse/pipeline/few_shot_policies.hpp"
#include "dse/pipeline/few_shot_result.hpp"
#include "dse/pipeline/few_shot_sampling.hpp"
#include "dse/pipeline/few_shot_tape.hpp"
#include "dse/pipeline/policy_quality.hpp"
#include "dse/search/mean_objective.hpp"

namespace dse {

// Chain: any double-precision chain with control-point Jacobians (the search's gradient) and a
// tip (the quality gate's flange paths), e.g. SerialChain<double>. The sampling and the objectives
// (sample, composedMmd, heldOutObjective, ...) are FewShotSampling's.
template <class Chain>
requires DifferentiableKinematicChain<Chain> && ManipulatorChain<Chain> && std::same_as<typename Chain::Scalar, double>
class FewShotExperiment : public FewShotSampling<Chain> {
  using Sampling = FewShotSampling<Chain>;
  using Sampling::chain_;
  using Sampling::marginalObjective;
  using Sampling::options_;

 public:
  using HeldOutObjective = typename Sampling::HeldOutObjective;
  using Sampling::heldOutObjective;
  using Sampling::heldOutScore;
  using Sampling::medianGamma;
  using Sampling::rolloutsPerDemo;
  using Sampling::sample;

  // The chain must outlive the experiment; the schedule is the members' (it sets the plan).
  // InvalidArgument for bad options.
  template <NoiseSchedule S>
  FewShotExperiment(const Chain& chain, Normalizer normalizer, const S& schedule, FewShotOptions options)
      : Sampling(chain, std::move(normalizer), schedule, std::move(options)) {
    if (options_.member_check_tapes < 1)
      throw InvalidArgument(
          formatMessage("FewShotExperiment: member_check_tapes = ", options_.member_check_tapes, " < 1"));
    if (options_.screen_priors < 0)
      throw InvalidArgument(formatMessage("FewShotExperiment: screen_priors = ", options_.screen_priors, " < 0"));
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

  // The vanilla composition alone, as run() finds it: the priors screened as run() screens them
  // and their weights searched on run()'s tape, the summary on `log`. Needs no few-shot member, so
  // it can run beside their trainings; run() then takes it as it is. InvalidArgument for < 2 demos.
  [[nodiscard]] MethodResult vanillaComposition(const std::vector<NamedPolicy>& priors, const TrajectoryDataset& demos,
                                                std::ostream* log) const {
    if (demos.count() < 2)
      throw InvalidArgument(formatMessage("FewShotExperiment::vanillaComposition: ", demos.count(),
                                          " demonstrations; MMD^2_u needs >= 2"));
    if (priors.empty()) throw InvalidArgument("FewShotExperiment::vanillaComposition: no prior policies");
    const double g = medianGamma(demos);
    const std::vector<NamedPolicy> screened = screenedOf(priors, demos, g, log);
    MethodResult vanilla = vanillaMethod(screened);
    searchVanilla(vanilla, modelsOf(screened), demos, g, log);
    return vanilla;
  }

  // The experiment on one skill; `reference` may be null (then the scores stay NaN, gamma is the
  // search gamma and there is no bound), `fresh` empty (the scoring rollouts then start from the
  // reference's starts, and there is no floor). Each `oracles` set (trajectories of the skill that
  // neither the demonstrations, the reference nor the fresh sets hold) gets an oracle, searched
  // in options().oracle_form on that set alone. Needs >= 2 demos;
  // kHeldOut needs folds that hold out every demonstration once. `vanilla_found`, when given, is
  // vanillaComposition's of these priors and demos, taken as it is (InvalidArgument if it names a
  // prior `policies` lack); null: searched here. InvalidArgument / DimensionMismatch for inputs
  // that do not fit.
  FewShotResult run(const FewShotPolicies& policies, const TrajectoryDataset& demos, const TrajectoryDataset* reference,
                    std::span<const TrajectoryDataset> fresh = {}, std::span<const TrajectoryDataset> oracles = {},
                    const MethodResult* vanilla_found = nullptr) const {
    const auto start = std::chrono::steady_clock::now();
    checkInputs(policies, demos, reference, fresh, oracles);
    FewShotResult result;
    result.objective = options_.objective;
    result.search_gamma = medianGamma(demos);
    result.gamma = reference ? medianGamma(*reference) : result.search_gamma;
    const PolicyQualityOptions scoring{.gamma = result.gamma};
    if (reference) result.floor = floorDraws(*reference, fresh, scoring);

    const std::vector<NamedPolicy> screened =
        vanilla_found ? policiesNamed(policies.priors, vanilla_found->members, "FewShotExperiment::run")
                      : screenedOf(policies.priors, demos, result.search_gamma, options_.log);
    const std::vector<AnyScoreModel<float>> priors = modelsOf(screened);
    std::vector<AnyScoreModel<float>> dse_members = priors;
    dse_members.push_back(policies.member.model);

    MethodResult& vanilla = result.vanilla;
    vanilla = vanilla_found ? *vanilla_found : vanillaMethod(screened);
    MethodResult& dse = result.dse;
    dse.name = "Diffusion Score Equilibrium";
    dse.id = "dse";
    dse.members = vanilla.members;
    dse.members.push_back(policies.member.name);
    const auto single = [](MethodResult& r, const char* name, const char* id, const NamedPolicy& p) {
      r.name = name;
      r.id = id;
      r.members = {p.name};
      r.weights = Eigen::VectorXd::Ones(1);
    };
    single(result.trained, "Trained on the demos", "trained", policies.trained);
    single(result.fine_tuned, "Fine-tuned", "fine-tuned", policies.fine_tuned);

    const TrajectoryDataset* starts = fresh.empty() ? reference : &fresh.front();
    const double g = result.search_gamma;
    if (reference && options_.bound) {
      result.has_bound = true;
      result.bound.name = "Bound (weights searched on the reference)";
      result.bound.id = "bound";
      result.bound.members = dse.members;
      search(result.bound, FewShotTape::kBoundSearch, [&](FewShotTape tape) {
        return marginalObjective(dse_members, *reference, result.gamma, options_.rollouts,
                                 fewShotTapeSeed(options_.seed, tape), *starts);
      });
    }

    result.oracles.reserve(oracles.size());
    for (std::size_t k = 0; k < oracles.size(); ++k) {
      MethodResult& oracle = result.oracles.emplace_back();
      oracle.name = formatMessage("Oracle (", options_.oracle_form == OracleForm::kBound ? "the bound's" : "DSE's",
                                  " search on ", oracles[k].count(), " independent trajectories)");
      oracle.id = formatMessage("oracle-", k + 1);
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
    if (!vanilla_found) searchVanilla(vanilla, priors, demos, g, options_.log);
    if (options_.objective != SearchObjective::kInSample) {
      const bool marginal = options_.objective == SearchObjective::kHeldOutMarginal;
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
  static MethodResult vanillaMethod(const std::vector<NamedPolicy>& priors) {
    MethodResult vanilla;
    vanilla.name = "Vanilla composition";
    vanilla.id = "vanilla";
    for (const NamedPolicy& p : priors) vanilla.members.push_back(p.name);
    return vanilla;
  }
  // The vanilla composition's weights: the held-out objective over every demonstration (each prior
  // saw none), or with SearchObjective::kInSample the marginal one on the demonstrations.
  void searchVanilla(MethodResult& vanilla, const std::vector<AnyScoreModel<float>>& priors,
                     const TrajectoryDataset& demos, double g, std::ostream* log) const {
    const auto seed = [&](FewShotTape tape) { return fewShotTapeSeed(options_.seed, tape); };
    const bool marginal = options_.objective == SearchObjective::kHeldOutMarginal;
    if (options_.objective == SearchObjective::kInSample)
      search(
          vanilla, FewShotTape::kVanillaSearch,
          [&](FewShotTape t) { return marginalObjective(priors, demos, g, options_.rollouts, seed(t), demos); },
          nullptr, log);
    else
      search(
          vanilla, FewShotTape::kVanillaSearch,
          [&](FewShotTape t) {
            return heldOutObjective(priors, demos, allIndices(demos.count()), g, seed(t), marginal);
          },
          nullptr, log);
  }
  // The priors kept by options().screen_priors, in their order: every one, or the lowest scores.
  std::vector<NamedPolicy> screenedOf(const std::vector<NamedPolicy>& priors, const TrajectoryDataset& demos,
                                      double gamma, std::ostream* log) const {
    const auto K = static_cast<std::size_t>(options_.screen_priors);
    if (K == 0 || K >= priors.size()) return priors;
    const std::vector<double> scores = priorScores(priors, demos, gamma);
    std::vector<std::size_t> kept(priors.size());
    for (std::size_t i = 0; i < kept.size(); ++i) kept[i] = i;
    std::stable_sort(kept.begin(), kept.end(), [&](std::size_t a, std::size_t b) { return scores[a] < scores[b]; });
    kept.resize(K);
    std::sort(kept.begin(), kept.end());
    std::vector<NamedPolicy> out;
    if (log) *log << "  screened " << K << " of " << priors.size() << " priors:";
    for (const std::size_t i : kept) {
      out.push_back(priors[i]);
      if (log) *log << " " << priors[i].name << " " << scores[i];
    }
    if (log) *log << "\n";
    return out;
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

  // Searches r's weights on the objective make(tape) and re-scores them on make(kRescore). One
  // member has nothing to search: its weight is 1.
  template <class Make>
  void search(MethodResult& r, FewShotTape tape, Make&& make, const WeightSearchOptions* options = nullptr) const {
    search(r, tape, make, options, options_.log);
  }
  template <class Make>
  void search(MethodResult& r, FewShotTape tape, Make&& make, const WeightSearchOptions* options,
              std::ostream* log) const {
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
    if (log) {
      *log << r.name << ": weights";
      for (Index i = 0; i < r.weights.size(); ++i)
        *log << " " << r.members[static_cast<std::size_t>(i)] << " " << r.weights[i];
      *log << "; " << searchObjectiveName(options_.objective) << " cost " << found.cost << " (another tape "
           << r.search_cost_fresh << "; start " << found.best_start << " won; " << found.evaluations << " evaluations, "
           << found.seconds << " s)\n";
    }
  }
};

}  // namespace dse
