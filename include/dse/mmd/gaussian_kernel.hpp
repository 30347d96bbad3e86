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
class GaussianKernel {
 public:
  using Scalar = Scalar_;

  // Throws InvalidArgument unless gamma is finite and > 0.
  explicit GaussianKernel(const Scalar& gamma) : gamma_(gamma), half_gamma_(gamma / Scalar(2)) {
    using std::isfinite;
    if (!isfinite(gamma) || !(gamma > Scalar(0)))
      throw InvalidArgument(detail::message("GaussianKernel: gamma must be finite and > 0, got ", gamma));
  }

  [[nodiscard]] const Scalar& gamma() const { return gamma_; }

  // r2 >= 0 (unchecked).
  [[nodiscard]] Scalar value(const Scalar& r2) const {
    using std::exp;
    return exp(-half_gamma_ * r2);
  }

  [[nodiscard]] Scalar derivative(const Scalar& r2) const {
    using std::exp;
    return -half_gamma_ * exp(-half_gamma_ * r2);
  }

 private:
  Scalar gamma_;
  Scalar half_gamma_;
};

static_assert(Kernel<GaussianKernel<double>>);

}  // namespace dse
