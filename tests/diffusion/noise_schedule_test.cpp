#include "dse/diffusion/noise_schedule.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <vector>

namespace {

// Agreement to the printed digits of the reference values (the published schedules): within half a
// unit of the last digit shown.
void expectPrinted(double actual, double printed, double last_digit) {
  EXPECT_NEAR(actual, printed, 0.5 * last_digit) << "printed " << printed;
}

TEST(NoiseSchedule, CosineAnchorsAtT100) {
  const auto s = dse::BetaSchedule::cosine(100);
  ASSERT_EQ(s.numTrainSteps(), 100);
  EXPECT_EQ(s.kind(), dse::BetaSchedule::Kind::kCosine);
  expectPrinted(s.beta(0), 6.3128e-4, 1e-8);
  expectPrinted(s.beta(1), 1.1169e-3, 1e-7);
  expectPrinted(s.beta(98), 0.74994, 1e-5);
  EXPECT_EQ(s.beta(99), 0.999);  // the cap max_beta
  expectPrinted(s.alphaBar(0), 0.999369, 1e-6);
  expectPrinted(s.alphaBar(49), 0.493844, 1e-6);
  expectPrinted(s.alphaBar(98), 2.4286e-4, 1e-8);
  expectPrinted(s.alphaBar(99), 2.4286e-7, 1e-11);
}

TEST(NoiseSchedule, AlphaBarIsTheProductOfAlphas) {
  for (const auto& s : {dse::BetaSchedule::cosine(100), dse::BetaSchedule::linear(1000)}) {
    long double product = 1.0L;
    for (int t = 0; t < s.numTrainSteps(); ++t) {
      EXPECT_EQ(s.alpha(t), 1.0 - s.beta(t));
      product *= 1.0L - static_cast<long double>(s.beta(t));
      ASSERT_NEAR(s.alphaBar(t), static_cast<double>(product), 1e-13 * static_cast<double>(product)) << "t = " << t;
      if (t > 0) {
        ASSERT_LT(s.alphaBar(t), s.alphaBar(t - 1));
      }
    }
  }
}

TEST(NoiseSchedule, LinearIsDdpmLinspace) {
  const auto s = dse::BetaSchedule::linear(1000, 1e-4, 0.02);
  EXPECT_EQ(s.kind(), dse::BetaSchedule::Kind::kLinear);
  EXPECT_DOUBLE_EQ(s.beta(0), 1e-4);
  EXPECT_DOUBLE_EQ(s.beta(999), 0.02);
  EXPECT_NEAR(s.beta(500), 1e-4 + (0.02 - 1e-4) * 500.0 / 999.0, 1e-17);
  for (int t = 1; t < 1000; ++t) ASSERT_NEAR(s.beta(t) - s.beta(t - 1), (0.02 - 1e-4) / 999.0, 1e-15);
  // DDPM's T = 1000 linear schedule ends at abar ~ 4.04e-5 (close to zero terminal SNR).
  EXPECT_NEAR(s.alphaBar(999), 4.0358e-5, 1e-8);
  EXPECT_DOUBLE_EQ(dse::BetaSchedule::linear(1, 0.3, 0.5).beta(0), 0.3);
}

TEST(NoiseSchedule, RejectsBadBetasAndSteps) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (const double bad : {0.0, 1.0, -0.1, 1.5, nan, std::numeric_limits<double>::infinity()})
    EXPECT_THROW(dse::BetaSchedule(std::vector<double>{0.1, bad, 0.2}), dse::InvalidArgument) << bad;
  EXPECT_THROW(dse::BetaSchedule(std::vector<double>{}), dse::InvalidArgument);
  EXPECT_THROW(dse::BetaSchedule::linear(0), dse::InvalidArgument);
  EXPECT_THROW(dse::BetaSchedule::cosine(0), dse::InvalidArgument);
  EXPECT_THROW(dse::BetaSchedule::cosine(100, 1.0), dse::InvalidArgument);
  EXPECT_THROW(dse::BetaSchedule::linear(10, 0.0, 0.02), dse::InvalidArgument);
  const auto s = dse::BetaSchedule::cosine(10);
  EXPECT_THROW(static_cast<void>(s.alphaBar(10)), dse::InvalidArgument);
  EXPECT_THROW(static_cast<void>(s.beta(-1)), dse::InvalidArgument);
  try {
    dse::BetaSchedule(std::vector<double>{0.1, 1.5});
    FAIL() << "no exception";
  } catch (const dse::InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("betas[1] = 1.5"), std::string::npos) << e.what();
  }
}

}  // namespace
