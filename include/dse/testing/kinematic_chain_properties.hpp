#pragma once
// Property checks for KinematicChains, DifferentiableKinematicChains and ManipulatorChains
// (dse/kinematics/kinematic_chain.hpp), the ones dse runs on its own chains, for users to run on
// theirs. Each returns a gtest AssertionResult:
//
//   EXPECT_TRUE(dse::testing::kinematicChainPropertiesHold(dse::fr3Chain<float>()));
//
//   kinematicChainStructureIsValid               dof >= 1, numControlPoints >= 1, weights finite,
//                                                >= 0 with a positive sum, dof limits, lower <= upper
//   controlPointPositionsAreDeterministic        positions finite; the same bits again, with a fresh
//                                                Data and with a Data used on another q first
//   controlPointJacobiansMatchCentralDifferences (Differentiable) J against central differences
//                                                of controlPointPositions
//   tipPoseAndJacobianMatchTipPose               (Manipulator) the pose of tipPoseAndJacobian is
//                                                tipPose's, bit for bit, and J is finite
//   tipJacobianMatchesCentralDifferences         (Manipulator) J's linear rows against central
//                                                differences of the tip translation, its angular
//                                                rows against the rotation vector of
//                                                R(q + h e_i) R(q - h e_i)^T / (2 h)
//   batchedPositionsMatchOneConfiguration        (Batched) controlPointPositions(q, points) for the
//                                                configurations as rows is, row by row, the
//                                                one-configuration path's
//   controlPointVjpMatchesJacobianTranspose      (BatchedDifferentiable) controlPointVjp(q, g, grad)
//                                                is, row by row, J^T g from controlPointJacobians
//
// kinematicChainPropertiesHold runs each on random configurations (uniform within the limits,
// within [-pi, pi] where a limit is infinite) and picks the refined checks by concept. Entries
// compare as |a - b| <= tolerance * (1 + |b|). The batched paths may round otherwise (SerialChain's
// runs SIMD lanes with its own sine and cosine), so they are held to a tolerance, not to the bits. A chain on
// ceres::Jet is checked through the real parts .a of its results (this header does not include Ceres). Requires
// GoogleTest (link GTest::gtest).

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <exception>
#include <limits>
#include <numbers>
#include <optional>
#include <sstream>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include <gtest/gtest.h>
#include <Eigen/Core>
#include <Eigen/Geometry>

#include "dse/batch.hpp"
#include "dse/kinematics/kinematic_chain.hpp"
#include "dse/rng.hpp"
#include "dse/testing/property_check.hpp"

