#pragma once
// How a DDPM trainer draws its minibatches (dse/training/ddpm_trainer.hpp): rows of the dataset
// uniform with replacement, a step t_i uniform in [0, T) and a noise eps_i ~ N(0, I) per row, all
// from one Rng, so that a stream fixes the minibatch.

#include <cmath>
#include <cstdint>
#include <type_traits>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/rng.hpp"

namespace dse {

namespace detail {

// out[i] = radius[i] * cos(angle[i]) (Sine: sin), with the same bits as Eigen's array expression
// `radius * angle.cos()` on an AVX-512 build: the elements before out's first 64-byte boundary and
// after the last whole 16 lanes through std::cos / std::sin, the 16-lane blocks between through
// Eigen's vectorised sine and cosine, taken as two 8-lane halves. The halves run the same
// polynomial lane by lane; what they avoid is GCC 12's warning inside the 512-bit integer shifts
// of Eigen's psincos_float (avx512fintrin.h's deliberately undefined operand, GCC bug 105593).
template <bool Sine>
inline void radiusTimesCosOrSin(const float* radius, const float* angle, float* out, Index size) {
  const auto scalar = [&](Index i) { out[i] = radius[i] * (Sine ? std::sin(angle[i]) : std::cos(angle[i])); };
#if defined(EIGEN_VECTORIZE_AVX512)
  using Half = Eigen::internal::Packet8f;
  constexpr Index kLanes = 16;
  const Index start = Eigen::internal::first_aligned<64>(out, size);
  const Index end = start + (size - start) / kLanes * kLanes;
  for (Index i = 0; i < start; ++i) scalar(i);
  for (Index i = start; i < end; i += 8) {
    using namespace Eigen::internal;
    const Half a = ploadu<Half>(angle + i);
    pstoreu(out + i, pmul(ploadu<Half>(radius + i), Sine ? psin(a) : pcos(a)));
  }
  for (Index i = end; i < size; ++i) scalar(i);
#else
  Eigen::Map<Eigen::ArrayXf> y(out, size);
  const Eigen::Map<const Eigen::ArrayXf> r(radius, size), a(angle, size);
  if constexpr (Sine)
    y = r * a.sin();
  else
    y = r * a.cos();
  (void)scalar;
#endif
}

}  // namespace detail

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
    if constexpr (std::is_same_v<Scalar, float>) {
      detail::radiusTimesCosOrSin<false>(radius.data(), angle.data(), eps.data(), pairs);
      detail::radiusTimesCosOrSin<true>(radius.data(), angle.data(), eps.data() + pairs, n - pairs);
    } else {
      eps.head(pairs).array() = radius * angle.cos();
      eps.tail(n - pairs).array() = radius.head(n - pairs) * angle.head(n - pairs).sin();
    }
  }

  Batch<Scalar> trajectories_, observations_;
  int num_train_steps_ = 1;
};

}  // namespace dse
