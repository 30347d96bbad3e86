#pragma once
// Global-norm gradient clipping (Pascanu et al. 2013; torch.nn.utils.clip_grad_norm_ on one flat
// vector): if ||g||_2 > max_norm, g <- g * max_norm / ||g||_2, so the clipped norm is max_norm and
// the direction is kept. The norm is accumulated in double whatever the scalar.

#include <cmath>

#include <Eigen/Core>

#include "dse/error.hpp"

namespace dse {

// Clips `grad` (any Eigen vector) in place and returns its norm before clipping.
// InvalidArgument unless max_norm is finite and > 0; NumericalError if grad is not finite.
template <class Derived>
double clipGradientNorm(Eigen::MatrixBase<Derived>& grad, double max_norm) {
  using Scalar = typename Derived::Scalar;
  if (!std::isfinite(max_norm) || max_norm <= 0.0)
    throw InvalidArgument(formatMessage("clipGradientNorm: max_norm = ", max_norm, " is not positive"));
  const double norm = std::sqrt(grad.template cast<double>().squaredNorm());
  if (!std::isfinite(norm)) throw NumericalError(formatMessage("clipGradientNorm: the gradient norm is ", norm));
  if (norm > max_norm) grad *= static_cast<Scalar>(max_norm / norm);
  return norm;
}

template <class Derived>
double clipGradientNorm(Eigen::MatrixBase<Derived>&& grad, double max_norm) {
  return clipGradientNorm(grad, max_norm);
}

}  // namespace dse
