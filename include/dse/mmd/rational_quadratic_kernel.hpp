#pragma once
// The second-order rational quadratic kernel of the paper (Sec. III-C, after Das & Yip 2020):
//
//   k(r2) = (1 + gamma / 2 * r2)^-2,        dk/d(r2) = -gamma * (1 + gamma / 2 * r2)^-3,
//
// with gamma > 0 in units of 1 / r2. It equals 1/4 at r2 = 2 / gamma and decays like r2^-2, so
// unlike the Gaussian it keeps a usable gradient far from the data.

#include <cmath>

#include "dse/error.hpp"
#include "dse/mmd/kernel.hpp"

namespace dse {

template <class Scalar_ = double>
class RationalQuadraticKernel : public detail::HalfGammaKernel<Scalar_> {
 public:
  using Scalar = Scalar_;

  // Throws InvalidArgument unless gamma is finite and > 0.
  explicit RationalQuadraticKernel(const Scalar& gamma)
      : detail::HalfGammaKernel<Scalar>("RationalQuadraticKernel", gamma) {}

  // r2 >= 0 (unchecked: this is the innermost loop of every Gram matrix).
  [[nodiscard]] Scalar value(const Scalar& r2) const {
    const Scalar u = Scalar(1) / (Scalar(1) + this->half_gamma_ * r2);
    return u * u;
  }

  [[nodiscard]] Scalar derivative(const Scalar& r2) const {
    const Scalar u = Scalar(1) / (Scalar(1) + this->half_gamma_ * r2);
    return -this->gamma_ * u * u * u;
  }
};

static_assert(Kernel<RationalQuadraticKernel<double>>);

}  // namespace dse
