#pragma once
// Property checks for WeightObjectives (dse/search/weight_objective.hpp), the ones dse runs on its
// own objectives, for users to run on theirs. Each returns a gtest AssertionResult:
//
//   EXPECT_TRUE(dse::testing::weightObjectivePropertiesHold(objective));
//
//   weightObjectiveValuesAreFinite     finite at the barycentre, every vertex and random points of
//                                      the simplex
//   weightObjectiveIsDeterministic     the same w twice gives the same value, bit for bit (the
//                                      search's line searches and restarts compare values)
//   weightObjectiveCountsEvaluations   value() adds one to numEvaluations(), valueAndGradient() one
//   weightObjectiveGradientIsExact     when hasExactGradient(): valueAndGradient's value is value(w)'s
//                                      bits, and its gradient is central differences of value
//                                      within a relative tolerance
//
// The objective is evaluated, so its counters move; points are drawn from `seed`.
// Requires GoogleTest (link GTest::gtest).

#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/rng.hpp"
#include "dse/search/weight_objective.hpp"
#include "dse/testing/property_check.hpp"

namespace dse::testing {

struct WeightObjectiveCheckOptions {
  int random_points = 3;  // besides the barycentre and the vertices
  std::uint64_t seed = 1;
  double step = 1e-5;       // of the central differences
  double tolerance = 1e-4;  // |exact - numeric| <= tolerance * max(|exact|, 1e-8)
};

namespace detail {

// The barycentre, every vertex, then `random` points drawn uniformly on the simplex.
inline std::vector<Eigen::VectorXd> simplexPoints(Index n, int random, std::uint64_t seed) {
  std::vector<Eigen::VectorXd> points{Eigen::VectorXd::Constant(n, 1.0 / static_cast<double>(n))};
  for (Index i = 0; i < n; ++i) points.push_back(Eigen::VectorXd::Unit(n, i));
  Rng rng(seed);
  for (int p = 0; p < random; ++p) {
    Eigen::VectorXd w(n);
    for (Index i = 0; i < n; ++i) w[i] = -std::log(1.0 - rng.uniform());  // exponential: Dirichlet(1)
    points.push_back(w / w.sum());
  }
  return points;
}

inline std::string weightsText(const Eigen::VectorXd& w) {
  std::string out = "(";
  for (Index i = 0; i < w.size(); ++i) out += (i ? ", " : "") + number(w[i]);
  return out + ")";
}

}  // namespace detail

template <WeightObjective O>
::testing::AssertionResult weightObjectiveValuesAreFinite(O& o, const WeightObjectiveCheckOptions& opt = {}) {
  return detail::guarded("value", [&]() -> ::testing::AssertionResult {
    if (o.numWeights() < 1) return ::testing::AssertionFailure() << "numWeights() = " << o.numWeights();
    for (const Eigen::VectorXd& w : detail::simplexPoints(o.numWeights(), opt.random_points, opt.seed)) {
      const double f = o.value(w);
      if (!std::isfinite(f))
        return ::testing::AssertionFailure() << "value" << detail::weightsText(w) << " = " << detail::number(f);
    }
    return ::testing::AssertionSuccess();
  });
}

template <WeightObjective O>
::testing::AssertionResult weightObjectiveIsDeterministic(O& o, const WeightObjectiveCheckOptions& opt = {}) {
  return detail::guarded("value", [&]() -> ::testing::AssertionResult {
    for (const Eigen::VectorXd& w : detail::simplexPoints(o.numWeights(), opt.random_points, opt.seed)) {
      const double first = o.value(w), second = o.value(w);
      if (!(first == second) && !(std::isnan(first) && std::isnan(second)))
        return ::testing::AssertionFailure() << "value" << detail::weightsText(w) << " = " << detail::number(first)
                                             << ", then " << detail::number(second);
    }
    return ::testing::AssertionSuccess();
  });
}

template <WeightObjective O>
::testing::AssertionResult weightObjectiveCountsEvaluations(O& o, const WeightObjectiveCheckOptions& = {}) {
  return detail::guarded("value", [&]() -> ::testing::AssertionResult {
    const Eigen::VectorXd w = Eigen::VectorXd::Constant(o.numWeights(), 1.0 / static_cast<double>(o.numWeights()));
    const long before = o.numEvaluations();
    (void)o.value(w);
    if (o.numEvaluations() != before + 1)
      return ::testing::AssertionFailure()
             << "value() moved numEvaluations() from " << before << " to " << o.numEvaluations();
    if (o.hasExactGradient()) {
      Eigen::VectorXd g;
      (void)o.valueAndGradient(w, g);
      if (o.numEvaluations() != before + 2)
        return ::testing::AssertionFailure()
               << "valueAndGradient() moved numEvaluations() from " << before + 1 << " to " << o.numEvaluations();
    }
    return ::testing::AssertionSuccess();
  });
}

template <WeightObjective O>
::testing::AssertionResult weightObjectiveGradientIsExact(O& o, const WeightObjectiveCheckOptions& opt = {}) {
  if (!o.hasExactGradient()) return ::testing::AssertionSuccess() << "no exact gradient to check";
  return detail::guarded("valueAndGradient", [&]() -> ::testing::AssertionResult {
    for (const Eigen::VectorXd& w : detail::simplexPoints(o.numWeights(), opt.random_points, opt.seed)) {
      Eigen::VectorXd exact, numeric;
      const double f = o.valueAndGradient(w, exact);
      const double same = centralDifferenceGradient(o, w, numeric, opt.step);
      if (!(f == same))
        return ::testing::AssertionFailure() << "valueAndGradient" << detail::weightsText(w) << " = "
                                             << detail::number(f) << ", value = " << detail::number(same);
      if (exact.size() != o.numWeights())
        return ::testing::AssertionFailure()
               << "the gradient has " << exact.size() << " entries for " << o.numWeights() << " weights";
      const double error = (exact - numeric).norm(), scale = std::max(exact.norm(), 1e-8);
      if (!(error <= opt.tolerance * scale))
        return ::testing::AssertionFailure() << "at " << detail::weightsText(w) << " the gradient "
                                             << detail::weightsText(exact) << " differs from central differences "
                                             << detail::weightsText(numeric) << " by " << detail::number(error);
    }
    return ::testing::AssertionSuccess();
  });
}

// Every check above, the first failure reported.
template <WeightObjective O>
::testing::AssertionResult weightObjectivePropertiesHold(O& o, const WeightObjectiveCheckOptions& opt = {}) {
  for (auto check : {&weightObjectiveValuesAreFinite<O>, &weightObjectiveIsDeterministic<O>,
                     &weightObjectiveCountsEvaluations<O>, &weightObjectiveGradientIsExact<O>}) {
    ::testing::AssertionResult r = check(o, opt);
    if (!r) return r;
  }
  return ::testing::AssertionSuccess();
}

}  // namespace dse::testing
