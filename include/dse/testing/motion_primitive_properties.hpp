#pragma once
// Property checks for MotionPrimitives (dse/motion/motion_primitive.hpp), the ones dse runs on its
// own skills, for users to run on theirs. Each returns a gtest AssertionResult:
//
//   EXPECT_TRUE(dse::testing::motionPrimitivePropertiesHold(dse::Circle{dse::Axis::kX}));
//
//   motionPrimitiveStartsAtIdentity   p(0) is the identity offset (zero position and rotation)
//   motionPrimitiveIsFinite           every entry of p(s) is finite on a grid of [0, 1]
//   motionPrimitiveIsDeterministic    p(s) gives the same bits again, and so does a copy of p
//   motionPrimitiveIsContinuous       the largest |p(s') - p(s)| / |s' - s| between neighbours of a
//                                     grid does not grow when the grid is made `refinement` times
//                                     finer (it would, by that factor, across a jump)
//
// The demonstration generator tracks p(s) from the pose a rollout starts at, waypoint by waypoint
// with the DLS IK, so an offset that does not start at zero or jumps makes the IK chase a step.
// |.| is the Euclidean norm of the 6 entries (position and rotation vector) together.
// Requires GoogleTest (link GTest::gtest).

#include <algorithm>
#include <cmath>
#include <string>

#include <gtest/gtest.h>
#include <Eigen/Core>

#include "dse/motion/motion_primitive.hpp"
#include "dse/testing/property_check.hpp"

