#pragma once
// How a DDPM trainer draws its minibatches (dse/training/ddpm_trainer.hpp): rows of the dataset
// uniform with replacement, a step t_i uniform in [0, T) and a noise eps_i ~ N(0, I) per row, all
// from one Rng, so that a stream fixes the minibatch.

#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/rng.hpp"

namespace dse {

// One minibatch of `rows` rows and the scratch its noise is drawn in.
template <class Scalar>
struct Minibatch {
  Batch<Scalar> a0, obs, eps;           // rows x actionDim, rows x observationDim, rows x actionDim
  std::vector<int> t;                   // the rows' steps
  Vector<Scalar> uniform_a, uniform_b;  // Box-Muller inputs

  void resize(Index rows, Index action_dim, Index observation_dim) {
    a0.resize(rows, action_dim);
    obs.resize(rows, observation_dim);
    eps.resize(rows, action_dim);
    uniform_a.resize((rows * action_dim + 1) / 2);
    uniform_b.resize((rows * action_dim + 1) / 2);
    t.resize(static_cast<std::size_t>(rows));
  }
};

// Draws minibatches from its copy of a dataset, cast to the model's scalar once: trajectories
// N x actionDim and observations N x observationDim (any rows when observationDim is 0). The
// caller checks the dataset.
template <class Scalar>
class MinibatchSampler {
 public:
  MinibatchSampler() = default;
  MinibatchSampler(ConstBatchRef<double> trajectories, ConstBatchRef<double> observations, int num_train_steps)
      : trajectories_(trajectories.template cast<Scalar>()), num_train_steps_(num_train_steps) {
    observations_.resize(trajectories.rows(), observations.cols());
    if (observations.cols() > 0) observations_ = observations.template cast<Scalar>();
  }

  // Fills every row of `batch` from `rng`: per row its dataset row and step, then the noise.
  void draw(Minibatch<Scalar>& batch, Rng& rng) const {
    const auto n = static_cast<std::uint64_t>(trajectories_.rows());
    const auto num_steps = static_cast<std::uint64_t>(num_train_steps_);
    const bool has_obs = observations_.cols() > 0;
    for (Index i = 0; i < batch.a0.rows(); ++i) {
      const auto row = static_cast<Index>(rng.below(n));
      batch.a0.row(i) = trajectories_.row(row);
      if (has_obs) batch.obs.row(i) = observations_.row(row);
      batch.t[static_cast<std::size_t>(i)] = static_cast<int>(rng.below(num_steps));
    }
    drawNoise(batch, rng);
  }

 private:
  // eps ~ N(0, I) by the Box-Muller transform (dse/rng.hpp) of pairs of Rng uniforms, on whole
  // arrays with Eigen's vectorised log, sin and cos: far faster than one Rng::normal() at a time.
  // The cosine variates fill the first half of eps, the sine variates the rest.
  static void drawNoise(Minibatch<Scalar>& batch, Rng& rng) {
    const Index n = batch.eps.size(), pairs = (n + 1) / 2;
    auto radius = batch.uniform_a.head(pairs).array();
    auto angle = batch.uniform_b.head(pairs).array();
    for (Index k = 0; k < pairs; ++k) {
      const auto [u1, u2] = rng.boxMullerUniforms();
      radius[k] = static_cast<Scalar>(u1);
      angle[k] = static_cast<Scalar>(u2);
    }
    boxMullerPolar(radius, angle);
    Eigen::Map<Vector<Scalar>> eps(batch.eps.data(), n);
    eps.head(pairs).array() = radius * angle.cos();
    eps.tail(n - pairs).array() = radius.head(n - pairs) * angle.head(n - pairs).sin();
  }

  Batch<Scalar> trajectories_, observations_;
  int num_train_steps_ = 1;
};

}  // namespace dse
