#pragma once
// Property checks for Kernels (dse/mmd/kernel.hpp), the ones dse runs on its own kernels, for
// users to run on theirs. Each returns a gtest AssertionResult:
//
//   EXPECT_TRUE(dse::testing::kernelPropertiesHold(dse::RationalQuadraticKernel<float>(2.0f)));
//
//   kernelGammaIsValid                          gamma() is finite and > 0
//   kernelValueAtZeroIsOne                      value(0) = 1
//   kernelValuesAreValid                        on a grid of r2: value finite, in (0, 1], non-increasing
//   kernelDerivativeMatchesCentralDifferences   derivative(r2) against central differences of value
//   kernelGramMatrixIsPositiveSemidefinite      the Gram matrix of random 3-D points has no eigenvalue
//                                               below -tolerance
//   kernelDerivativeMatchesAutodiff             for ceres::Jet scalars: the Jet part of value(r2) with
//                                               dr2 = 1 equals derivative(r2)
//
// Every check reads the kernel through its Scalar, which may be float, double or ceres::Jet (whose
// real part .a is what is checked; this header does not include Ceres). r2 is measured in units of
// 1 / gamma, so one set of options fits kernels of any length scale.
// Requires GoogleTest (link GTest::gtest).

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <exception>
#include <limits>
#include <optional>
#include <sstream>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include <gtest/gtest.h>
#include <Eigen/Core>
#include <Eigen/Eigenvalues>

#include "dse/batch.hpp"
#include "dse/mmd/kernel.hpp"
#include "dse/rng.hpp"
#include "dse/testing/property_check.hpp"

