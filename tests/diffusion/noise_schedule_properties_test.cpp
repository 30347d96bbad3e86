#include "dse/testing/noise_schedule_properties.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <string>
#include <utility>
#include <vector>

#include "dse/diffusion/noise_schedule.hpp"

namespace {

using ::testing::HasSubstr;

// A schedule given by its betas, each of alpha and alphaBar overridable, to break one property at
// a time (BetaSchedule itself refuses the broken betas).
struct BrokenSchedule {
  std::vector<double> betas;
  bool alpha_bar_skips_first = false;  // alphaBar(t) = prod_{s < t}: the off-by-one
  bool alpha_is_beta = false;

  int numTrainSteps() const { return static_cast<int>(betas.size()); }
  double beta(int t) const { return betas.at(std::size_t(t)); }
  double alpha(int t) const { return alpha_is_beta ? beta(t) : 1.0 - beta(t); }
  double alphaBar(int t) const {
    double product = 1.0;
    for (int s = 0; s < (alpha_bar_skips_first ? t : t + 1); ++s) product *= alpha(s);
    return product;
  }
};
static_assert(dse::NoiseSchedule<BrokenSchedule>);

std::vector<double> linearBetas(int T) { return dse::BetaSchedule::linear(T).betas(); }

std::string message(const ::testing::AssertionResult& r) { return r.message(); }

TEST(NoiseScheduleProperties, LinearAndCosineHold) {
  for (const int T : {1, 2, 10, 100, 1000}) {
    EXPECT_TRUE(dse::testing::noiseSchedulePropertiesHold(dse::BetaSchedule::linear(T))) << "T = " << T;
    EXPECT_TRUE(dse::testing::noiseSchedulePropertiesHold(dse::BetaSchedule::cosine(T))) << "T = " << T;
  }
  EXPECT_TRUE(dse::testing::noiseSchedulePropertiesHold(dse::BetaSchedule::linear(50, 1e-3, 0.5)));
  EXPECT_TRUE(dse::testing::noiseSchedulePropertiesHold(dse::BetaSchedule::cosine(100, 0.5)));
  // The hand-written schedule, unbroken, holds too.
  EXPECT_TRUE(dse::testing::noiseSchedulePropertiesHold(BrokenSchedule{linearBetas(100)}));
}

TEST(NoiseScheduleProperties, TheCheckedEndpointsAreTheScheduleOnes) {
  // What the checks walk: the cosine schedule at T = 100 ends at the cap and at alphaBar ~ 2.4e-7,
  // still inside (0, 1).
  const auto s = dse::BetaSchedule::cosine(100);
  EXPECT_EQ(s.beta(99), 0.999);
  EXPECT_NEAR(s.alphaBar(99), 2.4286e-7, 1e-11);
  EXPECT_TRUE(dse::testing::noiseScheduleAlphaBarIsDecreasing(s));
}

TEST(NoiseScheduleProperties, AlphaBarNotTheProductFails) {
  const auto r = dse::testing::noiseSchedulePropertiesHold(BrokenSchedule{linearBetas(100), true});
  EXPECT_FALSE(r);
  EXPECT_THAT(message(r), HasSubstr("noiseScheduleAlphaBarIsProduct at t = 0: alphaBar is 1, the product of "
                                    "alpha(0..0) is 0.99990000000000001"))
      << message(r);
}

TEST(NoiseScheduleProperties, BetaOfOneFails) {
  std::vector<double> betas = linearBetas(10);
  betas.back() = 1.0;
  const auto r = dse::testing::noiseSchedulePropertiesHold(BrokenSchedule{std::move(betas)});
  EXPECT_FALSE(r);
  EXPECT_THAT(message(r), HasSubstr("noiseScheduleBetasAreValid at t = 9: beta is 1, expected finite and in (0, 1)"))
      << message(r);
  // With beta 1 alphaBar reaches 0, which the decreasing check refuses on its own.
  std::vector<double> again = linearBetas(10);
  again.back() = 1.0;
  const auto d = dse::testing::noiseScheduleAlphaBarIsDecreasing(BrokenSchedule{std::move(again)});
  EXPECT_FALSE(d);
  EXPECT_THAT(message(d), HasSubstr("noiseScheduleAlphaBarIsDecreasing at t = 9: alphaBar is 0")) << message(d);
}

TEST(NoiseScheduleProperties, AlphaNotOneMinusBetaFails) {
  const auto r = dse::testing::noiseSchedulePropertiesHold(BrokenSchedule{linearBetas(10), false, true});
  EXPECT_FALSE(r);
  EXPECT_THAT(message(r), HasSubstr("noiseScheduleAlphaIsOneMinusBeta at t = 0: alpha is 0.0001")) << message(r);
}

TEST(NoiseScheduleProperties, NoStepsFails) {
  const auto r = dse::testing::noiseSchedulePropertiesHold(BrokenSchedule{});
  EXPECT_FALSE(r);
  EXPECT_THAT(message(r), HasSubstr("noiseScheduleHasSteps: numTrainSteps() is 0, expected >= 1")) << message(r);
}

TEST(NoiseScheduleProperties, NegativeBetaFailsAndThrowingFailsInsteadOfCrashing) {
  std::vector<double> betas = linearBetas(10);
  betas[3] = -0.01;
  const auto r = dse::testing::noiseSchedulePropertiesHold(BrokenSchedule{std::move(betas)});
  EXPECT_FALSE(r);
  EXPECT_THAT(message(r), HasSubstr("noiseScheduleBetasAreValid at t = 3: beta is -0.01")) << message(r);

  struct Throwing {  // claims 10 steps, holds 5
    std::vector<double> betas = linearBetas(5);
    int numTrainSteps() const { return 10; }
    double beta(int t) const { return betas.at(std::size_t(t)); }
    double alpha(int t) const { return 1.0 - beta(t); }
    double alphaBar(int t) const { return alpha(t); }
  };
  const auto thrown = dse::testing::noiseSchedulePropertiesHold(Throwing{});
  EXPECT_FALSE(thrown);
  EXPECT_THAT(message(thrown), HasSubstr("noiseScheduleBetasAreValid: threw")) << message(thrown);
}

}  // namespace
