#pragma once
// Property checks for EnergyScoreModels (dse/diffusion/energy_score_model.hpp), the ones dse runs
// on its own models, for users to run on theirs. Each returns a gtest AssertionResult:
//
//   EXPECT_TRUE(dse::testing::energyScoreModelPropertiesHold(model, model.schedule()));
//
//   energiesAreDeterministic   one finite energy per row, the same bits again (reused and fresh
//                              workspaces)
//   energyBatchMatchesRows     the energies of the batch are those of each row alone
//   energyGradientIsNoise      eps = sqrt(1 - abar_t) grad E: sqrt(1 - abar_t) times central
//                              differences of energy() against predictNoise
//
// abar_t comes from the schedule the model is exact for, passed in (the concept does not ask a
// model to hold one). MALA (dse/diffusion/corrector.hpp) proposes with the noise and accepts with
// the energy, so an energy whose gradient is not the noise keeps the wrong distribution invariant.
// Entries compare as |a - b| <= tolerance * (1 + |b|).
// Requires GoogleTest (link GTest::gtest).

#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/diffusion/energy_score_model.hpp"
#include "dse/diffusion/noise_schedule.hpp"
#include "dse/rng.hpp"
#include "dse/testing/property_check.hpp"
#include "dse/testing/score_model_properties.hpp"

