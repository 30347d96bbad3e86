#pragma once
// Property checks for LinearizingScoreModels (dse/diffusion/linearizing_score_model.hpp), the ones
// dse runs on its own models, for users to run on theirs. Each returns a gtest AssertionResult:
//
//   EXPECT_TRUE(dse::testing::linearizingScoreModelPropertiesHold(mlp));
//
//   linearizedNoiseMatchesNoise  predictNoise(..., ws, lin) gives predictNoise's bits
//   linearizedVjpMatchesVjp      noiseVjp(lin, ...) gives noiseVjp's bits at the point lin was
//                                recorded, after the workspace has moved on to another point
//
// Both compare bit for bit (NaN equal to NaN): the weight search's reverse pass takes the VJP from
// the linearization, and a test holds it to the gradient of the plain VJP.
// Requires GoogleTest (link GTest::gtest).

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include "dse/batch.hpp"
#include "dse/diffusion/linearizing_score_model.hpp"
#include "dse/testing/property_check.hpp"
#include "dse/testing/score_model_properties.hpp"

namespace dse::testing {

struct LinearizingScoreModelCheckOptions {
  Index batch = 6;         // rows of the random inputs
  std::uint64_t seed = 0;  // of the random inputs, a_t ~ N(0, input_scale^2), obs ~ N(0, 1)
  double input_scale = 1.0;
  std::vector<int> steps{};  // empty: as ScoreModelCheckOptions::steps
};

// The noise of the recording call predictNoise(a_t, t, obs, eps, ws, lin) is predictNoise's.
template <LinearizingScoreModel M>
::testing::AssertionResult linearizedNoiseMatchesNoise(const M& model, ConstBatchRef<typename M::Scalar> a_t, int t,
                                                       ConstBatchRef<typename M::Scalar> obs) {
  using S = typename M::Scalar;
  return detail::guarded("linearizedNoiseMatchesNoise", [&]() -> ::testing::AssertionResult {
    const Batch<S> expected = detail::noise(model, a_t, t, obs);
    WorkspaceOf<M> ws;
    typename M::Linearization lin;
    Batch<S> recorded(a_t.rows(), a_t.cols());
    model.predictNoise(a_t, t, obs, recorded, ws, lin);
    return detail::compareBatches(("linearizedNoiseMatchesNoise at t = " + std::to_string(t)).c_str(), recorded,
                                  expected, 0.0);
  });
}

// lin recorded at (a_t, t, obs); the workspace then predicts at (other_a_t, other_t, obs); the VJP
// from lin is noiseVjp(a_t, t, obs, cotangent) with a fresh workspace, bit for bit. So lin, not the
// workspace, must hold what the VJP needs.
template <LinearizingScoreModel M>
::testing::AssertionResult linearizedVjpMatchesVjp(const M& model, ConstBatchRef<typename M::Scalar> a_t, int t,
                                                   ConstBatchRef<typename M::Scalar> obs,
                                                   ConstBatchRef<typename M::Scalar> cotangent,
                                                   ConstBatchRef<typename M::Scalar> other_a_t, int other_t) {
  using S = typename M::Scalar;
  return detail::guarded("linearizedVjpMatchesVjp", [&]() -> ::testing::AssertionResult {
    Batch<S> expected(a_t.rows(), a_t.cols());
    {
      WorkspaceOf<M> fresh;
      dse::noiseVjp(model, a_t, t, obs, cotangent, expected, fresh);
    }
    WorkspaceOf<M> ws;
    typename M::Linearization lin;
    Batch<S> eps(a_t.rows(), a_t.cols());
    model.predictNoise(a_t, t, obs, eps, ws, lin);
    dse::predictNoise(model, other_a_t, other_t, obs, eps, ws);  // the workspace moves on
    Batch<S> grad(a_t.rows(), a_t.cols());
    model.noiseVjp(std::as_const(lin), a_t, t, obs, cotangent, grad, ws);
    return detail::compareBatches(("linearizedVjpMatchesVjp at t = " + std::to_string(t)).c_str(), grad, expected, 0.0);
  });
}

// Both properties on random inputs drawn from options.seed, at each step; the workspace moves on to
// another random batch at the next step checked (the first, for the last).
template <LinearizingScoreModel M>
::testing::AssertionResult linearizingScoreModelPropertiesHold(const M& model,
                                                               const LinearizingScoreModelCheckOptions& options = {}) {
  return detail::forEachLinearizationPoint(model, options,
                                           [&](int t, int other_t, const auto& a_t, const auto& other, const auto& obs,
                                               const auto& cotangent) -> ::testing::AssertionResult {
                                             if (auto r = linearizedNoiseMatchesNoise(model, a_t, t, obs); !r) return r;
                                             return linearizedVjpMatchesVjp(model, a_t, t, obs, cotangent, other,
                                                                            other_t);
                                           });
}

}  // namespace dse::testing
