#pragma once
// The policies a few demonstrations teach, and the cross-fitted copies that DSE's held-out search
// needs (dse/pipeline/few_shot_experiment.hpp):
//
//   trained      a new MLP trained from scratch on the demonstrations (the paper's baseline)
//   fine-tuned   the prior closest to the demonstrations (the lowest held-out score alone,
//                FewShotExperiment::priorScores) fine-tuned on them; its step count is chosen
//                among `fine_tune_steps` by the held-out score over the folds below
//   folds        leave-one-out up to `leave_one_out_up_to` demonstrations, else `folds` folds
//                (demonstration j in fold j mod K); each fold's few-shot member is DSE's member
//                recipe applied to the other demonstrations
//
// DSE's member is the fine-tuned policy, the trained one, or (kChosen, the default) whichever of
// the two recipes scores lower over the same folds, from `choose_trained_from` demonstrations up:
// with many demonstrations a short fine-tune can keep too much of its prior, and a policy trained
// from scratch wins. With the fine-tuned member the fold members are the step-count search's own
// checkpoints at the chosen count, so the held-out search costs no training of its own; the
// trained recipe trains a new MLP on each fold's other demonstrations.
//
// Every model goes through the ModelCache under its full configuration. Seeds: FewShotTrainingSeeds.
// The trainings the folds' scores need run side by side, one per thread (IndependentTrainings):
// the models are those of a serial run.

#include <algorithm>
#include <cstdint>
#include <functional>
#include <limits>
#include <optional>
#include <ostream>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "dse/data/trajectory_dataset.hpp"
#include "dse/error.hpp"
#include "dse/pipeline/few_shot_experiment.hpp"
#include "dse/pipeline/independent_trainings.hpp"
#include "dse/pipeline/model_cache.hpp"
#include "dse/pipeline/policy_training.hpp"

namespace dse {

enum class FewShotMember { kFineTuned, kTrained, kChosen };

[[nodiscard]] inline const char* fewShotMemberName(FewShotMember m) {
  switch (m) {
    case FewShotMember::kFineTuned:
      return "fine-tuned";
    case FewShotMember::kTrained:
      return "trained";
    case FewShotMember::kChosen:
      break;
  }
  return "chosen";
}

// InvalidArgument naming the known members for any other name.
[[nodiscard]] inline FewShotMember fewShotMemberByName(std::string_view name) {
  for (const FewShotMember m : {FewShotMember::kFineTuned, FewShotMember::kTrained, FewShotMember::kChosen})
    if (name == fewShotMemberName(m)) return m;
  throw InvalidArgument(formatMessage("few-shot member '", name, "' is not fine-tuned, trained or chosen"));
}

struct FewShotMemberOptions {
  // The from-scratch policy (and the trained member's folds): the prior's recipe for 1000 steps.
  PolicyTrainingOptions trained = [] {
    PolicyTrainingOptions o;
    o.steps = 1000;
    return o;
  }();
  FineTuneOptions fine_tune{};
  std::vector<int> fine_tune_steps{0, 100, 200, 400, 800};  // candidates, ascending; 0 is the prior itself
  Index leave_one_out_up_to = 8;
  Index folds = 5;
  FewShotMember member = FewShotMember::kChosen;  // DSE's few-shot member
  // kChosen: below this many demonstrations the member is the fine-tuned one without trying the
  // trained recipe (its folds cost a training each, and from so few it loses; docs/reproduction.md).
  Index choose_trained_from = 10;
  std::ostream* log = nullptr;
};

struct FewShotMembers {
  FewShotMembers(PipelinePolicy trained_policy, PipelinePolicy fine_tuned_policy)
      : trained(std::move(trained_policy)), fine_tuned(std::move(fine_tuned_policy)) {}

  PipelinePolicy trained, fine_tuned;
  std::string base;                          // the prior fine_tuned started from
  std::vector<double> base_scores;           // every prior's held-out score alone, in the priors' order
  int fine_tune_steps = 0;                   // chosen
  std::vector<double> step_scores;           // the held-out score of each candidate step count
  std::vector<std::vector<Index>> folds;     // the demonstrations each fold holds out
  std::vector<PipelinePolicy> fold_members;  // DSE's member without each fold's demonstrations
  // The trained recipe's held-out score over the folds; NaN where it was not tried.
  double trained_score = std::numeric_limits<double>::quiet_NaN();
  FewShotMember member = FewShotMember::kFineTuned;  // the one chosen: kFineTuned or kTrained

