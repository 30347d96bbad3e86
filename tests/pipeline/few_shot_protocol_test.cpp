// The few-shot protocol's plumbing: paired statistics against closed forms, the seed plan's ranges,
// the cross-fitting folds, and the fine-tune's checkpoints.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <set>
#include <vector>

#include "dse/pipeline/few_shot_members.hpp"
#include "dse/pipeline/paired_comparison.hpp"
#include "dse/pipeline/seed_plan.hpp"

namespace {

using dse::Index;

TEST(PairedComparison, SignTestHasTheBinomialTails) {
  EXPECT_DOUBLE_EQ(dse::signTestP(0, 10), 2.0 / 1024.0);
  EXPECT_DOUBLE_EQ(dse::signTestP(10, 10), 2.0 / 1024.0);
  EXPECT_DOUBLE_EQ(dse::signTestP(1, 10), 2.0 * 11.0 / 1024.0);
  EXPECT_DOUBLE_EQ(dse::signTestP(5, 10), 1.0);
  EXPECT_DOUBLE_EQ(dse::signTestP(0, 0), 1.0);
  EXPECT_DOUBLE_EQ(dse::signTestP(2, 5), 1.0);  // 2 * (1 + 5 + 10) / 32 = 1
}

TEST(PairedComparison, ExcessReductionAndIntervalsOfKnownScores) {
  // b's excess over the floor 0.01 is 0.1 on every seed, a's 0.05 +- 0.01: a halves the excess.
  const std::vector<double> b(10, 0.11);
  std::vector<double> a;
  for (int s = 0; s < 10; ++s) a.push_back(0.06 + (s % 2 ? 0.01 : -0.01));
  const dse::PairedComparison c = dse::comparePaired(a, b, 0.01);
  EXPECT_EQ(c.seeds, 10);
  EXPECT_NEAR(c.excess_a, 0.05, 1e-15);
  EXPECT_NEAR(c.excess_b, 0.10, 1e-15);
  EXPECT_NEAR(c.difference, -0.05, 1e-15);
  EXPECT_NEAR(c.reduction, 0.5, 1e-12);
  EXPECT_EQ(c.a_lower, 10);
  EXPECT_EQ(c.b_lower, 0);
  EXPECT_DOUBLE_EQ(c.sign_p, 2.0 / 1024.0);
  // The differences are -0.05 +- 0.01: every resample's mean lies within that range.
  EXPECT_GE(c.difference_low, -0.06);
  EXPECT_LE(c.difference_high, -0.04);
  EXPECT_LT(c.difference_low, c.difference);
  EXPECT_GT(c.difference_high, c.difference);
  EXPECT_TRUE(c.significant());
  EXPECT_GE(c.reduction_low, 0.4);
  EXPECT_LE(c.reduction_high, 0.6);
  // The same seed gives the same intervals.
  const dse::PairedComparison again = dse::comparePaired(a, b, 0.01);
  EXPECT_EQ(again.difference_low, c.difference_low);
  EXPECT_EQ(again.reduction_high, c.reduction_high);
}

TEST(PairedComparison, NoReductionOfANonPositiveExcessAndNoSignificanceInTheSpread) {
  // b at the floor: no relative change is defined.
  const std::vector<double> b{0.0, 0.0, 0.0, 0.0}, a{0.01, -0.01, 0.02, -0.02};
  const dse::PairedComparison c = dse::comparePaired(a, b, 0.0);
  EXPECT_TRUE(std::isnan(c.reduction));
  EXPECT_TRUE(std::isnan(c.reduction_low));
  EXPECT_FALSE(c.significant());  // differences of both signs around 0
  EXPECT_DOUBLE_EQ(c.sign_p, 1.0);
  EXPECT_THROW((void)dse::comparePaired(a, std::vector<double>{0.0}, 0.0), dse::InvalidArgument);
  EXPECT_THROW((void)dse::comparePaired(a, b, NAN), dse::InvalidArgument);
}

// No two purposes, and no two arguments of one purpose, give the same seed: every seed of the plan
// over the extremes and a spread of its ranges, and the library's [1000, 2000) kept clear.
TEST(FewShotSeedPlan, RangesAreDisjointForAnySeedSkillCountAndDraw) {
  using P = dse::FewShotSeedPlan;
  std::set<std::uint64_t> seen;
  std::size_t made = 0;
  const auto add = [&](std::uint64_t s) {
    ++made;
    EXPECT_TRUE(s < 1000 || s >= 2000) << s;
    seen.insert(s);
  };
  const std::vector<std::uint64_t> seeds{1, 2, 3, 9, 10, 11, 99, 100, 101, 500, 999, P::kMaxSeed};
  const std::vector<std::uint64_t> skills{0, 1, 2, 4, 10, 50, P::kMaxSkills - 1};
  const std::vector<std::uint64_t> counts{1, 2, 3, 5, 15, 40, 99, 100, P::kMaxDemos};
  for (auto skill : skills) {
    add(P::reference(skill));
    add(P::priorReference(skill));
    add(P::priorFresh(skill));
    for (std::uint64_t d : {std::uint64_t{0}, std::uint64_t{1}, std::uint64_t{4}, P::kMaxDraws - 1})
      add(P::fresh(skill, d));
    for (auto seed : seeds) {
      add(P::demos(skill, seed));
      add(P::oracle(skill, seed));
      for (auto count : counts) add(P::training(skill, count, seed)), add(P::experiment(skill, count, seed));
    }
  }
  EXPECT_EQ(seen.size(), made) << "two purposes share a seed";
  EXPECT_THROW((void)P::demos(0, P::kMaxSeed + 1), dse::InvalidArgument);
  EXPECT_THROW((void)P::training(P::kMaxSkills, 5, 1), dse::InvalidArgument);
  EXPECT_THROW((void)P::experiment(0, 0, 1), dse::InvalidArgument);
}

// The plan's numbers, which every published few_shot result was drawn with: a change here changes
// every run.
TEST(FewShotSeedPlan, GivesTheSeedsEveryRunWasDrawnWith) {
  using P = dse::FewShotSeedPlan;
  EXPECT_EQ(P::demos(0, 1), 10'000'100u);
  EXPECT_EQ(P::demos(4, 3), 10'000'304u);
  EXPECT_EQ(P::reference(2), 20'000'002u);
  EXPECT_EQ(P::fresh(1, 4), 30'000'401u);
  EXPECT_EQ(P::oracle(3, 10), 60'001'003u);
  EXPECT_EQ(P::priorReference(7), 40'000'007u);
  EXPECT_EQ(P::priorFresh(10), 50'000'010u);
  EXPECT_EQ(P::training(1, 5, 2), 100'101'004u);  // ((2 - 1) * 100 + 1) * 1000 + 5 - 1
  EXPECT_EQ(P::experiment(0, 15, 1), 300'000'014u);
  // Tapes: seed * 10^6 + purpose (kScore = 5) * 10^4 + part.
  EXPECT_EQ(P::priorGateTape(1, 3), 1'050'003u);
  EXPECT_EQ(P::objectiveDiagnosisTape(300'000'014), 300'000'014'050'077u);
  EXPECT_THROW((void)P::priorGateTape(1, P::kMaxSkills), dse::InvalidArgument);
}

TEST(CrossFitFolds, LeaveOneOutUpToTheLimitThenKFoldsEachDemoOnce) {
  for (const Index n : {Index{2}, Index{3}, Index{5}, Index{8}, Index{9}, Index{15}, Index{40}}) {
    const auto folds = dse::crossFitFoldsOf(n, 8, 5);
    EXPECT_EQ(static_cast<Index>(folds.size()), n <= 8 ? n : 5) << n;
    std::vector<int> held(static_cast<std::size_t>(n), 0);
    for (const auto& fold : folds) {
      EXPECT_FALSE(fold.empty()) << n;
      for (const Index j : fold) ++held[static_cast<std::size_t>(j)];
    }
    EXPECT_TRUE(std::all_of(held.begin(), held.end(), [](int k) { return k == 1; })) << n;
  }
  EXPECT_THROW((void)dse::crossFitFoldsOf(1, 8, 5), dse::InvalidArgument);
}

}  // namespace
