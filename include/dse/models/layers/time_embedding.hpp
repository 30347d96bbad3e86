#pragma once
// The sinusoidal embedding of a diffusion step, as in the reference denoiser (MlpDenoiser) and
// Diffusion Policy's SinusoidalPosEmb, sine half first:
//
//   half = size / 2,   f_k = exp(-ln(10000) * k / half),   k = 0 .. half-1
//   emb(t) = [sin(t f_0), ..., sin(t f_{half-1}), cos(t f_0), ..., cos(t f_{half-1})]
//
// Evaluated in double and rounded once to Scalar, so float and double models see the same embedding
// up to that rounding.

#include <cmath>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"

namespace dse {

// Writes emb(t) into `out`, whose size must be even and positive (DimensionMismatch otherwise).
template <class Derived>
void sinusoidalTimeEmbedding(double t, Eigen::DenseBase<Derived>& out) {
  using Scalar = typename Derived::Scalar;
  const Index size = out.size();
  if (size <= 0 || size % 2 != 0)
    throw DimensionMismatch(formatMessage("sinusoidalTimeEmbedding: size must be even and positive, got ", size));
  const Index half = size / 2;
  const double log_base = std::log(10000.0) / static_cast<double>(half);
  for (Index k = 0; k < half; ++k) {
    const double angle = t * std::exp(-log_base * static_cast<double>(k));
    out(k) = static_cast<Scalar>(std::sin(angle));
    out(half + k) = static_cast<Scalar>(std::cos(angle));
  }
}

// Overload for temporaries such as a matrix row: sinusoidalTimeEmbedding(t, m.row(i)).
template <class Derived>
void sinusoidalTimeEmbedding(double t, Eigen::DenseBase<Derived>&& out) {
  sinusoidalTimeEmbedding(t, out);
}

}  // namespace dse
