#pragma once
// Property checks for ScoreModels, the ones dse runs on its own models, for users to run on
// theirs (in the spirit of Ceres' manifold_test_utils.h). Each returns a gtest AssertionResult:
//
//   EXPECT_TRUE(dse::testing::scoreModelPropertiesHold(model));
//
//   batchMatchesRows           the batch result equals evaluating every row alone
//   isDeterministic            the same call gives the same bits (fresh and reused workspaces)
//   hasFiniteNoise             the prediction is finite on the given input
//   workspaceReuseMatches      a workspace used on a batch of another size first gives the same bits
//   vjpMatchesCentralDifferences  noiseVjp against central differences of predictNoise
//
// Entries compare as |a - b| <= tolerance * (1 + |b|); tolerance 0 demands identical values
// (determinism and workspace reuse always do).
// Requires GoogleTest (link GTest::gtest).

#include <cmath>
#include <cstdint>
#include <exception>
#include <limits>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "dse/batch.hpp"
#include "dse/diffusion/score_model.hpp"
#include "dse/diffusion/score_model_arguments.hpp"
#include "dse/error.hpp"
#include "dse/rng.hpp"
#include "dse/testing/property_check.hpp"

namespace dse::testing {

struct ScoreModelCheckOptions {
  Index batch = 6;         // rows of the random inputs
  std::uint64_t seed = 0;  // of the random inputs, a_t ~ N(0, input_scale^2), obs ~ N(0, 1)
  double input_scale = 1.0;
  std::vector<int> steps{};  // diffusion steps to check; empty: {0, T / 2, T - 1} for a model
                             // that declares T, else {0, 1, 10}
  // batchMatchesRows; unset: 1000 epsilon of the model's Scalar. Dense matrix products take other
  // kernel paths (and summation orders) for other batch sizes, so exact equality is too strict.
  std::optional<double> batch_tolerance{};
  bool check_vjp = true;   // for DifferentiableScoreModels
  double vjp_step = 1e-6;  // central-difference step
  double vjp_tolerance = 1e-6;
};

namespace detail {

template <class Scalar>
::testing::AssertionResult compareBatches(const char* what, const Batch<Scalar>& actual, const Batch<Scalar>& expected,
                                          double tolerance) {
  if (actual.rows() != expected.rows() || actual.cols() != expected.cols())
    return ::testing::AssertionFailure() << what << ": shapes differ, " << actual.rows() << " x " << actual.cols()
                                         << " vs " << expected.rows() << " x " << expected.cols();
  for (Index i = 0; i < actual.rows(); ++i)
    for (Index j = 0; j < actual.cols(); ++j) {
      const double a = static_cast<double>(actual(i, j)), b = static_cast<double>(expected(i, j));
      const bool same = tolerance == 0.0 ? (a == b || (std::isnan(a) && std::isnan(b)))
                                         : std::abs(a - b) <= tolerance * (1.0 + std::abs(b));
      if (!same) {
        std::ostringstream values;
        values.precision(17);
        values << a << ", expected " << b;
        return ::testing::AssertionFailure() << what << ": entry (" << i << ", " << j << ") is " << values.str()
                                             << " (tolerance " << tolerance << ")";
      }
    }
  return ::testing::AssertionSuccess();
}

template <class Scalar>
Batch<Scalar> normalBatch(Rng& rng, Index rows, Index cols, double scale) {
  Batch<Scalar> out(rows, cols);
  for (Index i = 0; i < rows; ++i)
    for (Index j = 0; j < cols; ++j) out(i, j) = static_cast<Scalar>(scale * rng.normal());
  return out;
}

template <ScoreModel M>
Batch<typename M::Scalar> noise(const M& model, ConstBatchRef<typename M::Scalar> a_t, int t,
                                ConstBatchRef<typename M::Scalar> obs, WorkspaceOf<M>& ws) {
  Batch<typename M::Scalar> eps(a_t.rows(), a_t.cols());
  dse::predictNoise(model, a_t, t, obs, eps, ws);
  return eps;
}

template <ScoreModel M>
Batch<typename M::Scalar> noise(const M& model, ConstBatchRef<typename M::Scalar> a_t, int t,
                                ConstBatchRef<typename M::Scalar> obs) {
  WorkspaceOf<M> ws;
  return noise(model, a_t, t, obs, ws);
}

// The diffusion steps a suite checks: `steps`, or {0, T / 2, T - 1} for a model that declares T,
// else {0, 1, 10}.
template <class M>
std::vector<int> stepsToCheck(const M& model, const std::vector<int>& steps) {
  if (!steps.empty()) return steps;
  const int T = declaredTrainSteps(model);
  return T > 0 ? std::vector<int>{0, T / 2, T - 1} : std::vector<int>{0, 1, 10};
}

// The linearized suites' points: at each step t checked (options.steps, see stepsToCheck), random
// a_t, another batch `other` that the workspace moves on to at the next step checked `other_t`
// (the first, for the last), observations and a cotangent, drawn from options.seed in that order;
// check(t, other_t, a_t, other, obs, cotangent) until one fails.
template <class M, class Options, class Check>
::testing::AssertionResult forEachLinearizationPoint(const M& model, const Options& options, Check&& check) {
  using S = typename M::Scalar;
  const std::vector<int> steps = stepsToCheck(model, options.steps);
  Rng rng(options.seed);
  for (std::size_t k = 0; k < steps.size(); ++k) {
    const int t = steps[k], other_t = steps[(k + 1) % steps.size()];
    const Batch<S> a_t = normalBatch<S>(rng, options.batch, model.actionDim(), options.input_scale);
    const Batch<S> other = normalBatch<S>(rng, options.batch, model.actionDim(), options.input_scale);
    const Batch<S> obs = normalBatch<S>(rng, options.batch, model.observationDim(), 1.0);
    const Batch<S> cotangent = normalBatch<S>(rng, options.batch, model.actionDim(), 1.0);
    if (auto r = check(t, other_t, a_t, other, obs, cotangent); !r) return r;
  }
  return ::testing::AssertionSuccess();
}

}  // namespace detail

// The prediction for the batch equals the predictions for each row alone.
template <ScoreModel M>
::testing::AssertionResult batchMatchesRows(const M& model, ConstBatchRef<typename M::Scalar> a_t, int t,
                                            ConstBatchRef<typename M::Scalar> obs, double tolerance = 0.0) {
  using S = typename M::Scalar;
  return detail::guarded("batchMatchesRows", [&]() -> ::testing::AssertionResult {
    const Batch<S> batch = detail::noise(model, a_t, t, obs);
    Batch<S> rows(a_t.rows(), a_t.cols());
    for (Index i = 0; i < a_t.rows(); ++i) {
      const Batch<S> row = a_t.row(i);
      const Batch<S> obs_row = obs.rows() == a_t.rows() ? Batch<S>(obs.row(i)) : Batch<S>(1, 0);
      rows.row(i) = detail::noise(model, row, t, obs_row);
    }
    return detail::compareBatches(("batchMatchesRows at t = " + std::to_string(t)).c_str(), batch, rows, tolerance);
  });
}

// Two calls on the same input, with fresh and with reused workspaces, give identical bits.
template <ScoreModel M>
::testing::AssertionResult isDeterministic(const M& model, ConstBatchRef<typename M::Scalar> a_t, int t,
                                           ConstBatchRef<typename M::Scalar> obs) {
  using S = typename M::Scalar;
  return detail::guarded("isDeterministic", [&]() -> ::testing::AssertionResult {
    const Batch<S> first = detail::noise(model, a_t, t, obs);
    const Batch<S> fresh = detail::noise(model, a_t, t, obs);
    WorkspaceOf<M> ws;
    detail::noise(model, a_t, t, obs, ws);
    const Batch<S> reused = detail::noise(model, a_t, t, obs, ws);
    const std::string what = "isDeterministic at t = " + std::to_string(t);
    if (auto r = detail::compareBatches(what.c_str(), fresh, first, 0.0); !r) return r;
    return detail::compareBatches((what + ", reused workspace").c_str(), reused, first, 0.0);
  });
}

// Every entry of the prediction is finite.
template <ScoreModel M>
::testing::AssertionResult hasFiniteNoise(const M& model, ConstBatchRef<typename M::Scalar> a_t, int t,
                                          ConstBatchRef<typename M::Scalar> obs) {
  using S = typename M::Scalar;
  return detail::guarded("hasFiniteNoise", [&]() -> ::testing::AssertionResult {
    const Batch<S> eps = detail::noise(model, a_t, t, obs);
    for (Index i = 0; i < eps.rows(); ++i)
      for (Index j = 0; j < eps.cols(); ++j)
        if (!std::isfinite(static_cast<double>(eps(i, j))))
          return ::testing::AssertionFailure() << "hasFiniteNoise at t = " << t << ": entry (" << i << ", " << j
                                               << ") is " << static_cast<double>(eps(i, j));
    return ::testing::AssertionSuccess();
  });
}

// A workspace first used on the batch stacked twice (another size), then on the batch itself,
// gives the bits of a fresh workspace.
template <ScoreModel M>
::testing::AssertionResult workspaceReuseMatches(const M& model, ConstBatchRef<typename M::Scalar> a_t, int t,
                                                 ConstBatchRef<typename M::Scalar> obs) {
  using S = typename M::Scalar;
  return detail::guarded("workspaceReuseMatches", [&]() -> ::testing::AssertionResult {
    const Batch<S> expected = detail::noise(model, a_t, t, obs);
    Batch<S> doubled(2 * a_t.rows(), a_t.cols());
    doubled << a_t, a_t;
    Batch<S> doubled_obs(obs.rows() == a_t.rows() ? 2 * obs.rows() : 0, obs.cols());
    if (obs.rows() == a_t.rows()) doubled_obs << obs, obs;
    WorkspaceOf<M> ws;
    detail::noise(model, doubled, t, doubled_obs, ws);
    const Batch<S> reused = detail::noise(model, a_t, t, obs, ws);
    return detail::compareBatches(("workspaceReuseMatches at t = " + std::to_string(t)).c_str(), reused, expected, 0.0);
  });
}

// grad(i, j) = cotangent(i, :) d eps(i, :) / d a_t(i, j) against
//   cotangent(i, :) (eps(a_t + h e_j) - eps(a_t - h e_j))(i, :) / (2 h),
// perturbing column j of every row at once (rows are independent samples).
template <DifferentiableScoreModel M>
::testing::AssertionResult vjpMatchesCentralDifferences(const M& model, ConstBatchRef<typename M::Scalar> a_t, int t,
                                                        ConstBatchRef<typename M::Scalar> obs,
                                                        ConstBatchRef<typename M::Scalar> cotangent, double step,
                                                        double tolerance) {
  using S = typename M::Scalar;
  return detail::guarded("vjpMatchesCentralDifferences", [&]() -> ::testing::AssertionResult {
    WorkspaceOf<M> ws;
    Batch<S> grad(a_t.rows(), a_t.cols());
    dse::noiseVjp(model, a_t, t, obs, cotangent, grad, ws);
    Batch<S> numeric(a_t.rows(), a_t.cols());
    Batch<S> shifted = a_t;
    for (Index j = 0; j < a_t.cols(); ++j) {
      shifted.col(j).array() = a_t.col(j).array() + S(step);
      const Batch<S> plus = detail::noise(model, shifted, t, obs, ws);
      shifted.col(j).array() = a_t.col(j).array() - S(step);
      const Batch<S> minus = detail::noise(model, shifted, t, obs, ws);
      shifted.col(j) = a_t.col(j);
      numeric.col(j) = ((cotangent.array() * (plus - minus).array()).rowwise().sum() / S(2 * step)).matrix();
    }
    return detail::compareBatches(("vjpMatchesCentralDifferences at t = " + std::to_string(t)).c_str(), grad, numeric,
                                  tolerance);
  });
}

// Every property above on random inputs drawn from options.seed, at each of options.steps.
template <ScoreModel M>
::testing::AssertionResult scoreModelPropertiesHold(const M& model, const ScoreModelCheckOptions& options = {}) {
  using S = typename M::Scalar;
  Rng rng(options.seed);
  for (const int t : detail::stepsToCheck(model, options.steps)) {
    const Batch<S> a_t = detail::normalBatch<S>(rng, options.batch, model.actionDim(), options.input_scale);
    const Batch<S> obs = detail::normalBatch<S>(rng, options.batch, model.observationDim(), 1.0);
    const Batch<S> cotangent = detail::normalBatch<S>(rng, options.batch, model.actionDim(), 1.0);
    if (auto r = hasFiniteNoise(model, a_t, t, obs); !r) return r;
    if (auto r = isDeterministic(model, a_t, t, obs); !r) return r;
    const double batch_tolerance =
        options.batch_tolerance.value_or(1000.0 * static_cast<double>(std::numeric_limits<S>::epsilon()));
    if (auto r = batchMatchesRows(model, a_t, t, obs, batch_tolerance); !r) return r;
    if (auto r = workspaceReuseMatches(model, a_t, t, obs); !r) return r;
    if constexpr (DifferentiableScoreModel<M>) {
      // Type-erased models are statically differentiable; ask the instance.
      bool differentiable = true;
      if constexpr (requires { model.isDifferentiable(); }) differentiable = model.isDifferentiable();
      if (options.check_vjp && differentiable) {
        if (auto r =
                vjpMatchesCentralDifferences(model, a_t, t, obs, cotangent, options.vjp_step, options.vjp_tolerance);
            !r)
          return r;
      }
    }
  }
  return ::testing::AssertionSuccess();
}

}  // namespace dse::testing