namespace dse::testing {

struct MotionPrimitiveCheckOptions {
  int grid_points = 201;           // s = i / (grid_points - 1)
  double start_tolerance = 1e-12;  // |p(0)| <= start_tolerance
  int refinement = 16;             // the finer grid of motionPrimitiveIsContinuous
  // The finer grid's largest ratio may be up to growth times the coarser one's (plus 1e-9: a
  // constant primitive has ratio 0). A smooth primitive's ratio converges to max |p'|; a jump
  // multiplies it by `refinement`.
  double growth = 2.0;
};

namespace detail::motion {

using namespace dse::testing::detail;  // dse/testing/property_check.hpp

template <MotionPrimitive P>
Eigen::Matrix<double, 6, 1> offset(const P& p, double s) {
  const PoseOffset o = p(s);
  Eigen::Matrix<double, 6, 1> out;
  out << o.position, o.rotation;
  return out;
}

// The largest |p(s_{i+1}) - p(s_i)| / (s_{i+1} - s_i) over a uniform grid of n points.
template <MotionPrimitive P>
double largestSlope(const P& p, int n, double* at) {
  double largest = 0.0;
  Eigen::Matrix<double, 6, 1> previous = offset(p, 0.0);
  for (int i = 1; i < n; ++i) {
    const double s0 = double(i - 1) / (n - 1), s1 = double(i) / (n - 1);
    const Eigen::Matrix<double, 6, 1> current = offset(p, s1);
    const double slope = (current - previous).norm() / (s1 - s0);
    if (slope > largest) largest = slope, *at = s0;
    previous = current;
  }
  return largest;
}

}  // namespace detail::motion

// p(0) has zero position and rotation, each entry within tolerance.
template <MotionPrimitive P>
::testing::AssertionResult motionPrimitiveStartsAtIdentity(const P& p, double tolerance = 0.0) {
  return detail::motion::guarded("motionPrimitiveStartsAtIdentity", [&]() -> ::testing::AssertionResult {
    const Eigen::Matrix<double, 6, 1> o = detail::motion::offset(p, 0.0);
    for (int k = 0; k < 6; ++k)
      if (!(std::abs(o[k]) <= tolerance))
        return ::testing::AssertionFailure()
               << "motionPrimitiveStartsAtIdentity: p(0)." << (k < 3 ? "position" : "rotation") << "[" << k % 3
               << "] is " << detail::motion::number(o[k]) << ", expected 0 (tolerance " << tolerance << ")";
    return ::testing::AssertionSuccess();
  });
}

// Every entry of p(s) is finite at s = i / (n - 1), i in [0, n).
template <MotionPrimitive P>
::testing::AssertionResult motionPrimitiveIsFinite(const P& p, int n) {
  return detail::motion::guarded("motionPrimitiveIsFinite", [&]() -> ::testing::AssertionResult {
    for (int i = 0; i < n; ++i) {
      const double s = double(i) / (n - 1);
      const Eigen::Matrix<double, 6, 1> o = detail::motion::offset(p, s);
      if (!o.allFinite())
        return ::testing::AssertionFailure()
               << "motionPrimitiveIsFinite: p(" << detail::motion::number(s) << ") is not finite: " << o.transpose();
    }
    return ::testing::AssertionSuccess();
  });
}

// p(s) twice, and a copy of p at s, give the same bits at every grid point.
template <MotionPrimitive P>
::testing::AssertionResult motionPrimitiveIsDeterministic(const P& p, int n) {
  return detail::motion::guarded("motionPrimitiveIsDeterministic", [&]() -> ::testing::AssertionResult {
    const P copy = p;
    for (int i = 0; i < n; ++i) {
      const double s = double(i) / (n - 1);
      const Eigen::Matrix<double, 6, 1> first = detail::motion::offset(p, s);
      const Eigen::Matrix<double, 6, 1> again = detail::motion::offset(p, s);
      const Eigen::Matrix<double, 6, 1> copied = detail::motion::offset(copy, s);
      if (!(again.array() == first.array()).all())
        return ::testing::AssertionFailure() << "motionPrimitiveIsDeterministic: p(" << detail::motion::number(s)
                                             << ") is " << first.transpose() << ", then " << again.transpose();
      if (!(copied.array() == first.array()).all())
        return ::testing::AssertionFailure() << "motionPrimitiveIsDeterministic: p(" << detail::motion::number(s)
                                             << ") is " << first.transpose() << ", a copy's " << copied.transpose();
    }
    return ::testing::AssertionSuccess();
  });
}

// The largest slope between neighbours of a grid of n points, and of (n - 1) refinement + 1 points:
// the finer one may not exceed growth times the coarser one (+ 1e-9).
template <MotionPrimitive P>
::testing::AssertionResult motionPrimitiveIsContinuous(const P& p, int n, int refinement, double growth) {
  return detail::motion::guarded("motionPrimitiveIsContinuous", [&]() -> ::testing::AssertionResult {
    double coarse_at = 0.0, fine_at = 0.0;
    const double coarse = detail::motion::largestSlope(p, n, &coarse_at);
    const double fine = detail::motion::largestSlope(p, (n - 1) * refinement + 1, &fine_at);
    if (!(fine <= growth * coarse + 1e-9))
      return ::testing::AssertionFailure()
             << "motionPrimitiveIsContinuous: the largest |p(s') - p(s)| / |s' - s| is "
             << detail::motion::number(coarse) << " on " << n << " points (at s = " << detail::motion::number(coarse_at)
             << ") and " << detail::motion::number(fine) << " on " << (n - 1) * refinement + 1
             << " points (at s = " << detail::motion::number(fine_at) << "): p jumps there";
    return ::testing::AssertionSuccess();
  });
}

// Every property above.
template <MotionPrimitive P>
::testing::AssertionResult motionPrimitivePropertiesHold(const P& p, const MotionPrimitiveCheckOptions& options = {}) {
  const int n = std::max(options.grid_points, 2);
  if (auto r = motionPrimitiveStartsAtIdentity(p, options.start_tolerance); !r) return r;
  if (auto r = motionPrimitiveIsFinite(p, n); !r) return r;
  if (auto r = motionPrimitiveIsDeterministic(p, n); !r) return r;
  return motionPrimitiveIsContinuous(p, n, std::max(options.refinement, 2), options.growth);
}

}  // namespace dse::testing
