#pragma once
// Property checks for LinearizingCompositions (dse/diffusion/linearizing_composition.hpp), the
// ones dse runs on its own compositions, for users to run on theirs. Each returns a gtest
// AssertionResult:
//
//   EXPECT_TRUE(dse::testing::linearizingCompositionPropertiesHold(composition));
//
//   linearizedMemberNoiseMatchesMemberNoise   predictMemberNoise(i, ..., ws, lin) gives the bits of
//                                             predictMemberNoise(i, ..., ws)
//   linearizedMemberVjpMatchesMemberVjp       memberNoiseVjp(i, lin, ...), after the workspace has
//                                             moved on, against central differences of
//                                             predictMemberNoise(i, ...), and bit for bit against
//                                             memberNoiseVjp(i, a_t, ...) where the composition
//                                             offers that call (dse's do)
//
// The weight search's reverse pass reads each member's VJP from the ErasedValue its forward pass
// filled, so a wrong one is a wrong gradient of the search. Central differences compare as
// |a - b| <= tolerance * (1 + |b|).
// Requires GoogleTest (link GTest::gtest).

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include "dse/batch.hpp"
#include "dse/diffusion/linearizing_composition.hpp"
#include "dse/erased_value.hpp"
#include "dse/testing/composed_score_model_properties.hpp"
#include "dse/testing/property_check.hpp"
#include "dse/testing/score_model_properties.hpp"

namespace dse::testing {

struct LinearizingCompositionCheckOptions {
  Index batch = 6;         // rows of the random inputs
  std::uint64_t seed = 0;  // of the random inputs, a_t ~ N(0, input_scale^2), obs ~ N(0, 1)
  double input_scale = 1.0;
  std::vector<int> steps{};  // empty: as ScoreModelCheckOptions::steps
  double vjp_step = 1e-6;    // central-difference step
  double vjp_tolerance = 1e-6;
};

// Member i's noise from the recording call is the plain call's, bit for bit.
template <LinearizingComposition M>
::testing::AssertionResult linearizedMemberNoiseMatchesMemberNoise(const M& model, Index i,
                                                                   ConstBatchRef<typename M::Scalar> a_t, int t,
                                                                   ConstBatchRef<typename M::Scalar> obs) {
  using S = typename M::Scalar;
  return detail::guarded("linearizedMemberNoiseMatchesMemberNoise", [&]() -> ::testing::AssertionResult {
    WorkspaceOf<M> ws;
    const Batch<S> expected = detail::memberNoise(model, i, a_t, t, obs, ws);
    ErasedValue lin;
    Batch<S> recorded(a_t.rows(), a_t.cols());
    model.predictMemberNoise(i, a_t, t, obs, recorded, ws, lin);
    return detail::compareBatches(
        ("linearizedMemberNoiseMatchesMemberNoise, member " + std::to_string(i) + " at t = " + std::to_string(t))
            .c_str(),
        recorded, expected, 0.0);
  });
}

// lin recorded for member i at (a_t, t, obs); the workspace then evaluates every member at
// (other_a_t, other_t); memberNoiseVjp(i, lin, ...) against cotangent times central differences of
// predictMemberNoise(i, ...) in a_t (each column of every row moved at once, rows being
// independent), and against memberNoiseVjp(i, a_t, ...) bit for bit where that call exists.
template <LinearizingComposition M>
::testing::AssertionResult linearizedMemberVjpMatchesMemberVjp(const M& model, Index i,
                                                               ConstBatchRef<typename M::Scalar> a_t, int t,
                                                               ConstBatchRef<typename M::Scalar> obs,
                                                               ConstBatchRef<typename M::Scalar> cotangent,
                                                               ConstBatchRef<typename M::Scalar> other_a_t, int other_t,
                                                               double step, double tolerance) {
  using S = typename M::Scalar;
  return detail::guarded("linearizedMemberVjpMatchesMemberVjp", [&]() -> ::testing::AssertionResult {
    const std::string at =
        "linearizedMemberVjpMatchesMemberVjp, member " + std::to_string(i) + " at t = " + std::to_string(t);
    WorkspaceOf<M> ws;
    ErasedValue lin;
    Batch<S> eps(a_t.rows(), a_t.cols());
    model.predictMemberNoise(i, a_t, t, obs, eps, ws, lin);
    for (Index j = 0; j < model.numMembers(); ++j)
      model.predictMemberNoise(j, other_a_t, other_t, obs, eps, ws);  // the workspace moves on
    Batch<S> grad(a_t.rows(), a_t.cols());
    model.memberNoiseVjp(i, std::as_const(lin), a_t, t, obs, cotangent, grad, ws);

    Batch<S> numeric(a_t.rows(), a_t.cols());
    Batch<S> shifted = a_t;
    for (Index c = 0; c < a_t.cols(); ++c) {
      shifted.col(c).array() = a_t.col(c).array() + S(step);
      const Batch<S> plus = detail::memberNoise(model, i, shifted, t, obs, ws);
      shifted.col(c).array() = a_t.col(c).array() - S(step);
      const Batch<S> minus = detail::memberNoise(model, i, shifted, t, obs, ws);
      shifted.col(c) = a_t.col(c);
      numeric.col(c) = ((cotangent.array() * (plus - minus).array()).rowwise().sum() / S(2 * step)).matrix();
    }
    if (auto r = detail::compareBatches((at + ", against central differences").c_str(), grad, numeric, tolerance); !r)
      return r;
    if constexpr (requires(BatchRef<S> g) { model.memberNoiseVjp(i, a_t, t, obs, cotangent, g, ws); }) {
      Batch<S> plain(a_t.rows(), a_t.cols());
      WorkspaceOf<M> fresh;
      model.memberNoiseVjp(i, a_t, t, obs, cotangent, plain, fresh);
      return detail::compareBatches((at + ", against memberNoiseVjp without lin").c_str(), grad, plain, 0.0);
    }
    return ::testing::AssertionSuccess();
  });
}

// Both properties for every member on random inputs drawn from options.seed, at each step; the
// workspace moves on to another random batch at the next step checked (the first, for the last).
template <LinearizingComposition M>
::testing::AssertionResult linearizingCompositionPropertiesHold(
    const M& model, const LinearizingCompositionCheckOptions& options = {}) {
  return detail::forEachLinearizationPoint(
      model, options,
      [&](int t, int other_t, const auto& a_t, const auto& other, const auto& obs,
          const auto& cotangent) -> ::testing::AssertionResult {
        for (Index i = 0; i < model.numMembers(); ++i) {
          if (auto r = linearizedMemberNoiseMatchesMemberNoise(model, i, a_t, t, obs); !r) return r;
          if (auto r = linearizedMemberVjpMatchesMemberVjp(model, i, a_t, t, obs, cotangent, other, other_t,
                                                           options.vjp_step, options.vjp_tolerance);
              !r)
            return r;
        }
        return ::testing::AssertionSuccess();
      });
}

}  // namespace dse::testing
