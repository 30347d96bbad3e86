#pragma once
// Global-norm gradient clipping (Pascanu et al. 2013; torch.nn.utils.clip_grad_norm_ on one flat
// vector): if ||g||_2 > max_norm, g <- g * max_norm / ||g||_2, so the clipped norm is max_norm and
// the direction is kept. The norm is accumulated in double whatever the scalar, as DdpmTrainer's.

#include <cmath>

#include <Eigen/Core>

#include "dse/error.hpp"
#include "dse/squared_norm.hpp"

namespace dse {

// Clips `grad` (any Eigen vector) in place and returns its norm before clipping.
// InvalidArgument unless max_norm is finite and > 0; NumericalError if grad is not finite.
template <class Derived>
double clipGradientNorm(Eigen::MatrixBase<Derived>& grad, double max_norm) {
  using Scalar = typename Derived::Scalar;
  if (!std::isfinite(max_norm) || max_norm <= 0.0)
    throw InvalidArgument(formatMessage("clipGradientNorm: max_norm = ", max_norm, " is not positive"));
  // The trainer's norm (squaredNormInDouble's lanes), read in place when grad is contiguous.
  double squared = 0.0;
  if constexpr ((Derived::Flags & Eigen::DirectAccessBit) != 0 && Derived::IsVectorAtCompileTime &&
                Derived::InnerStrideAtCompileTime == 1) {
    squared = squaredNormInDouble(grad.derived().data(), grad.size());
  } else {
    const Eigen::Matrix<Scalar, Eigen::Dynamic, 1> flat = grad.reshaped();
    squared = squaredNormInDouble(flat.data(), flat.size());
  }
  const double norm = std::sqrt(squared);
  if (!std::isfinite(norm)) throw NumericalError(formatMessage("clipGradientNorm: the gradient norm is ", norm));
  if (norm > max_norm) grad *= static_cast<Scalar>(max_norm / norm);
  return norm;
}

template <class Derived>
double clipGradientNorm(Eigen::MatrixBase<Derived>&& grad, double max_norm) {
  return clipGradientNorm(grad, max_norm);
}

}  // namespace dse
