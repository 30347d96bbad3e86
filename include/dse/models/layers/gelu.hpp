#pragma once
// GELU in its tanh approximation (Hendrycks & Gimpel 2016; PyTorch's nn.GELU(approximate="tanh"),
// the activation of DiT's MLP), element-wise:
//
//   gelu(z)  = z (1 + tanh(u)) / 2,        u = sqrt(2 / pi) (z + 0.044715 z^3)
//   gelu'(z) = (1 + tanh(u)) / 2 + z (1 - tanh(u)^2) sqrt(2 / pi) (1 + 3 * 0.044715 z^2) / 2
//
// The cubic is evaluated at z clamped to [-kGeluSaturation, kGeluSaturation]. Beyond it |u| > 43
// and tanh(u) is exactly +-1 in float and double, so the values are unchanged, while a huge z can
// no longer overflow z^3 into inf * 0 = NaN: gelu(z) is z or -0 there, with slope 1 or 0.
// Thread-safe: pure functions of their arguments.

#include <algorithm>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/models/layers/elementwise_arguments.hpp"

namespace dse {

inline constexpr double kGeluSaturation = 10.0;

namespace detail {
inline constexpr double kGeluSqrt2OverPi = 0.79788456080286535588;  // sqrt(2 / pi)
inline constexpr double kGeluCubic = 0.044715;

// tanh(u(z)) for the clamped z, as an expression.
template <class Scalar, class Z>
auto geluTanh(const Z& z) {
  const auto zc = z.cwiseMax(Scalar(-kGeluSaturation)).cwiseMin(Scalar(kGeluSaturation));
  return (Scalar(kGeluSqrt2OverPi) * (zc + Scalar(kGeluCubic) * zc.cube())).tanh();
}
}  // namespace detail

// out = gelu(z), element-wise; out may be z. DimensionMismatch unless the sizes agree.
template <class Scalar>
void gelu(ConstBatchRef<Scalar> z, BatchRef<Scalar> out) {
  detail::checkElementwiseSizes("gelu", z.rows(), z.cols(), out.rows(), out.cols());
  for (Index i = 0; i < z.rows(); ++i) {
    const auto zi = z.row(i).array();
    out.row(i).array() = Scalar(0.5) * zi * (Scalar(1) + detail::geluTanh<Scalar>(zi));
  }
}

// d = d * gelu'(z), element-wise: the reverse mode of gelu given dL/dgelu in d. d must not alias z.
// DimensionMismatch unless the sizes agree.
template <class Scalar>
void geluBackward(ConstBatchRef<Scalar> z, BatchRef<Scalar> d) {
  detail::checkElementwiseSizes("geluBackward", z.rows(), z.cols(), d.rows(), d.cols());
  // tanh(u) is needed twice: evaluate it once per segment into a small stack array.
  constexpr Index kSegment = 256;
  Eigen::Array<Scalar, kSegment, 1> t;
  for (Index i = 0; i < z.rows(); ++i)
    for (Index j = 0; j < z.cols(); j += kSegment) {
      const Index n = std::min(kSegment, z.cols() - j);
      const auto zi = z.row(i).segment(j, n).transpose().array();
      const auto zc = zi.cwiseMax(Scalar(-kGeluSaturation)).cwiseMin(Scalar(kGeluSaturation));
      auto tn = t.head(n);
      tn = detail::geluTanh<Scalar>(zi);
      const auto du = Scalar(detail::kGeluSqrt2OverPi) * (Scalar(1) + Scalar(3 * detail::kGeluCubic) * zc.square());
      d.row(i).segment(j, n).transpose().array() *=
          Scalar(0.5) * (Scalar(1) + tn) + Scalar(0.5) * zc * (Scalar(1) - tn.square()) * du;
    }
}

}  // namespace dse