namespace dse::testing {

struct EnergyScoreModelCheckOptions {
  Index batch = 6;         // rows of the random inputs
  std::uint64_t seed = 0;  // of the random inputs, a_t ~ N(0, input_scale^2), obs ~ N(0, 1)
  double input_scale = 1.0;
  std::vector<int> steps{};  // empty: {0, T / 2, T - 1} of the schedule
  double step = 1e-5;        // central-difference step (in the model's Scalar)
  double tolerance = 1e-6;
  double batch_tolerance = 1e-12;  // energyBatchMatchesRows (energies are in double)
};

namespace detail {

template <EnergyScoreModel M>
Eigen::VectorXd energies(const M& model, ConstBatchRef<typename M::Scalar> a_t, int t,
                         ConstBatchRef<typename M::Scalar> obs, WorkspaceOf<M>& ws) {
  Eigen::VectorXd e(a_t.rows());
  dse::energy(model, a_t, t, obs, e, ws);
  return e;
}

}  // namespace detail

// energy() gives one finite entry per row, and the same bits on a second call with the same
// workspace and with a fresh one.
template <EnergyScoreModel M>
::testing::AssertionResult energiesAreDeterministic(const M& model, ConstBatchRef<typename M::Scalar> a_t, int t,
                                                    ConstBatchRef<typename M::Scalar> obs) {
  return detail::guarded("energiesAreDeterministic", [&]() -> ::testing::AssertionResult {
    const std::string at = "energiesAreDeterministic at t = " + std::to_string(t);
    WorkspaceOf<M> ws, fresh;
    const Eigen::VectorXd first = detail::energies(model, a_t, t, obs, ws);
    for (Index i = 0; i < first.size(); ++i)
      if (!std::isfinite(first[i]))
        return ::testing::AssertionFailure() << at << ": row " << i << " has the energy " << first[i];
    const Eigen::VectorXd again = detail::energies(model, a_t, t, obs, ws);
    const Eigen::VectorXd with_fresh = detail::energies(model, a_t, t, obs, fresh);
    if (auto r = detail::compareBatches((at + ", the same workspace again").c_str(), Batch<double>(again),
                                        Batch<double>(first), 0.0);
        !r)
      return r;
    return detail::compareBatches((at + ", a fresh workspace").c_str(), Batch<double>(with_fresh), Batch<double>(first),
                                  0.0);
  });
}

// The energies of the batch equal each row's energy alone.
template <EnergyScoreModel M>
::testing::AssertionResult energyBatchMatchesRows(const M& model, ConstBatchRef<typename M::Scalar> a_t, int t,
                                                  ConstBatchRef<typename M::Scalar> obs, double tolerance) {
  using S = typename M::Scalar;
  return detail::guarded("energyBatchMatchesRows", [&]() -> ::testing::AssertionResult {
    WorkspaceOf<M> ws;
    const Eigen::VectorXd batch = detail::energies(model, a_t, t, obs, ws);
    Eigen::VectorXd rows(a_t.rows());
    for (Index i = 0; i < a_t.rows(); ++i) {
      const Batch<S> row = a_t.row(i);
      const Batch<S> obs_row = obs.rows() == a_t.rows() ? Batch<S>(obs.row(i)) : Batch<S>(1, 0);
      rows[i] = detail::energies(model, row, t, obs_row, ws)[0];
    }
    return detail::compareBatches(("energyBatchMatchesRows at t = " + std::to_string(t)).c_str(), Batch<double>(batch),
                                  Batch<double>(rows), tolerance);
  });
}

// eps(:, j) against sqrt(1 - alpha_bar) (E(a_t + h e_j) - E(a_t - h e_j)) / (2 h), column j of every
// row moved at once (rows are independent samples).
template <EnergyScoreModel M>
::testing::AssertionResult energyGradientIsNoise(const M& model, ConstBatchRef<typename M::Scalar> a_t, int t,
                                                 ConstBatchRef<typename M::Scalar> obs, double alpha_bar, double step,
                                                 double tolerance) {
  using S = typename M::Scalar;
  return detail::guarded("energyGradientIsNoise", [&]() -> ::testing::AssertionResult {
    WorkspaceOf<M> ws;
    const Batch<S> eps = detail::noise(model, a_t, t, obs, ws);
    const double sigma = std::sqrt(1.0 - alpha_bar);
    Batch<double> numeric(a_t.rows(), a_t.cols());
    Batch<S> shifted = a_t;
    for (Index j = 0; j < a_t.cols(); ++j) {
      shifted.col(j).array() = a_t.col(j).array() + S(step);
      const Eigen::VectorXd plus = detail::energies(model, shifted, t, obs, ws);
      const Eigen::VectorXd up = shifted.col(j).template cast<double>();
      shifted.col(j).array() = a_t.col(j).array() - S(step);
      const Eigen::VectorXd minus = detail::energies(model, shifted, t, obs, ws);
      const Eigen::VectorXd down = shifted.col(j).template cast<double>();
      shifted.col(j) = a_t.col(j);
      // Divide by the step each entry actually took (a_t + h rounds in S).
      numeric.col(j) = sigma * ((plus - minus).array() / (up - down).array()).matrix();
    }
    return detail::compareBatches(("energyGradientIsNoise at t = " + std::to_string(t)).c_str(),
                                  Batch<double>(eps.template cast<double>()), numeric, tolerance);
  });
}

// Every property above on random inputs drawn from options.seed, at each step.
template <EnergyScoreModel M, NoiseSchedule Schedule>
::testing::AssertionResult energyScoreModelPropertiesHold(const M& model, const Schedule& schedule,
                                                          const EnergyScoreModelCheckOptions& options = {}) {
  using S = typename M::Scalar;
  std::vector<int> steps = options.steps;
  if (steps.empty()) {
    const int T = static_cast<int>(schedule.numTrainSteps());
    steps = {0, T / 2, T - 1};
  }
  Rng rng(options.seed);
  for (const int t : steps) {
    const Batch<S> a_t = detail::normalBatch<S>(rng, options.batch, model.actionDim(), options.input_scale);
    const Batch<S> obs = detail::normalBatch<S>(rng, options.batch, model.observationDim(), 1.0);
    if (auto r = energiesAreDeterministic(model, a_t, t, obs); !r) return r;
    if (auto r = energyBatchMatchesRows(model, a_t, t, obs, options.batch_tolerance); !r) return r;
    const double alpha_bar = static_cast<double>(schedule.alphaBar(t));
    if (auto r = energyGradientIsNoise(model, a_t, t, obs, alpha_bar, options.step, options.tolerance); !r) return r;
  }
  return ::testing::AssertionSuccess();
}

}  // namespace dse::testing
