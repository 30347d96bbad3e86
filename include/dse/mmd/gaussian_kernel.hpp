#pragma once
// The Gaussian (RBF) kernel in the same parameterisation as RationalQuadraticKernel:
//
//   k(r2) = exp(-gamma / 2 * r2),           dk/d(r2) = -gamma / 2 * exp(-gamma / 2 * r2),
//
// with gamma > 0 in units of 1 / r2, i.e. gamma = 1 / sigma^2 for the length scale sigma.

#include <cmath>

#include "dse/error.hpp"
#include "dse/mmd/kernel.hpp"

namespace dse {

template <class Scalar_ = double>
class GaussianKernel : public detail::HalfGammaKernel<Scalar_> {
 public:
  using Scalar = Scalar_;

  // Throws InvalidArgument unless gamma is finite and > 0.
  explicit GaussianKernel(const Scalar& gamma) : detail::HalfGammaKernel<Scalar>("GaussianKernel", gamma) {}

  // r2 >= 0 (unchecked).
  [[nodiscard]] Scalar value(const Scalar& r2) const {
    using std::exp;
    return exp(-this->half_gamma_ * r2);
  }

  [[nodiscard]] Scalar derivative(const Scalar& r2) const {
    using std::exp;
    return -this->half_gamma_ * exp(-this->half_gamma_ * r2);
  }
};

static_assert(Kernel<GaussianKernel<double>>);

}  // namespace dse
