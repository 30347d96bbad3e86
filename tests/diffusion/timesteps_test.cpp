#include "dse/diffusion/timesteps.hpp"

#include <gtest/gtest.h>

#include <vector>

#include "dse/diffusion/sampling_plan.hpp"

namespace {

using dse::TimestepSpacing;
using Steps = std::vector<int>;

TEST(Timesteps, DiffusersListsAtT100N10) {
  EXPECT_EQ(dse::inferenceTimesteps(100, 10, TimestepSpacing::kLeading),
            (Steps{90, 80, 70, 60, 50, 40, 30, 20, 10, 0}));
  EXPECT_EQ(dse::inferenceTimesteps(100, 10, TimestepSpacing::kTrailing),
            (Steps{99, 89, 79, 69, 59, 49, 39, 29, 19, 9}));
  EXPECT_EQ(dse::inferenceTimesteps(100, 10, TimestepSpacing::kLinspace),
            (Steps{99, 88, 77, 66, 55, 44, 33, 22, 11, 0}));
  EXPECT_EQ(dse::inferenceTimesteps(100, 10), dse::inferenceTimesteps(100, 10, TimestepSpacing::kLeading));
}

TEST(Timesteps, UnevenStridesRoundHalfToEven) {
  // T = 1000, n = 13 trailing: round(1000 - k * 76.923...) - 1 (the diffusers issue #9261 case).
  EXPECT_EQ(dse::inferenceTimesteps(1000, 13, TimestepSpacing::kTrailing),
            (Steps{999, 922, 845, 768, 691, 614, 537, 461, 384, 307, 230, 153, 76}));
  // leading: floor(1000 / 13) = 76.
  EXPECT_EQ(dse::inferenceTimesteps(1000, 13, TimestepSpacing::kLeading).front(), 12 * 76);
  // linspace(0, 9, 4) = 0, 3, 6, 9; linspace(0, 99, 3) = 0, 49.5 -> 50 (half to even), 99.
  EXPECT_EQ(dse::inferenceTimesteps(10, 4, TimestepSpacing::kLinspace), (Steps{9, 6, 3, 0}));
  EXPECT_EQ(dse::inferenceTimesteps(100, 3, TimestepSpacing::kLinspace), (Steps{99, 50, 0}));
  // trailing T = 10, n = 4: 10, 7.5 -> 8, 5, 2.5 -> 2, minus 1.
  EXPECT_EQ(dse::inferenceTimesteps(10, 4, TimestepSpacing::kTrailing), (Steps{9, 7, 4, 1}));
}

TEST(Timesteps, EveryCountGivesStrictlyDecreasingStepsInRange) {
  for (const int T : {1, 7, 100, 1000})
    for (int n = 1; n <= T; n += (T > 100 ? 37 : 1))
      for (const auto spacing : {TimestepSpacing::kLeading, TimestepSpacing::kTrailing, TimestepSpacing::kLinspace}) {
        const Steps steps = dse::inferenceTimesteps(T, n, spacing);
        ASSERT_EQ(static_cast<int>(steps.size()), n);
        ASSERT_GE(steps.back(), 0);
        ASSERT_LT(steps.front(), T);
        for (std::size_t k = 1; k < steps.size(); ++k) ASSERT_LT(steps[k], steps[k - 1]) << T << " " << n;
      }
  // n = T visits every step under each spacing.
  Steps all(100);
  for (int t = 0; t < 100; ++t) all[static_cast<std::size_t>(t)] = 99 - t;
  for (const auto spacing : {TimestepSpacing::kLeading, TimestepSpacing::kTrailing, TimestepSpacing::kLinspace})
    EXPECT_EQ(dse::inferenceTimesteps(100, 100, spacing), all);
  EXPECT_EQ(dse::inferenceTimesteps(100, 1, TimestepSpacing::kLeading), Steps{0});
  EXPECT_EQ(dse::inferenceTimesteps(100, 1, TimestepSpacing::kTrailing), Steps{99});
  EXPECT_EQ(dse::inferenceTimesteps(100, 1, TimestepSpacing::kLinspace), Steps{0});
}

TEST(Timesteps, RejectsCountsOutsideOneToT) {
  EXPECT_THROW(static_cast<void>(dse::inferenceTimesteps(100, 101)), dse::InvalidArgument);
  EXPECT_THROW(static_cast<void>(dse::inferenceTimesteps(100, 0)), dse::InvalidArgument);
  EXPECT_THROW(static_cast<void>(dse::inferenceTimesteps(100, -3)), dse::InvalidArgument);
  EXPECT_THROW(static_cast<void>(dse::inferenceTimesteps(0, 1)), dse::InvalidArgument);
  const auto schedule = dse::BetaSchedule::cosine(100);
  EXPECT_THROW(static_cast<void>(dse::makeDdpmPlan(schedule, {.num_inference_steps = 101})), dse::InvalidArgument);
  EXPECT_THROW(static_cast<void>(dse::makeDdimPlan(schedule, {.num_inference_steps = 101})), dse::InvalidArgument);
  EXPECT_THROW(static_cast<void>(dse::makeDdpmPlan(schedule, {.num_inference_steps = -1})), dse::InvalidArgument);
  // 0 means every training step.
  EXPECT_EQ(dse::makeDdpmPlan(schedule).numSteps(), 100);
  EXPECT_EQ(dse::makeDdimPlan(schedule).numSteps(), 100);
}

// DDIM's previous step comes from the list, not from t - T / n: for T = 1000, n = 13 trailing the
// stride formula gives 999 -> 923, the list 999 -> 922.
TEST(Timesteps, DdimPreviousStepComesFromTheList) {
  const auto schedule = dse::BetaSchedule::linear(1000);
  for (const auto spacing : {TimestepSpacing::kTrailing, TimestepSpacing::kLinspace, TimestepSpacing::kLeading}) {
    const auto plan = dse::makeDdimPlan(schedule, {.num_inference_steps = 13, .spacing = spacing});
    const Steps list = dse::inferenceTimesteps(1000, 13, spacing);
    ASSERT_EQ(plan.numSteps(), 13);
    for (std::size_t k = 0; k < list.size(); ++k) {
      const auto& step = plan.steps[k];
      EXPECT_EQ(step.t, list[k]);
      const int prev = k + 1 < list.size() ? list[k + 1] : -1;
      EXPECT_EQ(step.t_prev, prev);
      EXPECT_EQ(step.alpha_bar_prev, prev >= 0 ? schedule.alphaBar(prev) : 1.0);
    }
  }
  const auto trailing = dse::makeDdimPlan(schedule, {.num_inference_steps = 13, .spacing = TimestepSpacing::kTrailing});
  EXPECT_EQ(trailing.steps[0].t, 999);
  EXPECT_EQ(trailing.steps[0].t_prev, 922);
  EXPECT_NE(trailing.steps[0].t_prev, 999 - 1000 / 13);
  // linspace T = 100, n = 10: 99 -> 88, where t - T / n would give 89.
  const auto linspace = dse::makeDdimPlan(dse::BetaSchedule::cosine(100),
                                          {.num_inference_steps = 10, .spacing = TimestepSpacing::kLinspace});
  EXPECT_EQ(linspace.steps[0].t_prev, 88);
}

}  // namespace