namespace dse::testing {

struct KernelCheckOptions {
  // The grid r2 = max_r2 * i / (grid_points - 1), i in [0, grid_points), max_r2 in units of
  // 1 / gamma. 20 / gamma keeps the Gaussian at exp(-10), far above float's underflow.
  double max_r2 = 20.0;
  int grid_points = 201;
  // Central-difference step in units of 1 / gamma, and the tolerance of
  //   |derivative - difference| <= tolerance * (gamma + |difference|).
  // Unset: cbrt(epsilon) and 100 epsilon^(2/3) of the kernel's (real) scalar, the step that
  // balances truncation against rounding and the error it leaves.
  std::optional<double> derivative_step{};
  std::optional<double> derivative_tolerance{};
  // The Gram matrix: gram_points points in 3-D, each coordinate ~ N(0, gram_scale^2 / gamma).
  Index gram_points = 40;
  double gram_scale = 1.0;
  std::uint64_t seed = 0;
  // Smallest eigenvalue allowed: -tolerance. Unset: 1000 gram_points epsilon (the Gram entries
  // are rounded in the kernel's scalar, and a perturbation E moves eigenvalues by up to |E|_2).
  std::optional<double> gram_tolerance{};
  // kernelDerivativeMatchesAutodiff, Jet scalars only: relative to gamma + |derivative|. Unset:
  // 1000 epsilon of the Jet's real type (both sides are exact formulas, rounded differently).
  std::optional<double> autodiff_tolerance{};
};

namespace detail::kernel {

using namespace dse::testing::detail;  // dse/testing/property_check.hpp

template <Kernel K>
double gamma(const K& k) {
  return real(static_cast<typename K::Scalar>(k.gamma()));
}

template <Kernel K>
double value(const K& k, double r2) {
  using S = typename K::Scalar;
  return real(static_cast<S>(k.value(S(r2))));
}

template <Kernel K>
double derivative(const K& k, double r2) {
  using S = typename K::Scalar;
  return real(static_cast<S>(k.derivative(S(r2))));
}

// The grid in absolute units of r2 (the kernel's gamma must be valid).
template <Kernel K>
std::vector<double> grid(const K& k, const KernelCheckOptions& options) {
  const double scale = options.max_r2 / gamma(k);
  const int n = std::max(options.grid_points, 2);
  std::vector<double> r2(static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i) r2[std::size_t(i)] = scale * i / (n - 1);
  return r2;
}

}  // namespace detail::kernel

// gamma() is finite and > 0 (the other checks measure r2 in units of 1 / gamma).
template <Kernel K>
::testing::AssertionResult kernelGammaIsValid(const K& k) {
  return detail::kernel::guarded("kernelGammaIsValid", [&]() -> ::testing::AssertionResult {
    const double g = detail::kernel::gamma(k);
    if (!std::isfinite(g) || !(g > 0.0))
      return ::testing::AssertionFailure()
             << "kernelGammaIsValid: gamma() is " << detail::kernel::number(g) << ", expected finite and > 0";
    return ::testing::AssertionSuccess();
  });
}

// value(0) = 1 (to tolerance; the shipped kernels give exactly 1).
template <Kernel K>
::testing::AssertionResult kernelValueAtZeroIsOne(const K& k, double tolerance = 0.0) {
  return detail::kernel::guarded("kernelValueAtZeroIsOne", [&]() -> ::testing::AssertionResult {
    const double v = detail::kernel::value(k, 0.0);
    if (!(std::abs(v - 1.0) <= tolerance))
      return ::testing::AssertionFailure() << "kernelValueAtZeroIsOne: value(0) is " << detail::kernel::number(v)
                                           << ", expected 1 (tolerance " << tolerance << ")";
    return ::testing::AssertionSuccess();
  });
}

// At every r2 of the grid: value(r2) is finite, in (0, 1], and no larger than at the previous r2.
template <Kernel K>
::testing::AssertionResult kernelValuesAreValid(const K& k, const std::vector<double>& r2) {
  return detail::kernel::guarded("kernelValuesAreValid", [&]() -> ::testing::AssertionResult {
    double previous = std::numeric_limits<double>::infinity();
    for (std::size_t i = 0; i < r2.size(); ++i) {
      const double v = detail::kernel::value(k, r2[i]);
      const std::string at = "kernelValuesAreValid at r2 = " + detail::kernel::number(r2[i]);
      if (!std::isfinite(v)) return ::testing::AssertionFailure() << at << ": value is " << v << ", not finite";
      if (!(v > 0.0 && v <= 1.0))
        return ::testing::AssertionFailure() << at << ": value " << detail::kernel::number(v) << " is outside (0, 1]";
      if (v > previous)
        return ::testing::AssertionFailure()
               << at << ": value " << detail::kernel::number(v)
               << " exceeds the value at r2 = " << detail::kernel::number(r2[i - 1]) << ", "
               << detail::kernel::number(previous) << " (the kernel must be non-increasing in r2)";
      previous = v;
    }
    return ::testing::AssertionSuccess();
  });
}

// derivative(r2) against (value(r2 + h) - value(r2 - h)) / (2 h) at every r2 of the grid, each
// moved up to h so that r2 - h >= 0 (kernels are defined for r2 >= 0 only). step h is absolute,
// in units of r2; entries compare as |a - b| <= tolerance * (gamma + |b|).
template <Kernel K>
::testing::AssertionResult kernelDerivativeMatchesCentralDifferences(const K& k, const std::vector<double>& r2,
                                                                     double step, double tolerance) {
  using S = typename K::Scalar;
  return detail::kernel::guarded("kernelDerivativeMatchesCentralDifferences", [&]() -> ::testing::AssertionResult {
    const double g = detail::kernel::gamma(k);
    for (const double grid_r2 : r2) {
      // Evaluate the differences in the kernel's scalar, at points it represents exactly.
      const double x = detail::kernel::real(S(std::max(grid_r2, step)));
      const double plus = detail::kernel::real(S(x + step)), minus = detail::kernel::real(S(x - step));
      const double numeric = (detail::kernel::value(k, plus) - detail::kernel::value(k, minus)) / (plus - minus);
      const double analytic = detail::kernel::derivative(k, x);
      if (!(std::abs(analytic - numeric) <= tolerance * (g + std::abs(numeric))))
        return ::testing::AssertionFailure()
               << "kernelDerivativeMatchesCentralDifferences at r2 = " << detail::kernel::number(x)
               << ": derivative is " << detail::kernel::number(analytic) << ", central difference "
               << detail::kernel::number(numeric) << " (step " << step << ", tolerance " << tolerance << ")";
    }
    return ::testing::AssertionSuccess();
  });
}

// The Gram matrix G(i, j) = value(|x_i - x_j|^2) of the points (columns of a 3 x N matrix, r2
// computed in double) has no eigenvalue below -tolerance. A Kernel is positive definite, so every
// such matrix is positive semi-definite; a stationary function of r2 that is not (e.g. 1 - gamma r2,
// or exp(-(gamma r2)^2)) shows negative eigenvalues on enough random points.
template <Kernel K>
::testing::AssertionResult kernelGramMatrixIsPositiveSemidefinite(const K& k, const Eigen::Matrix3Xd& points,
                                                                  double tolerance) {
  return detail::kernel::guarded("kernelGramMatrixIsPositiveSemidefinite", [&]() -> ::testing::AssertionResult {
    const Index n = points.cols();
    Eigen::MatrixXd gram(n, n);
    for (Index j = 0; j < n; ++j)
      for (Index i = 0; i <= j; ++i) {
        const double v = detail::kernel::value(k, (points.col(i) - points.col(j)).squaredNorm());
        if (!std::isfinite(v))
          return ::testing::AssertionFailure() << "kernelGramMatrixIsPositiveSemidefinite: entry (" << i << ", " << j
                                               << ") is " << v << ", not finite";
        gram(i, j) = gram(j, i) = v;
      }
    const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> solver(gram, Eigen::EigenvaluesOnly);
    if (solver.info() != Eigen::Success)
      return ::testing::AssertionFailure() << "kernelGramMatrixIsPositiveSemidefinite: the eigensolver failed";
    const double smallest = solver.eigenvalues()[0];  // ascending
    if (!(smallest >= -tolerance))
      return ::testing::AssertionFailure()
             << "kernelGramMatrixIsPositiveSemidefinite: the Gram matrix of " << n << " points has the eigenvalue "
             << detail::kernel::number(smallest) << " (tolerance " << tolerance << ")";
    return ::testing::AssertionSuccess();
  });
}

// For a kernel on ceres::Jet: value(r2) with the dual part dr2 = e_0 carries dk/dr2 in its dual
// part, which must equal derivative(r2)'s real part: |a - b| <= tolerance * (gamma + |b|).
template <Kernel K>
requires(detail::kernel::JetLike<typename K::Scalar>)::testing::AssertionResult
    kernelDerivativeMatchesAutodiff(const K& k, const std::vector<double>& r2, double tolerance) {
  using S = typename K::Scalar;
  return detail::kernel::guarded("kernelDerivativeMatchesAutodiff", [&]() -> ::testing::AssertionResult {
    const double g = detail::kernel::gamma(k);
    for (const double x : r2) {
      S seeded(x);
      if (seeded.v.size() == 0) return ::testing::AssertionSuccess();  // a Jet without dual parts
      seeded.v.setZero();
      seeded.v[0] = 1;
      const S value = k.value(seeded);
      const double autodiff = static_cast<double>(value.v[0]);
      const double analytic = detail::kernel::derivative(k, x);
      if (!(std::abs(autodiff - analytic) <= tolerance * (g + std::abs(analytic))))
        return ::testing::AssertionFailure()
               << "kernelDerivativeMatchesAutodiff at r2 = " << detail::kernel::number(x)
               << ": the Jet part of value is " << detail::kernel::number(autodiff) << ", derivative "
               << detail::kernel::number(analytic) << " (tolerance " << tolerance << ")";
    }
    return ::testing::AssertionSuccess();
  });
}

// Every property above on the grid and the random points of options.
template <Kernel K>
::testing::AssertionResult kernelPropertiesHold(const K& k, const KernelCheckOptions& options = {}) {
  using S = typename K::Scalar;
  if (auto r = kernelGammaIsValid(k); !r) return r;
  if (auto r = kernelValueAtZeroIsOne(k); !r) return r;
  const double g = detail::kernel::gamma(k);
  const std::vector<double> r2 = detail::kernel::grid(k, options);
  if (auto r = kernelValuesAreValid(k, r2); !r) return r;
  const double eps = detail::kernel::epsilon<S>();
  const double step = options.derivative_step.value_or(std::cbrt(eps)) / g;
  const double tolerance = options.derivative_tolerance.value_or(100.0 * std::pow(eps, 2.0 / 3.0));
  if (auto r = kernelDerivativeMatchesCentralDifferences(k, r2, step, tolerance); !r) return r;
  if constexpr (detail::kernel::JetLike<S>) {
    if (auto r = kernelDerivativeMatchesAutodiff(k, r2, options.autodiff_tolerance.value_or(1000.0 * eps)); !r)
      return r;
  }
  Rng rng(options.seed);
  Eigen::Matrix3Xd points(3, options.gram_points);
  const double sigma = options.gram_scale / std::sqrt(g);
  for (Index j = 0; j < points.cols(); ++j)
    for (Index i = 0; i < 3; ++i) points(i, j) = sigma * rng.normal();
  const double gram_tolerance =
      options.gram_tolerance.value_or(1000.0 * static_cast<double>(options.gram_points) * eps);
  return kernelGramMatrixIsPositiveSemidefinite(k, points, gram_tolerance);
}

}  // namespace dse::testing
