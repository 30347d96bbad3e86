// The held-out weight search on models whose samples are known in closed form. A point-mass model
// predicts the noise of one trajectory x0(obs) exactly, so DDIM returns x0(obs) and a composition
// returns sum_i w_i x0_i(obs). The skill: from start s, the joints move linearly by d. The prior
// "generalises" (x0 = s + 0.9 d: right shape from any start, 10 % short); the memoriser reproduces
// the training demonstration whose start is nearest (exact on its training demos, wrong elsewhere).
// In-sample, the memoriser wins; held out, it must not. Recording models show which starts reach
// which member.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <mutex>
#include <tuple>
#include <utility>
#include <vector>

#include "dse/kinematics/fr3.hpp"
#include "dse/mmd/median_heuristic.hpp"
#include "dse/pipeline/few_shot_experiment.hpp"

namespace {

using dse::Batch;
using dse::Index;

constexpr Index kHorizon = 4, kDof = 7;

// Observations each call received (normalised float rows), shared by the copies of a model.
struct Recorder {
  std::mutex mutex;
  std::vector<Eigen::VectorXf> seen;
};

// eps = (a - sqrt(abar_t) x0(obs)) / sqrt(1 - abar_t): the exact noise of a point mass at x0(obs).
class PointMassModel {
 public:
  using Scalar = float;
  // x0(obs) = obs replicated + ramp * step (ramp in normalised units), or, with `memory`, the row of
  // `memory` whose first waypoint is nearest obs.
  PointMassModel(dse::BetaSchedule schedule, Eigen::VectorXf step, Batch<float> memory = {})
      : schedule_(std::move(schedule)),
        step_(std::move(step)),
        memory_(std::move(memory)),
        recorder_(std::make_shared<Recorder>()) {}

  [[nodiscard]] Index actionDim() const { return kHorizon * kDof; }
  [[nodiscard]] Index observationDim() const { return kDof; }
  [[nodiscard]] int numTrainSteps() const { return schedule_.numTrainSteps(); }
  [[nodiscard]] Recorder& recorder() const { return *recorder_; }

  Eigen::VectorXf x0(const Eigen::VectorXf& obs) const {
    Eigen::VectorXf x(actionDim());
    if (memory_.rows() == 0) {
      for (Index k = 0; k < kHorizon; ++k)
        x.segment(k * kDof, kDof) = obs + step_ * (static_cast<float>(k) / static_cast<float>(kHorizon - 1));
      return x;
    }
    Index best = 0;
    for (Index i = 1; i < memory_.rows(); ++i)
      if ((memory_.row(i).head(kDof).transpose() - obs).squaredNorm() <
          (memory_.row(best).head(kDof).transpose() - obs).squaredNorm())
        best = i;
    return memory_.row(best).transpose();
  }

  void predictNoise(dse::ConstBatchRef<float> a, int t, dse::ConstBatchRef<float> obs, dse::BatchRef<float> eps) const {
    const auto ab = static_cast<float>(schedule_.alphaBar(t));
    for (Index i = 0; i < a.rows(); ++i) {
      const Eigen::VectorXf o = obs.row(i).transpose();
      eps.row(i) = (a.row(i) - std::sqrt(ab) * x0(o).transpose()) / std::sqrt(1.0f - ab);
      const std::lock_guard lock(recorder_->mutex);
      recorder_->seen.push_back(o);
    }
  }
  void noiseVjp(dse::ConstBatchRef<float>, int t, dse::ConstBatchRef<float>, dse::ConstBatchRef<float> cotangent,
                dse::BatchRef<float> grad) const {
    grad = cotangent / std::sqrt(1.0f - static_cast<float>(schedule_.alphaBar(t)));
  }

 private:
  dse::BetaSchedule schedule_;
  Eigen::VectorXf step_;
  Batch<float> memory_;
  std::shared_ptr<Recorder> recorder_;
};

struct PointMassCase {
  dse::SerialChain<double> chain = dse::fr3Chain<double>();
  dse::BetaSchedule schedule = dse::BetaSchedule::cosine(20);
  Eigen::VectorXd d = (Eigen::VectorXd(kDof) << 0.3, -0.2, 0.25, -0.3, 0.2, 0.3, -0.25).finished();
  dse::Normalizer normalizer{dse::Normalizer::Kind::kMinMax, dse::fr3ReadyPose(), Eigen::VectorXd::Constant(kDof, 0.5)};

