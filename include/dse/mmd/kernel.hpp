#pragma once
// The Kernel concept: a stationary positive-definite kernel written as a function of the squared
// distance r2 = |x - x'|^2, which is all MMD-FK needs (paper Eq. 6 applies it per control point).
//
// A Kernel K with scalar type K::Scalar (double, float or ceres::Jet) provides
//   k.value(r2)       -> K::Scalar   k(r2), with k(0) = 1
//   k.derivative(r2)  -> K::Scalar   dk/d(r2), the factor the MMD gradient back-propagates through
//   k.gamma()         -> K::Scalar   the inverse squared length scale gamma > 0, in the units of
//                                    1 / r2 (1/m^2 for positions in metres)
// for every r2 >= 0. Kernels are small immutable values: copy them freely and call them from any
// number of threads.
//
// dse ships RationalQuadraticKernel (the paper's kernel) and GaussianKernel; both are written in
// gamma / 2 * r2 so that one gamma, e.g. from the median heuristic, means the same for either.

#include <cmath>
#include <concepts>

#include "dse/error.hpp"

namespace dse {

namespace detail {
// gamma itself, when finite and > 0; InvalidArgument naming `who` otherwise.
template <class Scalar>
const Scalar& checkedGamma(const char* who, const Scalar& gamma) {
  using std::isfinite;
  if (!isfinite(gamma) || !(gamma > Scalar(0)))
    throw InvalidArgument(formatMessage(who, ": gamma must be finite and > 0, got ", gamma));
  return gamma;
}

// What the shipped kernels hold: gamma, checked, and gamma / 2 (they are written in gamma / 2 * r2).
template <class Scalar_>
class HalfGammaKernel {
 public:
  using Scalar = Scalar_;
  [[nodiscard]] const Scalar& gamma() const { return gamma_; }

 protected:
  HalfGammaKernel(const char* who, const Scalar& gamma)
      : gamma_(checkedGamma(who, gamma)), half_gamma_(gamma_ / Scalar(2)) {}

  Scalar gamma_;
  Scalar half_gamma_;
};
}  // namespace detail

template <class K>
concept Kernel = requires(const K& k, const typename K::Scalar& r2) {
  typename K::Scalar;
  { k.value(r2) } -> std::convertible_to<typename K::Scalar>;
  { k.derivative(r2) } -> std::convertible_to<typename K::Scalar>;
  { k.gamma() } -> std::convertible_to<typename K::Scalar>;
};

}  // namespace dse
