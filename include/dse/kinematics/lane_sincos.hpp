#pragma once
// laneSinCos: sin and cos of a fixed number of lanes at once, in code the compiler vectorises
// (straight-line arithmetic, no calls, no branches per lane). std::sin and std::cos are calls into
// libm that no compiler vectorises without -ffast-math; the batched forward kinematics
// (dse/kinematics/batched_control_points.hpp) spends most of its time on them otherwise.
//
// Method: n = nearest integer to x / (pi/2); r = x - n pi/2 by Cody-Waite reduction with pi/2 in
// three parts (fused multiply-adds), |r| <= pi/4; sin r and cos r by their Taylor series to degree
// 17 and 18, whose truncation error there is below 1e-19; then the quadrant n mod 4 picks
// (+-sin r, +-cos r). Computed in double for float lanes too. Accurate to about 1 ulp of double
// while |x| <= kLaneSinCosMaxArgument (2^20 rad); laneSinCos falls back to std::sin / std::cos for
// the whole call if any value is larger or not finite, so it is correct for every input.

#include <cmath>

namespace dse {

inline constexpr double kLaneSinCosMaxArgument = 1048576.0;  // 2^20

namespace detail {

// pi/2 = kPio2Hi + kPio2Mid + kPio2Lo: the first two have 33 significant bits, so n * part is exact
// for |n| < 2^20.
inline constexpr double kTwoOverPi = 0.63661977236758134308;
inline constexpr double kPio2Hi = 1.57079632673412561417e+00;
inline constexpr double kPio2Mid = 6.07710050630396597660e-11;
inline constexpr double kPio2Lo = 2.02226624879595063154e-21;

inline void sinCosReduced(double x, double& s, double& c) {
  const double n = std::nearbyint(x * kTwoOverPi);
  const double r = std::fma(-n, kPio2Lo, std::fma(-n, kPio2Mid, std::fma(-n, kPio2Hi, x)));
  const double z = r * r;
  // Horner in z: sin r = r (1 - z/3! + z^2/5! - ...), cos r = 1 - z/2! + z^2/4! - ...
  double ps = -1.0 / 355687428096000.0;  // -1/17!
  ps = ps * z + 1.0 / 1307674368000.0;   // 1/15!
  ps = ps * z - 1.0 / 6227020800.0;      // 1/13!
  ps = ps * z + 1.0 / 39916800.0;        // 1/11!
  ps = ps * z - 1.0 / 362880.0;          // 1/9!
  ps = ps * z + 1.0 / 5040.0;            // 1/7!
  ps = ps * z - 1.0 / 120.0;             // 1/5!
  ps = ps * z + 1.0 / 6.0;               // 1/3!
  const double sin_r = r - r * z * ps;
  double pc = 1.0 / 6402373705728000.0;  // 1/18!
  pc = pc * z - 1.0 / 20922789888000.0;  // 1/16!
  pc = pc * z + 1.0 / 87178291200.0;     // 1/14!
  pc = pc * z - 1.0 / 479001600.0;       // 1/12!
  pc = pc * z + 1.0 / 3628800.0;         // 1/10!
  pc = pc * z - 1.0 / 40320.0;           // 1/8!
  pc = pc * z + 1.0 / 720.0;             // 1/6!
  pc = pc * z - 1.0 / 24.0;              // 1/4!
  const double cos_r = 1.0 - 0.5 * z - z * z * pc;
  const long quadrant = static_cast<long>(n) & 3;
  const double s0 = (quadrant & 1) ? cos_r : sin_r, c0 = (quadrant & 1) ? sin_r : cos_r;
  s = (quadrant & 2) ? -s0 : s0;
  c = ((quadrant + 1) & 2) ? -c0 : c0;
}

}  // namespace detail

// s[l] = sin(x[l]), c[l] = cos(x[l]) for l < count. Each value's chain of dependent multiply-adds
// is long, so pass many values at once: the processor then overlaps the chains of successive
// vectors.
template <class Scalar>
void laneSinCos(const Scalar* x, Scalar* s, Scalar* c, int count) {
  int reducible = 0;  // counted, not and-ed, so that the loop vectorises; NaN counts as not reducible
  for (int l = 0; l < count; ++l) reducible += std::fabs(static_cast<double>(x[l])) <= kLaneSinCosMaxArgument;
  if (reducible != count) {
    for (int l = 0; l < count; ++l) {
      s[l] = std::sin(x[l]);
      c[l] = std::cos(x[l]);
    }
    return;
  }
  for (int l = 0; l < count; ++l) {
    double sl, cl;
    detail::sinCosReduced(static_cast<double>(x[l]), sl, cl);
    s[l] = static_cast<Scalar>(sl);
    c[l] = static_cast<Scalar>(cl);
  }
}

}  // namespace dse