  // count trajectories of the skill from starts within 0.25 rad of the ready pose.
  dse::TrajectoryDataset skill(Index count, std::uint64_t seed) const {
    dse::Rng rng(seed);
    Batch<double> x(count, kHorizon * kDof);
    for (Index i = 0; i < count; ++i) {
      Eigen::VectorXd s = dse::fr3ReadyPose();
      for (Index j = 0; j < kDof; ++j) s[j] += rng.uniform(-0.25, 0.25);
      for (Index k = 0; k < kHorizon; ++k)
        x.row(i).segment(k * kDof, kDof) = (s + d * (static_cast<double>(k) / (kHorizon - 1))).transpose();
    }
    return dse::TrajectoryDataset(x, kHorizon);
  }
  Batch<float> normalized(const dse::TrajectoryDataset& set) const {
    Batch<double> x = set.trajectories();
    normalizer.normalize<double>(x);
    return x.cast<float>();
  }
  PointMassModel generaliser() const {
    return PointMassModel(schedule, (0.9 * d.array() / normalizer.scale().array()).matrix().cast<float>());
  }
  PointMassModel memoriser(const dse::TrajectoryDataset& demos, const std::vector<Index>& without = {}) const {
    std::vector<Index> kept;
    for (Index j = 0; j < demos.count(); ++j)
      if (std::find(without.begin(), without.end(), j) == without.end()) kept.push_back(j);
    return PointMassModel(schedule, Eigen::VectorXf::Zero(kDof), normalized(demos.select(kept)));
  }
  dse::FewShotOptions options(dse::SearchObjective objective) const {
    dse::FewShotOptions o;
    o.rollouts = 12;
    o.inference_steps = 5;
    o.clip = 0.0;
    o.objective = objective;
    o.search.starts = 3;
    o.search.max_iterations = 20;
    return o;
  }
};

TEST(HeldOutSearch, AMemoriserThatWinsInSampleGetsLessWeightHeldOut) {
  const PointMassCase s;
  const dse::TrajectoryDataset demos = s.skill(5, 1);
  const PointMassModel memoriser = s.memoriser(demos);
  std::vector<dse::CrossFitFold> folds;
  for (Index k = 0; k < demos.count(); ++k) folds.push_back({s.memoriser(demos, {k}), {k}});
  const dse::FewShotPolicies policies{{{"generaliser", s.generaliser()}},
                                      {"trained", memoriser},
                                      {"fine-tuned", memoriser},
                                      {"memoriser", memoriser},
                                      folds};
  const auto weightOnMember = [&](dse::SearchObjective objective) {
    const dse::FewShotExperiment experiment(s.chain, s.normalizer, s.schedule, s.options(objective));
    const dse::FewShotResult r = experiment.run(policies, demos, nullptr);
    EXPECT_NEAR(r.dse.weights.sum(), 1.0, 1e-12);
    return r.dse.weights[1];
  };
  const double in_sample = weightOnMember(dse::SearchObjective::kInSample);
  const double held_out = weightOnMember(dse::SearchObjective::kHeldOut);
  const double marginal = weightOnMember(dse::SearchObjective::kHeldOutMarginal);
  EXPECT_GT(in_sample, 0.9) << "the in-sample search should prefer the memoriser: the case is not built as meant";
  EXPECT_LT(held_out, 0.5);
  EXPECT_LT(held_out, in_sample - 0.4);
  EXPECT_LT(marginal, 0.5);
  EXPECT_LT(marginal, in_sample - 0.4);
}

// The marginal form: fold k's member is sampled from every demonstration's start (it is scored
// against demonstration k only, which it never saw); the full member never in a search.
TEST(HeldOutSearch, TheMarginalFormSamplesEachFoldFromEveryDemonstrationsStart) {
  const PointMassCase s;
  const dse::TrajectoryDataset demos = s.skill(3, 2);
  std::vector<PointMassModel> fold_models;
  std::vector<dse::CrossFitFold> folds;
  for (Index k = 0; k < demos.count(); ++k) fold_models.push_back(s.memoriser(demos, {k}));
  for (Index k = 0; k < demos.count(); ++k) folds.push_back({fold_models[static_cast<std::size_t>(k)], {k}});
  const PointMassModel member = s.memoriser(demos);
  const dse::FewShotPolicies p{{{"prior", s.generaliser()}}, {"t", member}, {"f", member}, {"m", member}, folds};
  dse::FewShotOptions o = s.options(dse::SearchObjective::kHeldOutMarginal);
  const dse::FewShotResult r = dse::FewShotExperiment(s.chain, s.normalizer, s.schedule, o).run(p, demos, nullptr);
  EXPECT_STREQ(dse::searchObjectiveName(r.objective), "held-out-marginal");
  const Batch<float> starts = s.normalized(demos);
  for (Index k = 0; k < demos.count(); ++k) {
    std::vector<bool> seen(static_cast<std::size_t>(demos.count()), false);
    for (const Eigen::VectorXf& obs : fold_models[static_cast<std::size_t>(k)].recorder().seen) {
      bool any = false;
      for (Index j = 0; j < demos.count(); ++j)
        if ((starts.row(j).head(kDof).transpose() - obs).cwiseAbs().maxCoeff() == 0.0f)
          seen[static_cast<std::size_t>(j)] = any = true;
      ASSERT_TRUE(any) << "fold " << k << " sampled from a start that is no demonstration's";
    }
    for (Index j = 0; j < demos.count(); ++j) EXPECT_TRUE(seen[static_cast<std::size_t>(j)]) << k << ", " << j;
  }
}

// Which starts reach which member: fold k's member only its held-out demonstration's start (in the
// search); the full member never in a held-out search, and else only from the fresh set's starts
// (scoring, bound) and the demonstrations' own (the MSE's replays); the reference's starts none.
TEST(HeldOutSearch, EachFoldSamplesOnlyFromItsHeldOutStartsAndScoringFromTheFreshOnes) {
  const PointMassCase s;
  const dse::TrajectoryDataset demos = s.skill(3, 2), reference = s.skill(6, 3), fresh = s.skill(6, 4);
  const PointMassModel member = s.memoriser(demos), prior = s.generaliser();
  std::vector<dse::CrossFitFold> folds;
  std::vector<PointMassModel> fold_models;
  for (Index k = 0; k < demos.count(); ++k) fold_models.push_back(s.memoriser(demos, {k}));
  for (Index k = 0; k < demos.count(); ++k) folds.push_back({fold_models[static_cast<std::size_t>(k)], {k}});
  const PointMassModel trained = s.memoriser(demos), tuned = s.memoriser(demos);
  const dse::FewShotPolicies policies{
      {{"prior", prior}}, {"trained", trained}, {"fine-tuned", tuned}, {"member", member}, folds};
  dse::FewShotOptions o = s.options(dse::SearchObjective::kHeldOut);
  const dse::FewShotExperiment experiment(s.chain, s.normalizer, s.schedule, o);
  const std::vector<dse::TrajectoryDataset> fresh_sets{fresh};
  const dse::FewShotResult r = experiment.run(policies, demos, &reference, fresh_sets);

  const Batch<float> demo_starts = s.normalized(demos), fresh_starts = s.normalized(fresh);
  const Batch<float> reference_starts = s.normalized(reference);
  const auto isStartOf = [](const Eigen::VectorXf& o, const Batch<float>& set, Index row) {
    return (set.row(row).head(kDof).transpose() - o).cwiseAbs().maxCoeff() == 0.0f;
  };
  const auto isAnyStartOf = [&](const Eigen::VectorXf& o, const Batch<float>& set) {
    for (Index i = 0; i < set.rows(); ++i)
      if (isStartOf(o, set, i)) return true;
    return false;
  };
  for (Index k = 0; k < demos.count(); ++k) {
    const Recorder& rec = fold_models[static_cast<std::size_t>(k)].recorder();
    ASSERT_FALSE(rec.seen.empty()) << "fold " << k << " was never sampled";
    for (const Eigen::VectorXf& o : rec.seen) ASSERT_TRUE(isStartOf(o, demo_starts, k)) << "fold " << k;
  }
  bool fresh_seen = false, demo_seen = false;
  for (const Eigen::VectorXf& o : member.recorder().seen) {
    ASSERT_FALSE(isAnyStartOf(o, reference_starts)) << "a reference start conditioned a rollout";
    const bool from_fresh = isAnyStartOf(o, fresh_starts), from_demos = isAnyStartOf(o, demo_starts);
    ASSERT_TRUE(from_fresh || from_demos);
    fresh_seen |= from_fresh;
    demo_seen |= from_demos;
  }
  EXPECT_TRUE(fresh_seen);
  EXPECT_TRUE(demo_seen);
  // The search gamma is the demos' median heuristic; the score's the reference's.
  const auto features = [&](const dse::TrajectoryDataset& set) {
    return dse::computeFkFeatures(s.chain, set.trajectories(), set.horizon());
  };
  EXPECT_EQ(r.search_gamma, dse::medianHeuristicGamma(features(demos)));
  EXPECT_EQ(r.gamma, dse::medianHeuristicGamma(features(reference)));
  // The floor is the fresh set scored against the reference.
  ASSERT_EQ(r.floor.draws.size(), 1u);
  EXPECT_EQ(r.floor.mean, r.floor.draws.front().mmd);
  // Every method is scored on the same tape: DSE at the member's vertex would be the member.
  EXPECT_EQ(r.methods().size(), 5u);
  EXPECT_TRUE(r.has_bound);
}

// The folds' members saw m of n demonstrations: the priors' weights found for them are scaled by
// the folds' mean m / n (by fold size), LOO on 5 demos 4/5, folds {0, 2}, {1} on 3 demos 4/9.
TEST(HeldOutSearch, TheFoldSizeCorrectionScalesThePriorsWeightsByTheFoldsShare) {
  const PointMassCase s;
  const auto weights = [&](const dse::TrajectoryDataset& demos, const std::vector<std::vector<Index>>& held,
                           bool correct) {
    std::vector<dse::CrossFitFold> folds;
    for (const auto& h : held) folds.push_back({s.memoriser(demos, h), h});
    const PointMassModel m = s.memoriser(demos);
    const dse::FewShotPolicies p{{{"prior", s.generaliser()}}, {"t", m}, {"f", m}, {"m", m}, folds};
    dse::FewShotOptions o = s.options(dse::SearchObjective::kHeldOut);
    o.check_against_member = false;
    o.fold_size_correction = correct;
    const dse::FewShotResult r = dse::FewShotExperiment(s.chain, s.normalizer, s.schedule, o).run(p, demos, nullptr);
    return std::pair{r.dse.weights, r.dse.fold_size_ratio};
  };
  const dse::TrajectoryDataset five = s.skill(5, 1), three = s.skill(3, 5);
  for (const auto& [demos, held, ratio] :
       {std::tuple{five, std::vector<std::vector<Index>>{{0}, {1}, {2}, {3}, {4}}, 4.0 / 5.0},
        std::tuple{three, std::vector<std::vector<Index>>{{0, 2}, {1}}, 4.0 / 9.0}}) {
    const auto [found, one] = weights(demos, held, false);
    const auto [corrected, r] = weights(demos, held, true);
    EXPECT_EQ(one, 1.0);
    EXPECT_NEAR(r, ratio, 1e-15);
    ASSERT_GT(found[0], 0.05) << "the case should give the prior weight: it is not built as meant";
    EXPECT_NEAR(corrected[0], ratio * found[0], 1e-15);
    EXPECT_NEAR(corrected[1], 1.0 - ratio * found[0], 1e-15);
  }
}

// The member check's costs are means over its tapes; a point mass samples the same on every tape,
// up to float rounding, so K tapes give one tape's costs and verdict.
TEST(HeldOutSearch, TheMemberCheckAveragesItsTapes) {
  const PointMassCase s;
  const dse::TrajectoryDataset demos = s.skill(3, 2);
  std::vector<dse::CrossFitFold> folds;
  for (Index k = 0; k < demos.count(); ++k) folds.push_back({s.memoriser(demos, {k}), {k}});
  const PointMassModel m = s.memoriser(demos);
  const dse::FewShotPolicies p{{{"prior", s.generaliser()}}, {"t", m}, {"f", m}, {"m", m}, folds};
  const auto run = [&](Index tapes) {
    dse::FewShotOptions o = s.options(dse::SearchObjective::kHeldOut);
    o.member_check_tapes = tapes;
    return dse::FewShotExperiment(s.chain, s.normalizer, s.schedule, o).run(p, demos, nullptr).dse;
  };
  const dse::MethodResult one = run(1), three = run(3);
  ASSERT_TRUE(std::isfinite(one.check_cost));
  EXPECT_NEAR(three.check_cost, one.check_cost, 1e-6 * std::abs(one.check_cost));  // float samples
  EXPECT_NEAR(three.check_cost_member, one.check_cost_member, 1e-6 * std::abs(one.check_cost_member));
  EXPECT_EQ(three.took_member, one.took_member);
  EXPECT_EQ(three.weights, one.weights);
}

TEST(HeldOutSearch, RejectsFoldsThatDoNotHoldOutEveryDemonstrationOnce) {
  const PointMassCase s;
  const dse::TrajectoryDataset demos = s.skill(3, 5);
  const PointMassModel m = s.memoriser(demos);
  const dse::FewShotExperiment experiment(s.chain, s.normalizer, s.schedule, s.options(dse::SearchObjective::kHeldOut));
  const auto run = [&](std::vector<dse::CrossFitFold> folds) {
    const dse::FewShotPolicies p{{{"prior", s.generaliser()}}, {"t", m}, {"f", m}, {"m", m}, std::move(folds)};
    return experiment.run(p, demos, nullptr);
  };
  EXPECT_THROW(run({{m, {0}}, {m, {1}}}), dse::InvalidArgument);            // demo 2 held out by none
  EXPECT_THROW(run({{m, {0, 1}}, {m, {1, 2}}}), dse::InvalidArgument);      // demo 1 by two
  EXPECT_THROW(run({{m, {0}}, {m, {1}}, {m, {3}}}), dse::InvalidArgument);  // no demo 3
  EXPECT_NO_THROW(run({{m, {0, 2}}, {m, {1}}}));
}

}  // namespace