namespace dse::testing {

struct KinematicChainCheckOptions {
  int configurations = 8;  // random configurations per check
  std::uint64_t seed = 0;  // of the configurations
  bool check_jacobians = true;
  // Central-difference step (rad or m) and tolerance. Unset: cbrt(epsilon) and 100 epsilon^(2/3)
  // of the chain's (real) scalar: the step balancing truncation against rounding, and room for the
  // rounding a forward pass through several joints adds (the FR3 needs 1/100 of it in double and
  // in float).
  std::optional<double> jacobian_step{};
  std::optional<double> jacobian_tolerance{};
  // The batched checks against the one-configuration path. Unset: 1000 epsilon of the scalar.
  std::optional<double> batched_tolerance{};
};

namespace detail::chain {

using namespace dse::testing::detail;  // dse/testing/property_check.hpp

template <class S>
using VectorX = Eigen::Matrix<S, Eigen::Dynamic, 1>;
template <class S>
using Matrix3X = Eigen::Matrix<S, 3, Eigen::Dynamic>;
template <class S>
using MatrixX = Eigen::Matrix<S, Eigen::Dynamic, Eigen::Dynamic>;
template <class S>
using Matrix6X = Eigen::Matrix<S, 6, Eigen::Dynamic>;
template <class S>
using Pose = Eigen::Transform<S, 3, Eigen::Isometry>;

template <class S>
std::string configuration(const VectorX<S>& q) {
  std::ostringstream out;
  out.precision(17);
  out << "q = [";
  for (Index i = 0; i < q.size(); ++i) out << (i ? ", " : "") << real(q[i]);
  out << "]";
  return out.str();
}

template <class M>
Eigen::MatrixXd realMatrix(const M& m) {
  Eigen::MatrixXd out(m.rows(), m.cols());
  for (Index c = 0; c < m.cols(); ++c)
    for (Index r = 0; r < m.rows(); ++r) out(r, c) = real(m(r, c));
  return out;
}

// The first entry where actual and expected differ by more than tolerance * (1 + |expected|)
// (tolerance 0: differ at all), described for a message; empty if none.
inline std::string firstDifference(const Eigen::MatrixXd& actual, const Eigen::MatrixXd& expected, double tolerance) {
  for (Index c = 0; c < actual.cols(); ++c)
    for (Index r = 0; r < actual.rows(); ++r) {
      const double a = actual(r, c), b = expected(r, c);
      const bool same = tolerance == 0.0 ? a == b : std::abs(a - b) <= tolerance * (1.0 + std::abs(b));
      if (!same)
        return "entry (" + std::to_string(r) + ", " + std::to_string(c) + ") is " + number(a) + ", expected " +
               number(b) + " (tolerance " + number(tolerance) + ")";
    }
  return {};
}

inline std::string firstNonFinite(const Eigen::MatrixXd& m) {
  for (Index c = 0; c < m.cols(); ++c)
    for (Index r = 0; r < m.rows(); ++r)
      if (!std::isfinite(m(r, c)))
        return "entry (" + std::to_string(r) + ", " + std::to_string(c) + ") is " + number(m(r, c));
  return {};
}

template <KinematicChain C>
Eigen::MatrixXd positions(const C& chain, typename C::Data& data, const VectorX<typename C::Scalar>& q) {
  Matrix3X<typename C::Scalar> points(3, chain.numControlPoints());
  chain.controlPointPositions(data, q, points);
  return realMatrix(points);
}

// q with q[i] moved by step (callers divide by the step the scalar actually took: q[i] + step rounds).
template <class S>
VectorX<S> moved(const VectorX<S>& q, Index i, double step) {
  VectorX<S> out = q;
  out[i] = out[i] + S(step);
  return out;
}

}  // namespace detail::chain

// Uniform configurations within the limits; where a limit is infinite, within [-pi, pi] (the
// lower end at -pi, the upper at pi). margin keeps q +- margin inside the limits where they are
// wider than 4 margin, so central differences do not step past them.
template <KinematicChain C>
std::vector<detail::chain::VectorX<typename C::Scalar>> randomChainConfigurations(const C& chain, int count,
                                                                                  std::uint64_t seed,
                                                                                  double margin = 0.0) {
  using S = typename C::Scalar;
  constexpr double kPi = std::numbers::pi;
  Rng rng(seed);
  const auto& lower = chain.lowerLimits();
  const auto& upper = chain.upperLimits();
  std::vector<detail::chain::VectorX<S>> out;
  for (int k = 0; k < count; ++k) {
    detail::chain::VectorX<S> q(chain.dof());
    for (Index i = 0; i < chain.dof(); ++i) {
      double lo = detail::chain::real(lower[i]), hi = detail::chain::real(upper[i]);
      if (!std::isfinite(lo)) lo = std::isfinite(hi) ? std::min(-kPi, hi - 2 * kPi) : -kPi;
      if (!std::isfinite(hi)) hi = std::max(kPi, lo + 2 * kPi);
      if (hi - lo > 4 * margin) {
        lo += margin;
        hi -= margin;
      }
      q[i] = S(rng.uniform(lo, hi));
    }
    out.push_back(std::move(q));
  }
  return out;
}

// dof >= 1; numControlPoints >= 1; M weights, finite, >= 0, with a positive sum; dof lower and
// upper limits, lower <= upper (and neither NaN).
template <KinematicChain C>
::testing::AssertionResult kinematicChainStructureIsValid(const C& chain) {
  using detail::chain::real;
  return detail::chain::guarded("kinematicChainStructureIsValid", [&]() -> ::testing::AssertionResult {
    const auto fail = [] { return ::testing::AssertionFailure() << "kinematicChainStructureIsValid: "; };
    const Index n = chain.dof(), M = chain.numControlPoints();
    if (n < 1) return fail() << "dof() is " << n << ", expected >= 1";
    if (M < 1) return fail() << "numControlPoints() is " << M << ", expected >= 1";
    const auto& weights = chain.controlPointWeights();
    if (Index(weights.size()) != M)
      return fail() << "controlPointWeights() has " << weights.size() << " entries for " << M << " control points";
    double sum = 0.0;
    for (Index m = 0; m < M; ++m) {
      const double w = real(weights[m]);
      if (!std::isfinite(w) || !(w >= 0.0))
        return fail() << "weight " << m << " is " << detail::chain::number(w) << ", expected finite and >= 0";
      sum += w;
    }
    if (!(sum > 0.0)) return fail() << "the weights sum to " << detail::chain::number(sum) << ", expected > 0";
    const auto& lower = chain.lowerLimits();
    const auto& upper = chain.upperLimits();
    if (Index(lower.size()) != n || Index(upper.size()) != n)
      return fail() << "lowerLimits() has " << lower.size() << " and upperLimits() " << upper.size() << " entries for "
                    << n << " joints";
    for (Index i = 0; i < n; ++i)
      if (!(real(lower[i]) <= real(upper[i])))
        return fail() << "joint " << i << ": lower limit " << detail::chain::number(real(lower[i]))
                      << " is not <= upper limit " << detail::chain::number(real(upper[i]));
    return ::testing::AssertionSuccess();
  });
}

// The positions at q are finite, and the same bits on a second call with the same Data, with a
// fresh Data, and with a Data used on q_other first (Data is scratch, never state).
template <KinematicChain C>
::testing::AssertionResult controlPointPositionsAreDeterministic(
    const C& chain, const detail::chain::VectorX<typename C::Scalar>& q,
    const detail::chain::VectorX<typename C::Scalar>& q_other) {
  return detail::chain::guarded("controlPointPositionsAreDeterministic", [&]() -> ::testing::AssertionResult {
    const std::string at = "controlPointPositionsAreDeterministic at " + detail::chain::configuration(q);
    typename C::Data data = chain.makeData();
    const Eigen::MatrixXd first = detail::chain::positions(chain, data, q);
    if (const std::string bad = detail::chain::firstNonFinite(first); !bad.empty())
      return ::testing::AssertionFailure() << at << ": position " << bad;
    const Eigen::MatrixXd again = detail::chain::positions(chain, data, q);
    typename C::Data fresh = chain.makeData();
    const Eigen::MatrixXd with_fresh = detail::chain::positions(chain, fresh, q);
    detail::chain::positions(chain, data, q_other);
    const Eigen::MatrixXd after_other = detail::chain::positions(chain, data, q);
    if (const std::string d = detail::chain::firstDifference(again, first, 0.0); !d.empty())
      return ::testing::AssertionFailure() << at << ", the same Data again: " << d;
    if (const std::string d = detail::chain::firstDifference(with_fresh, first, 0.0); !d.empty())
      return ::testing::AssertionFailure() << at << ", a fresh Data: " << d;
    if (const std::string d = detail::chain::firstDifference(after_other, first, 0.0); !d.empty())
      return ::testing::AssertionFailure() << at << ", a Data used on another q first: " << d;
    return ::testing::AssertionSuccess();
  });
}

// J (3M x n) from controlPointJacobians against (p(q + h e_i) - p(q - h e_i)) / (2 h), column by
// column, p the control points stacked 3 per point.
template <DifferentiableKinematicChain C>
::testing::AssertionResult controlPointJacobiansMatchCentralDifferences(
    const C& chain, const detail::chain::VectorX<typename C::Scalar>& q, double step, double tolerance) {
  using S = typename C::Scalar;
  return detail::chain::guarded("controlPointJacobiansMatchCentralDifferences", [&]() -> ::testing::AssertionResult {
    const std::string at = "controlPointJacobiansMatchCentralDifferences at " + detail::chain::configuration(q);
    const Index n = chain.dof(), M = chain.numControlPoints();
    typename C::Data data = chain.makeData();
    detail::chain::MatrixX<S> J(3 * M, n);
    chain.controlPointJacobians(data, q, J);
    const Eigen::MatrixXd analytic = detail::chain::realMatrix(J);
    Eigen::MatrixXd numeric(3 * M, n);
    for (Index i = 0; i < n; ++i) {
      const auto plus = detail::chain::moved(q, i, step), minus = detail::chain::moved(q, i, -step);
      const double taken = detail::chain::real(plus[i]) - detail::chain::real(minus[i]);
      const Eigen::MatrixXd difference =
          (detail::chain::positions(chain, data, plus) - detail::chain::positions(chain, data, minus)) / taken;
      numeric.col(i) = difference.reshaped();  // column-major: point m's x, y, z at rows 3m..3m+2
    }
    if (const std::string d = detail::chain::firstDifference(analytic, numeric, tolerance); !d.empty())
      return ::testing::AssertionFailure() << at << ": J against central differences, " << d;
    return ::testing::AssertionSuccess();
  });
}

// The pose tipPoseAndJacobian returns is tipPose's at q, bit for bit (one forward pass must not
// round differently from the other), and its J is finite.
template <ManipulatorChain C>
::testing::AssertionResult tipPoseAndJacobianMatchTipPose(const C& chain,
                                                          const detail::chain::VectorX<typename C::Scalar>& q) {
  using S = typename C::Scalar;
  return detail::chain::guarded("tipPoseAndJacobianMatchTipPose", [&]() -> ::testing::AssertionResult {
    const std::string at = "tipPoseAndJacobianMatchTipPose at " + detail::chain::configuration(q);
    typename C::Data data = chain.makeData();
    const detail::chain::Pose<S> pose = chain.tipPose(data, q);
    detail::chain::Matrix6X<S> J(6, chain.dof());
    const detail::chain::Pose<S> with_jacobian = chain.tipPoseAndJacobian(data, q, J);
    const Eigen::MatrixXd expected = detail::chain::realMatrix(pose.matrix());
    if (const std::string bad = detail::chain::firstNonFinite(expected); !bad.empty())
      return ::testing::AssertionFailure() << at << ": tipPose " << bad;
    if (const std::string d =
            detail::chain::firstDifference(detail::chain::realMatrix(with_jacobian.matrix()), expected, 0.0);
        !d.empty())
      return ::testing::AssertionFailure() << at << ": the pose of tipPoseAndJacobian differs from tipPose, " << d;
    if (const std::string bad = detail::chain::firstNonFinite(detail::chain::realMatrix(J)); !bad.empty())
      return ::testing::AssertionFailure() << at << ": J " << bad;
    return ::testing::AssertionSuccess();
  });
}

// The tip Jacobian J (6 x n) of tipPoseAndJacobian, column i against central differences:
// rows 0-2 against (t(q + h e_i) - t(q - h e_i)) / (2 h), t the tip translation, and rows 3-5
// against the rotation vector (axis times angle) of R(q + h e_i) R(q - h e_i)^T, over 2 h: the
// angular velocity in the base frame.
template <ManipulatorChain C>
::testing::AssertionResult tipJacobianMatchesCentralDifferences(const C& chain,
                                                                const detail::chain::VectorX<typename C::Scalar>& q,
                                                                double step, double tolerance) {
  using S = typename C::Scalar;
  return detail::chain::guarded("tipJacobianMatchesCentralDifferences", [&]() -> ::testing::AssertionResult {
    const std::string at = "tipJacobianMatchesCentralDifferences at " + detail::chain::configuration(q);
    const Index n = chain.dof();
    typename C::Data data = chain.makeData();
    detail::chain::Matrix6X<S> J(6, n);
    chain.tipPoseAndJacobian(data, q, J);
    const Eigen::MatrixXd analytic = detail::chain::realMatrix(J);
    Eigen::MatrixXd numeric(6, n);
    for (Index i = 0; i < n; ++i) {
      const auto plus = detail::chain::moved(q, i, step), minus = detail::chain::moved(q, i, -step);
      const double taken = detail::chain::real(plus[i]) - detail::chain::real(minus[i]);
      const Eigen::Matrix4d tp = detail::chain::realMatrix(chain.tipPose(data, plus).matrix());
      const Eigen::Matrix4d tm = detail::chain::realMatrix(chain.tipPose(data, minus).matrix());
      numeric.col(i).head<3>() = (tp.topRightCorner<3, 1>() - tm.topRightCorner<3, 1>()) / taken;
      const Eigen::AngleAxisd turn(Eigen::Matrix3d(tp.topLeftCorner<3, 3>() * tm.topLeftCorner<3, 3>().transpose()));
      numeric.col(i).tail<3>() = turn.angle() * turn.axis() / taken;
    }
    for (Index c = 0; c < n; ++c)
      for (Index r = 0; r < 6; ++r) {
        const double a = analytic(r, c), b = numeric(r, c);
        if (!(std::abs(a - b) <= tolerance * (1.0 + std::abs(b))))
          return ::testing::AssertionFailure()
                 << at << ": " << (r < 3 ? "linear" : "angular") << " row " << r << ", joint " << c << ": J is "
                 << detail::chain::number(a) << ", central difference " << detail::chain::number(b) << " (step " << step
                 << ", tolerance " << tolerance << ")";
      }
    return ::testing::AssertionSuccess();
  });
}

// controlPointPositions(q, points) with the configurations qs as the rows of q, against
// controlPointPositions(data, q_c, points_c) for each: row c of points is [x_0 y_0 z_0 x_1 ...].
template <BatchedKinematicChain C>
::testing::AssertionResult batchedPositionsMatchOneConfiguration(
    const C& chain, const std::vector<detail::chain::VectorX<typename C::Scalar>>& qs, double tolerance) {
  using S = typename C::Scalar;
  return detail::chain::guarded("batchedPositionsMatchOneConfiguration", [&]() -> ::testing::AssertionResult {
    const Index n = chain.dof(), M = chain.numControlPoints(), count = Index(qs.size());
    Batch<S> q(count, n), points(count, 3 * M);
    for (Index c = 0; c < count; ++c) q.row(c) = qs[std::size_t(c)].transpose();
    chain.controlPointPositions(q, points);
    typename C::Data data = chain.makeData();
    for (Index c = 0; c < count; ++c) {
      const Eigen::MatrixXd one = detail::chain::positions(chain, data, qs[std::size_t(c)]);
      const Eigen::MatrixXd batched =
          detail::chain::realMatrix(Batch<S>(points.row(c))).reshaped(3, M);  // row c: point m at 3m..3m+2
      if (const std::string d = detail::chain::firstDifference(batched, one, tolerance); !d.empty())
        return ::testing::AssertionFailure()
               << "batchedPositionsMatchOneConfiguration at row " << c << " of " << count << ", "
               << detail::chain::configuration(qs[std::size_t(c)]) << ": the batch's point " << d;
    }
    return ::testing::AssertionSuccess();
  });
}

// controlPointVjp(q, cotangent, grad), the configurations qs as the rows of q, against
// J_c^T cotangent.row(c)^T from controlPointJacobians at each (J_c: 3M x n, the cotangent in the
// batched points' layout).
template <BatchedDifferentiableKinematicChain C>
::testing::AssertionResult controlPointVjpMatchesJacobianTranspose(
    const C& chain, const std::vector<detail::chain::VectorX<typename C::Scalar>>& qs,
    const Batch<typename C::Scalar>& cotangent, double tolerance) {
  using S = typename C::Scalar;
  return detail::chain::guarded("controlPointVjpMatchesJacobianTranspose", [&]() -> ::testing::AssertionResult {
    const Index n = chain.dof(), M = chain.numControlPoints(), count = Index(qs.size());
    Batch<S> q(count, n), grad(count, n);
    for (Index c = 0; c < count; ++c) q.row(c) = qs[std::size_t(c)].transpose();
    chain.controlPointVjp(q, cotangent, grad);
    typename C::Data data = chain.makeData();
    detail::chain::MatrixX<S> J(3 * M, n);
    for (Index c = 0; c < count; ++c) {
      chain.controlPointJacobians(data, qs[std::size_t(c)], J);
      const Eigen::MatrixXd expected =
          detail::chain::realMatrix(J).transpose() * detail::chain::realMatrix(cotangent.row(c)).transpose();
      const Eigen::MatrixXd batched = detail::chain::realMatrix(grad.row(c)).transpose();
      if (const std::string d = detail::chain::firstDifference(batched, expected, tolerance); !d.empty())
        return ::testing::AssertionFailure()
               << "controlPointVjpMatchesJacobianTranspose at row " << c << " of " << count << ", "
               << detail::chain::configuration(qs[std::size_t(c)]) << ": the VJP's " << d;
    }
    return ::testing::AssertionSuccess();
  });
}

// Every property above that the chain's concepts call for, on options.configurations random
// configurations drawn from options.seed.
template <KinematicChain C>
::testing::AssertionResult kinematicChainPropertiesHold(const C& chain,
                                                        const KinematicChainCheckOptions& options = {}) {
  using S = typename C::Scalar;
  if (auto r = kinematicChainStructureIsValid(chain); !r) return r;
  const double eps = detail::chain::epsilon<S>();
  const double step = options.jacobian_step.value_or(std::cbrt(eps));
  const double tolerance = options.jacobian_tolerance.value_or(100.0 * std::pow(eps, 2.0 / 3.0));
  const auto qs = randomChainConfigurations(chain, std::max(options.configurations, 1), options.seed, step);
  for (std::size_t k = 0; k < qs.size(); ++k) {
    const auto& q = qs[k];
    if (auto r = controlPointPositionsAreDeterministic(chain, q, qs[(k + 1) % qs.size()]); !r) return r;
    if constexpr (DifferentiableKinematicChain<C>) {
      if (options.check_jacobians) {
        if (auto r = controlPointJacobiansMatchCentralDifferences(chain, q, step, tolerance); !r) return r;
      }
    }
    if constexpr (ManipulatorChain<C>) {
      if (auto r = tipPoseAndJacobianMatchTipPose(chain, q); !r) return r;
      if (options.check_jacobians) {
        if (auto r = tipJacobianMatchesCentralDifferences(chain, q, step, tolerance); !r) return r;
      }
    }
  }
  if constexpr (BatchedKinematicChain<C>) {
    if (auto r = batchedPositionsMatchOneConfiguration(chain, qs, options.batched_tolerance.value_or(1000.0 * eps)); !r)
      return r;
  }
  if constexpr (BatchedDifferentiableKinematicChain<C>) {
    Rng rng(options.seed + 1);
    Batch<S> cotangent(Index(qs.size()), 3 * chain.numControlPoints());
    for (Index i = 0; i < cotangent.size(); ++i) cotangent.data()[i] = S(rng.normal());
    if (auto r = controlPointVjpMatchesJacobianTranspose(chain, qs, cotangent,
                                                         options.batched_tolerance.value_or(1000.0 * eps));
        !r)
      return r;
  }
  return ::testing::AssertionSuccess();
}

}  // namespace dse::testing
