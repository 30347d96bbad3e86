#pragma once
// Property checks for ComposedScoreModels (dse/diffusion/composed_score_model.hpp), the ones dse
// runs on its own compositions, for users to run on theirs. Each returns a gtest AssertionResult:
//
//   EXPECT_TRUE(dse::testing::composedScoreModelPropertiesHold(composition));
//
//   composedWeightsAreOnSimplex     numMembers() >= 1 weights, as many as weights() has, each finite
//                                   and >= 0, summing to 1 within kSimplexTolerance
//   memberNoiseIsDeterministic      predictMemberNoise(i, ...) is finite and gives the same bits
//                                   again, with a reused and with a fresh workspace
//   composedNoiseIsWeightedSum      predictNoise = sum_i w_i predictMemberNoise(i, ...) within a
//                                   tolerance (a composition may sum in another order)
//
// The weight search reads each member through predictMemberNoise and differentiates through their
// weighted sum, so a composition whose noise is not that sum gives the search a wrong gradient.
// Entries compare as |a - b| <= tolerance * (1 + |b|).
// Requires GoogleTest (link GTest::gtest).

#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/diffusion/composed_score_model.hpp"
#include "dse/rng.hpp"
#include "dse/testing/property_check.hpp"
#include "dse/testing/score_model_properties.hpp"
#include "dse/weights.hpp"

namespace dse::testing {

struct ComposedScoreModelCheckOptions {
  Index batch = 6;         // rows of the random inputs
  std::uint64_t seed = 0;  // of the random inputs, a_t ~ N(0, input_scale^2), obs ~ N(0, 1)
  double input_scale = 1.0;
  std::vector<int> steps{};  // empty: as ScoreModelCheckOptions::steps
  // composedNoiseIsWeightedSum; unset: 1000 epsilon of the model's Scalar.
  std::optional<double> sum_tolerance{};
};

namespace detail {

template <ComposedScoreModel M>
Batch<typename M::Scalar> memberNoise(const M& model, Index i, ConstBatchRef<typename M::Scalar> a_t, int t,
                                      ConstBatchRef<typename M::Scalar> obs, WorkspaceOf<M>& ws) {
  Batch<typename M::Scalar> eps(a_t.rows(), a_t.cols());
  model.predictMemberNoise(i, a_t, t, obs, eps, ws);
  return eps;
}

}  // namespace detail

// numMembers() >= 1 and weights() has that many entries, each finite and >= 0, summing to 1 within
// kSimplexTolerance (dse/weights.hpp).
template <ComposedScoreModel M>
::testing::AssertionResult composedWeightsAreOnSimplex(const M& model) {
  return detail::guarded("composedWeightsAreOnSimplex", [&]() -> ::testing::AssertionResult {
    const auto fail = [] { return ::testing::AssertionFailure() << "composedWeightsAreOnSimplex: "; };
    const Index n = model.numMembers();
    const Eigen::VectorXd& w = model.weights();
    if (n < 1) return fail() << "numMembers() is " << n << ", expected >= 1";
    if (w.size() != n) return fail() << "weights() has " << w.size() << " entries for " << n << " members";
    double sum = 0.0;
    for (Index i = 0; i < n; ++i) {
      if (!(std::isfinite(w[i]) && w[i] >= 0.0))
        return fail() << "weight " << i << " is " << detail::number(w[i]) << ", expected finite and >= 0";
      sum += w[i];
    }
    if (!(std::abs(sum - 1.0) <= kSimplexTolerance))
      return fail() << "the weights sum to " << detail::number(sum) << ", expected 1 within " << kSimplexTolerance;
    return ::testing::AssertionSuccess();
  });
}

// Member i's noise is finite, and the same bits on a second call with the same workspace and with a
// fresh one.
template <ComposedScoreModel M>
::testing::AssertionResult memberNoiseIsDeterministic(const M& model, Index i, ConstBatchRef<typename M::Scalar> a_t,
                                                      int t, ConstBatchRef<typename M::Scalar> obs) {
  using S = typename M::Scalar;
  return detail::guarded("memberNoiseIsDeterministic", [&]() -> ::testing::AssertionResult {
    const std::string at = "memberNoiseIsDeterministic, member " + std::to_string(i) + " at t = " + std::to_string(t);
    WorkspaceOf<M> ws;
    const Batch<S> first = detail::memberNoise(model, i, a_t, t, obs, ws);
    for (Index r = 0; r < first.rows(); ++r)
      for (Index c = 0; c < first.cols(); ++c)
        if (!std::isfinite(static_cast<double>(first(r, c))))
          return ::testing::AssertionFailure()
                 << at << ": entry (" << r << ", " << c << ") is " << static_cast<double>(first(r, c));
    const Batch<S> again = detail::memberNoise(model, i, a_t, t, obs, ws);
    WorkspaceOf<M> fresh;
    const Batch<S> with_fresh = detail::memberNoise(model, i, a_t, t, obs, fresh);
    if (auto r = detail::compareBatches((at + ", the same workspace again").c_str(), again, first, 0.0); !r) return r;
    return detail::compareBatches((at + ", a fresh workspace").c_str(), with_fresh, first, 0.0);
  });
}

// predictNoise(a_t, t, obs) against sum_i w_i predictMemberNoise(i, a_t, t, obs), summed in double
// over the members of nonzero weight (a composition need not evaluate the others).
template <ComposedScoreModel M>
::testing::AssertionResult composedNoiseIsWeightedSum(const M& model, ConstBatchRef<typename M::Scalar> a_t, int t,
                                                      ConstBatchRef<typename M::Scalar> obs, double tolerance) {
  using S = typename M::Scalar;
  return detail::guarded("composedNoiseIsWeightedSum", [&]() -> ::testing::AssertionResult {
    WorkspaceOf<M> ws;
    const Batch<S> composed = detail::noise(model, a_t, t, obs, ws);
    Eigen::MatrixXd sum = Eigen::MatrixXd::Zero(a_t.rows(), a_t.cols());
    const Eigen::VectorXd& w = model.weights();
    for (Index i = 0; i < model.numMembers(); ++i)
      if (w[i] != 0.0) sum += w[i] * detail::memberNoise(model, i, a_t, t, obs, ws).template cast<double>();
    return detail::compareBatches(("composedNoiseIsWeightedSum at t = " + std::to_string(t)).c_str(),
                                  Batch<double>(composed.template cast<double>()), Batch<double>(sum), tolerance);
  });
}

// Every property above on random inputs drawn from options.seed, at each step, for every member.
template <ComposedScoreModel M>
::testing::AssertionResult composedScoreModelPropertiesHold(const M& model,
                                                            const ComposedScoreModelCheckOptions& options = {}) {
  using S = typename M::Scalar;
  if (auto r = composedWeightsAreOnSimplex(model); !r) return r;
  const double tolerance =
      options.sum_tolerance.value_or(1000.0 * static_cast<double>(std::numeric_limits<S>::epsilon()));
  Rng rng(options.seed);
  for (const int t : detail::stepsToCheck(model, options.steps)) {
    const Batch<S> a_t = detail::normalBatch<S>(rng, options.batch, model.actionDim(), options.input_scale);
    const Batch<S> obs = detail::normalBatch<S>(rng, options.batch, model.observationDim(), 1.0);
    for (Index i = 0; i < model.numMembers(); ++i)
      if (auto r = memberNoiseIsDeterministic(model, i, a_t, t, obs); !r) return r;
    if (auto r = composedNoiseIsWeightedSum(model, a_t, t, obs, tolerance); !r) return r;
  }
  return ::testing::AssertionSuccess();
}

}  // namespace dse::testing
