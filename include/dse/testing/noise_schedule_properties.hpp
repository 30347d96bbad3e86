#pragma once
// Property checks for NoiseSchedules (dse/diffusion/noise_schedule.hpp), the ones dse runs on its
// own schedules, for users to run on theirs. Each returns a gtest AssertionResult:
//
//   EXPECT_TRUE(dse::testing::noiseSchedulePropertiesHold(dse::BetaSchedule::cosine(100)));
//
//   noiseScheduleHasSteps              numTrainSteps() >= 1
//   noiseScheduleBetasAreValid         beta(t) finite and in (0, 1)
//   noiseScheduleAlphaIsOneMinusBeta   alpha(t) = 1 - beta(t)
//   noiseScheduleAlphaBarIsProduct     alphaBar(t) = prod_{s <= t} alpha(s)
//   noiseScheduleAlphaBarIsDecreasing  alphaBar(t) in (0, 1) and strictly decreasing in t
//
// each for every t in [0, T). The samplers divide by sqrt(alphaBar) and sqrt(1 - alphaBar), and
// the trainer draws a_t = sqrt(alphaBar) a_0 + sqrt(1 - alphaBar) eps, so all of these matter.
// Requires GoogleTest (link GTest::gtest).

#include <cmath>
#include <exception>
#include <sstream>
#include <string>

#include <gtest/gtest.h>

#include "dse/testing/property_check.hpp"

#include "dse/diffusion/noise_schedule.hpp"

namespace dse::testing {

struct NoiseScheduleCheckOptions {
  // |alpha(t) - (1 - beta(t))| <= alpha_tolerance: a schedule that stores alphas and derives betas
  // (or the other way round) is off by an ulp or two.
  double alpha_tolerance = 1e-14;
  // |alphaBar(t) - product| <= alpha_bar_tolerance * product, relative because alphaBar falls to
  // 1e-7 and below at the end of a cosine schedule; the product is taken in long double.
  double alpha_bar_tolerance = 1e-10;
};

namespace detail::schedule {

using namespace dse::testing::detail;  // dse/testing/property_check.hpp

}  // namespace detail::schedule

// numTrainSteps() >= 1 (every other check runs over [0, T)).
template <NoiseSchedule S>
::testing::AssertionResult noiseScheduleHasSteps(const S& schedule) {
  return detail::schedule::guarded("noiseScheduleHasSteps", [&]() -> ::testing::AssertionResult {
    const int T = static_cast<int>(schedule.numTrainSteps());
    if (T < 1)
      return ::testing::AssertionFailure() << "noiseScheduleHasSteps: numTrainSteps() is " << T << ", expected >= 1";
    return ::testing::AssertionSuccess();
  });
}

// beta(t) is finite and in (0, 1) for every t.
template <NoiseSchedule S>
::testing::AssertionResult noiseScheduleBetasAreValid(const S& schedule) {
  return detail::schedule::guarded("noiseScheduleBetasAreValid", [&]() -> ::testing::AssertionResult {
    const int T = static_cast<int>(schedule.numTrainSteps());
    for (int t = 0; t < T; ++t) {
      const double b = static_cast<double>(schedule.beta(t));
      if (!std::isfinite(b) || !(b > 0.0 && b < 1.0))
        return ::testing::AssertionFailure() << "noiseScheduleBetasAreValid at t = " << t << ": beta is "
                                             << detail::schedule::number(b) << ", expected finite and in (0, 1)";
    }
    return ::testing::AssertionSuccess();
  });
}

// alpha(t) = 1 - beta(t) for every t, to the absolute tolerance.
template <NoiseSchedule S>
::testing::AssertionResult noiseScheduleAlphaIsOneMinusBeta(const S& schedule, double tolerance = 1e-14) {
  return detail::schedule::guarded("noiseScheduleAlphaIsOneMinusBeta", [&]() -> ::testing::AssertionResult {
    const int T = static_cast<int>(schedule.numTrainSteps());
    for (int t = 0; t < T; ++t) {
      const double a = static_cast<double>(schedule.alpha(t));
      const double expected = 1.0 - static_cast<double>(schedule.beta(t));
      if (!(std::abs(a - expected) <= tolerance))
        return ::testing::AssertionFailure()
               << "noiseScheduleAlphaIsOneMinusBeta at t = " << t << ": alpha is " << detail::schedule::number(a)
               << ", 1 - beta is " << detail::schedule::number(expected) << " (tolerance " << tolerance << ")";
    }
    return ::testing::AssertionSuccess();
  });
}

// alphaBar(t) = prod_{s <= t} alpha(s) for every t, to the relative tolerance.
template <NoiseSchedule S>
::testing::AssertionResult noiseScheduleAlphaBarIsProduct(const S& schedule, double tolerance = 1e-10) {
  return detail::schedule::guarded("noiseScheduleAlphaBarIsProduct", [&]() -> ::testing::AssertionResult {
    const int T = static_cast<int>(schedule.numTrainSteps());
    long double product = 1.0L;
    for (int t = 0; t < T; ++t) {
      product *= static_cast<long double>(static_cast<double>(schedule.alpha(t)));
      const double expected = static_cast<double>(product);
      const double ab = static_cast<double>(schedule.alphaBar(t));
      if (!(std::abs(ab - expected) <= tolerance * std::abs(expected)))
        return ::testing::AssertionFailure()
               << "noiseScheduleAlphaBarIsProduct at t = " << t << ": alphaBar is " << detail::schedule::number(ab)
               << ", the product of alpha(0.." << t << ") is " << detail::schedule::number(expected)
               << " (relative tolerance " << tolerance << ")";
    }
    return ::testing::AssertionSuccess();
  });
}

// alphaBar(t) is in (0, 1) for every t and strictly decreasing in t.
template <NoiseSchedule S>
::testing::AssertionResult noiseScheduleAlphaBarIsDecreasing(const S& schedule) {
  return detail::schedule::guarded("noiseScheduleAlphaBarIsDecreasing", [&]() -> ::testing::AssertionResult {
    const int T = static_cast<int>(schedule.numTrainSteps());
    double previous = 1.0;
    for (int t = 0; t < T; ++t) {
      const double ab = static_cast<double>(schedule.alphaBar(t));
      if (!std::isfinite(ab) || !(ab > 0.0 && ab < 1.0))
        return ::testing::AssertionFailure() << "noiseScheduleAlphaBarIsDecreasing at t = " << t << ": alphaBar is "
                                             << detail::schedule::number(ab) << ", expected finite and in (0, 1)";
      if (t > 0 && !(ab < previous))
        return ::testing::AssertionFailure()
               << "noiseScheduleAlphaBarIsDecreasing at t = " << t << ": alphaBar " << detail::schedule::number(ab)
               << " is not below alphaBar(" << t - 1 << ") = " << detail::schedule::number(previous);
      previous = ab;
    }
    return ::testing::AssertionSuccess();
  });
}

// Every property above, for every t in [0, T).
template <NoiseSchedule S>
::testing::AssertionResult noiseSchedulePropertiesHold(const S& schedule,
                                                       const NoiseScheduleCheckOptions& options = {}) {
  if (auto r = noiseScheduleHasSteps(schedule); !r) return r;
  if (auto r = noiseScheduleBetasAreValid(schedule); !r) return r;
  if (auto r = noiseScheduleAlphaIsOneMinusBeta(schedule, options.alpha_tolerance); !r) return r;
  if (auto r = noiseScheduleAlphaBarIsProduct(schedule, options.alpha_bar_tolerance); !r) return r;
  return noiseScheduleAlphaBarIsDecreasing(schedule);
}

}  // namespace dse::testing
