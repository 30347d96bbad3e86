#pragma once
// Mish (Misra 2019; PyTorch's nn.Mish, the activation of Diffusion Policy's U-Net), element-wise,
// with one exp per entry:
//
//   mish(z)  = z tanh(softplus(z)) = z r,   r = n / (n + 2),   n = e^z (e^z + 2)
//   mish'(z) = r + z (1 - r)(1 + r) sigmoid(z),   sigmoid(z) = e^z / (1 + e^z)
//
// (tanh(log(1 + e^z)) = ((1 + e^z)^2 - 1) / ((1 + e^z)^2 + 1) gives r.) The exponent is capped at
// kMishCeiling = 20: there n + 2 rounds to n in float and double, so r is exactly 1 and the values
// are unchanged, while e^z can no longer overflow. Below kMishFloor (-80 in float, -700 in double,
// as the MLP's SiLU) z is held at the floor: large negative inputs give tiny normal numbers
// (|mish| < 2e-33 in float) instead of subnormals, which x86 processes far more slowly; the slope
// there is the one at the floor (|slope| < 1e-32). n = e^z (e^z + 2) and (1 - r)(1 + r) are formed
// so that no intermediate is subnormal either. Thread-safe: pure functions of their arguments.

#include <algorithm>
#include <type_traits>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/models/layers/elementwise_arguments.hpp"
#include "dse/models/layers/subnormal_floor.hpp"

namespace dse {

inline constexpr double kMishCeiling = 20.0;
template <class Scalar>
inline constexpr Scalar kMishFloor = kSubnormalFloor<Scalar>;

namespace detail {

// e^z is needed several times: it is evaluated once per segment into a small stack array.
inline constexpr Index kMishSegment = 256;

// Calls body(z, e, i, j, n) for segments z = the clamped entries (i, j .. j + n) and e = their exp.
template <class Scalar, class Body>
void forEachMishSegment(const ConstBatchRef<Scalar>& z, Body&& body) {
  Eigen::Array<Scalar, kMishSegment, 1> zl, e;
  for (Index i = 0; i < z.rows(); ++i)
    for (Index j = 0; j < z.cols(); j += kMishSegment) {
      const Index n = std::min(kMishSegment, z.cols() - j);
      auto zn = zl.head(n);
      auto en = e.head(n);
      zn = z.row(i).segment(j, n).transpose().array().max(kMishFloor<Scalar>);
      en = zn.min(Scalar(kMishCeiling)).exp();
      body(zn, en, i, j, n);
    }
}

}  // namespace detail

// out = mish(z), element-wise; out may be z. DimensionMismatch unless the sizes agree.
template <class Scalar>
void mish(ConstBatchRef<Scalar> z, BatchRef<Scalar> out) {
  detail::checkElementwiseSizes("mish", z.rows(), z.cols(), out.rows(), out.cols());
  detail::forEachMishSegment<Scalar>(z, [&](const auto& zl, const auto& e, Index i, Index j, Index n) {
    const auto nn = e * (e + Scalar(2));
    out.row(i).segment(j, n).transpose().array() = zl * nn / (nn + Scalar(2));
  });
}

// d = d * mish'(z), element-wise: the reverse mode of mish given dL/dmish in d. d must not alias z.
// DimensionMismatch unless the sizes agree.
template <class Scalar>
void mishBackward(ConstBatchRef<Scalar> z, BatchRef<Scalar> d) {
  detail::checkElementwiseSizes("mishBackward", z.rows(), z.cols(), d.rows(), d.cols());
  Eigen::Array<Scalar, detail::kMishSegment, 1> r;
  detail::forEachMishSegment<Scalar>(z, [&](const auto& zl, const auto& e, Index i, Index j, Index n) {
    auto rn = r.head(n);
    const auto nn = e * (e + Scalar(2));
    rn = nn / (nn + Scalar(2));
    d.row(i).segment(j, n).transpose().array() *= rn + zl * (Scalar(1) - rn) * (Scalar(1) + rn) * (e / (Scalar(1) + e));
  });
}

}  // namespace dse