  [[nodiscard]] const PipelinePolicy& memberPolicy() const {
    return member == FewShotMember::kFineTuned ? fine_tuned : trained;
  }
  // The folds as the experiment takes them.
  [[nodiscard]] std::vector<CrossFitFold> crossFitFolds() const {
    std::vector<CrossFitFold> out;
    for (std::size_t k = 0; k < folds.size(); ++k) out.push_back({fold_members[k], folds[k]});
    return out;
  }
};

// The held-out demonstrations of each fold for n demonstrations.
[[nodiscard]] inline std::vector<std::vector<Index>> crossFitFoldsOf(Index n, Index leave_one_out_up_to, Index folds) {
  if (n < 2) throw InvalidArgument(formatMessage("crossFitFoldsOf: ", n, " demonstrations; folds need >= 2"));
  if (folds < 2) throw InvalidArgument(formatMessage("crossFitFoldsOf: ", folds, " folds; need >= 2"));
  const Index k = n <= leave_one_out_up_to ? n : std::min(folds, n);
  std::vector<std::vector<Index>> out(static_cast<std::size_t>(k));
  for (Index j = 0; j < n; ++j) out[static_cast<std::size_t>(j % k)].push_back(j);
  return out;
}

// The demonstrations less those of `held_out`.
[[nodiscard]] inline TrajectoryDataset withoutDemos(const TrajectoryDataset& demos,
                                                    const std::vector<Index>& held_out) {
  std::vector<Index> kept;
  for (Index j = 0; j < demos.count(); ++j)
    if (std::find(held_out.begin(), held_out.end(), j) == held_out.end()) kept.push_back(j);
  return demos.select(kept);
}

// The members `o` asks for, trained or from the cache. `beside`, when given, is work that needs none
// of them (e.g. FewShotExperiment::vanillaComposition): it runs side by side with their trainings,
// after the costliest, and touches neither the cache nor the log.
template <class Chain>
[[nodiscard]] FewShotMembers trainFewShotMembers(const FewShotExperiment<Chain>& experiment,
                                                 const std::vector<BasePolicy>& bases, const TrajectoryDataset& demos,
                                                 const Normalizer& normalizer, const TemporalBasis& basis,
                                                 const BetaSchedule& schedule, const FewShotMemberOptions& o,
                                                 ModelCache& cache, const std::string& label,
                                                 std::function<void()> beside = {}) {
  if (bases.empty()) throw InvalidArgument("trainFewShotMembers: no base policies to fine-tune");
  if (o.fine_tune_steps.empty() || !std::is_sorted(o.fine_tune_steps.begin(), o.fine_tune_steps.end()) ||
      o.fine_tune_steps.front() < 0)
    throw InvalidArgument("trainFewShotMembers: fine_tune_steps must be ascending step counts >= 0");
  if (o.choose_trained_from < 2)
    throw InvalidArgument(formatMessage("trainFewShotMembers: choose_trained_from = ", o.choose_trained_from, " < 2"));
  const std::vector<std::vector<Index>> folds = crossFitFoldsOf(demos.count(), o.leave_one_out_up_to, o.folds);
  const double gamma = experiment.medianGamma(demos);

  // The closest prior: the lowest held-out score alone.
  std::vector<NamedPolicy> named;
  for (const BasePolicy& b : bases) named.push_back({b.name, b.policy});
  const std::vector<double> base_scores = experiment.priorScores(named, demos, gamma);
  const auto closest =
      static_cast<std::size_t>(std::min_element(base_scores.begin(), base_scores.end()) - base_scores.begin());
  const BasePolicy& base = bases[closest];

  // Every training the scores need (the trained policy, each fold's fine-tune and, with the trained
  // recipe, each fold's trained policy) is looked up in the cache here, and those it misses run
  // side by side below, each storing its model as it ends; `beside` runs with them, last.
  IndependentTrainings trainings;
  const auto trainedOrQueued = [&](const TrajectoryDataset& data, std::string name,
                                   std::optional<PipelinePolicy>& out) {
    ConfigText config = policyTrainingConfig(data, normalizer, basis, schedule, o.trained);
    out = cache.find<MlpDenoiser<float>>(name, config);
    if (out) return;
    if (o.log) *o.log << "training " << name << " on " << data.count() << " demos, " << o.trained.steps << " steps\n";
    trainings.add(
        static_cast<double>(o.trained.steps) * static_cast<double>(o.trained.batch_size),
        [&data, &out, &o, &normalizer, &basis, &schedule] {
          out = trainPolicy(data, normalizer, basis, schedule, o.trained);
        },
        [&cache, &out, name = std::move(name), config = std::move(config)] { cache.store(name, config, *out); });
  };
  // The checkpoints `steps` of a fine-tune of `base` on `data`: from the cache, else queued as one
  // run (out left empty until it has run) that stores them as it ends.
  const auto fineTunedOrQueued = [&](const TrajectoryDataset& data, const std::string& name,
                                     const std::vector<int>& steps, std::vector<PipelinePolicy>& out) {
    std::vector<ConfigText> configs;
    for (const int s : steps) configs.push_back(fineTuneConfig(base.config, data, o.fine_tune, s));
    out.clear();
    for (std::size_t i = 0; i < steps.size(); ++i) {
      if (steps[i] == 0) {
        out.push_back(base.policy);
      } else if (auto hit = cache.find<MlpDenoiser<float>>(formatMessage(name, "-", steps[i]), configs[i])) {
        out.push_back(std::move(*hit));
      } else {
        out.clear();
        break;
      }
    }
    if (out.size() == steps.size()) return;
    if (o.log)
      *o.log << "fine-tuning " << base.name << " on " << data.count() << " demos (" << name << ", up to "
             << steps.back() << " steps)\n";
    trainings.add(
        static_cast<double>(std::max(steps.back(), o.fine_tune.warmup_steps)) *
            static_cast<double>(o.fine_tune.batch_size),
        [&data, &steps, &out, &o, &base] {
          fineTunePolicy(base.policy, data, o.fine_tune, steps,
                         [&](int, PipelinePolicy policy) { out.push_back(std::move(policy)); });
        },
        [&cache, &out, name, &steps, configs = std::move(configs)] {
          for (std::size_t i = 0; i < steps.size(); ++i)
            if (steps[i] > 0) cache.store(formatMessage(name, "-", steps[i]), configs[i], out[i]);
        });
  };

  const bool try_trained = o.member == FewShotMember::kTrained ||
                           (o.member == FewShotMember::kChosen && demos.count() >= o.choose_trained_from);
  std::vector<TrajectoryDataset> fold_data;
  for (const std::vector<Index>& fold : folds) fold_data.push_back(withoutDemos(demos, fold));
  std::optional<PipelinePolicy> trained;
  trainedOrQueued(demos, label + "-trained", trained);
  std::vector<std::vector<PipelinePolicy>> fold_checkpoints(folds.size());
  for (std::size_t k = 0; k < folds.size(); ++k)
    fineTunedOrQueued(fold_data[k], formatMessage(label, "-fold", k), o.fine_tune_steps, fold_checkpoints[k]);
  std::vector<std::optional<PipelinePolicy>> trained_folds(try_trained ? folds.size() : 0);
  for (std::size_t k = 0; k < trained_folds.size(); ++k)
    trainedOrQueued(fold_data[k], formatMessage(label, "-trained-fold", k), trained_folds[k]);
  if (beside) trainings.add(0.0, std::move(beside));
  trainings.run();

  // The step count: the held-out score of each checkpoint over the folds, weighted by their sizes.
  std::vector<double> step_scores(o.fine_tune_steps.size(), 0.0);
  for (std::size_t k = 0; k < folds.size(); ++k)
    for (std::size_t i = 0; i < o.fine_tune_steps.size(); ++i)
      step_scores[i] +=
          static_cast<double>(folds[k].size()) / static_cast<double>(demos.count()) *
          experiment.heldOutScore({fold_checkpoints[k][i]}, Eigen::VectorXd::Ones(1), demos, folds[k], gamma,
                                  fewShotTapeSeed(experiment.options().seed, FewShotTape::kStepScore, k));
  const auto chosen =
      static_cast<std::size_t>(std::min_element(step_scores.begin(), step_scores.end()) - step_scores.begin());
  // The chosen count on every demonstration: one training, on the whole pool.
  const std::vector<int> chosen_steps{o.fine_tune_steps[chosen]};
  std::vector<PipelinePolicy> fine_tuned;
  fineTunedOrQueued(demos, label + "-fine-tuned", chosen_steps, fine_tuned);
  trainings.run();

  FewShotMembers out(std::move(*trained), std::move(fine_tuned.front()));
  out.folds = folds;
  out.base = base.name;
  out.base_scores = base_scores;
  out.step_scores = step_scores;
  out.fine_tune_steps = o.fine_tune_steps[chosen];
  if (o.log) {
    *o.log << "fine-tuned " << base.name << " for " << out.fine_tune_steps << " steps (held-out score by steps:";
    for (std::size_t i = 0; i < o.fine_tune_steps.size(); ++i)
      *o.log << " " << o.fine_tune_steps[i] << ": " << out.step_scores[i];
    *o.log << ")\n";
  }

  // The trained recipe over the same folds, on the same tapes as the step counts.
  if (try_trained) {
    out.trained_score = 0.0;
    for (std::size_t k = 0; k < folds.size(); ++k)
      out.trained_score +=
          static_cast<double>(folds[k].size()) / static_cast<double>(demos.count()) *
          experiment.heldOutScore({*trained_folds[k]}, Eigen::VectorXd::Ones(1), demos, folds[k], gamma,
                                  fewShotTapeSeed(experiment.options().seed, FewShotTape::kStepScore, k));
  }
  out.member = o.member == FewShotMember::kChosen
                   ? (try_trained && out.trained_score < step_scores[chosen] ? FewShotMember::kTrained
                                                                             : FewShotMember::kFineTuned)
                   : o.member;
  if (o.log && try_trained)
    *o.log << "the trained recipe's held-out score " << out.trained_score << " against the fine-tuned's "
           << step_scores[chosen] << ": DSE's member is the " << fewShotMemberName(out.member) << " policy\n";
  for (std::size_t k = 0; k < out.folds.size(); ++k)
    out.fold_members.push_back(out.member == FewShotMember::kFineTuned ? fold_checkpoints[k][chosen]
                                                                       : *trained_folds[k]);
  return out;
}

}  // namespace dse
