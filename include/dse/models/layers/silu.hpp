#pragma once
// SiLU (Elfwing et al. 2018; PyTorch's nn.SiLU, the activation of the MLP and of DiT's condition),
// element-wise:
//
//   silu(z)  = z s,             s = sigmoid(z)
//   silu'(z) = s + silu(z) (1 - s)
//
// Eigen's logistic cannot overflow for any z. Below kSiluFloor (-80 in float, -700 in double) z is
// held at the floor: large negative inputs give tiny normal numbers (|silu| < 2e-33 in float)
// instead of subnormals, which x86 processes far more slowly; the slope there is the one at the
// floor. Thread-safe: pure functions of their arguments.

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/models/layers/elementwise_arguments.hpp"
#include "dse/models/layers/subnormal_floor.hpp"

namespace dse {

template <class Scalar>
inline constexpr Scalar kSiluFloor = kSubnormalFloor<Scalar>;

namespace detail {

// silu'(z) from the sigmoid s and the output h = z s of the forward pass, as an expression.
template <class Scalar, class S, class H>
auto siluSlope(const S& s, const H& h) {
  return s + h * (Scalar(1) - s);
}

}  // namespace detail

// out = silu(z), element-wise; out may be z. DimensionMismatch unless the sizes agree.
template <class Scalar>
void silu(ConstBatchRef<Scalar> z, BatchRef<Scalar> out) {
  detail::checkElementwiseSizes("silu", z.rows(), z.cols(), out.rows(), out.cols());
  const auto zc = z.array().max(kSiluFloor<Scalar>);
  out.array() = zc * zc.logistic();
}

// As silu, keeping sigmoid = s for siluBackward's cheaper form; out may be z, sigmoid may not.
template <class Scalar>
void silu(ConstBatchRef<Scalar> z, BatchRef<Scalar> out, BatchRef<Scalar> sigmoid) {
  detail::checkElementwiseSizes("silu", z.rows(), z.cols(), out.rows(), out.cols());
  detail::checkElementwiseSizes("silu", z.rows(), z.cols(), sigmoid.rows(), sigmoid.cols());
  const auto zc = z.array().max(kSiluFloor<Scalar>);
  sigmoid.array() = zc.logistic();
  out.array() = zc * sigmoid.array();
}

// d = d * silu'(z), element-wise: the reverse mode of silu given dL/dsilu in d. d must not alias z.
// DimensionMismatch unless the sizes agree.
template <class Scalar>
void siluBackward(ConstBatchRef<Scalar> z, BatchRef<Scalar> d) {
  detail::checkElementwiseSizes("siluBackward", z.rows(), z.cols(), d.rows(), d.cols());
  const auto zc = z.array().max(kSiluFloor<Scalar>);
  const auto s = zc.logistic();
  d.array() *= detail::siluSlope<Scalar>(s, zc * s);
}

// The same from the sigmoid and the output that silu(z, out, sigmoid) wrote, without an exp.
template <class Scalar>
void siluBackward(ConstBatchRef<Scalar> sigmoid, ConstBatchRef<Scalar> out, BatchRef<Scalar> d) {
  detail::checkElementwiseSizes("siluBackward", sigmoid.rows(), sigmoid.cols(), d.rows(), d.cols());
  detail::checkElementwiseSizes("siluBackward", out.rows(), out.cols(), d.rows(), d.cols());
  d.array() *= detail::siluSlope<Scalar>(sigmoid.array(), out.array());
}

}  // namespace dse
