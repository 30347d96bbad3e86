#pragma once
// The probability simplex  Delta^N = {w in R^(N+1) : w_i >= 0, sum_i w_i = 1}  as a ceres::Manifold,
// for the compositional weights of DSE (ambient size N + 1, tangent size N, N >= 1 at run time).
//
// Geometry. V is the (N+1) x N Helmert basis of {v : sum v = 0}, orthonormal:
//   column k (k = 0..N-1) = (1, ..., 1, -(k+1), 0, ..., 0) / sqrt((k+1)(k+2))   (k+1 ones)
// and is never formed: products with V and V^T are O(N) prefix sums.
//   Plus(x, delta)   = project(x + V delta)        Euclidean projection onto Delta^N
//   Minus(y, x)      = V^T (y - x)
//   PlusJacobian(x)  = V,   MinusJacobian(x) = V^T
// At an interior point x + V delta stays in Delta^N for small delta, so Plus is the exact affine
// chart there and Ceres' four manifold invariants hold. Longer steps are projected, which is what
// makes the faces reachable: a weight pushed below zero becomes exactly 0.
//
// Faces. Where some x_i = 0, delta -> Plus(x, delta) is not differentiable: it moves as x + V delta
// along the feasible directions (those keeping the zero weights >= 0) and clips the others.
//   PlusJacobian(x) = V everywhere, its derivative along every feasible direction.
//   RightMultiplyByPlusJacobian, the only one GradientProblemSolver calls (to turn the ambient
//   gradient a into a tangent gradient), returns a V at interior points and, on a face, the tangent
//   gradient of the clipped map: -V^T P(-a), with P the projection onto the tangent cone
//   {v : sum v = 0, v_i >= 0 where x_i = 0}. So -gradient is the steepest feasible descent
//   direction, Ceres' stationarity measure |x - Plus(x, -gradient)|_inf is the KKT residual, and a
//   zero weight is lifted exactly when that lowers the cost. Rows that do not push a zero weight
//   down (in particular every row at an interior point) get exactly a V.
// The two textbook alternatives (V alone; V restricted to the face) both stall on faces; with the
// rule above L-BFGS restarted from its result, or NONLINEAR_CONJUGATE_GRADIENT, reaches the KKT
// point (measured: docs/design.md, "The simplex as a Ceres manifold"). For weights that may end on
// a face, prefer NONLINEAR_CONJUGATE_GRADIENT or restart.
//
// Exact membership. Every Plus result w satisfies w_i >= 0 and is an integer multiple of 2^-53,
// and the multiples add up to exactly 2^53. Every partial sum of such numbers is a multiple of
// 2^-53 in [0, 1], which is representable, so sum_i w_i evaluates to exactly 1.0 in double in any
// order. The price is a rounding of at most 2^-54 per weight after the projection, plus the
// residual of that rounding (at most N+2 units of 2^-53) on the largest weight. A weight the
// projection leaves at or below (N+1) 2^-53 max(1, |x + V delta|_inf), the rounding error of its
// threshold and so of undetermined sign, is set to exactly 0. Plus(x, 0) = x bit for bit for every
// x that Plus or project produced.
//
// Errors. A point x is accepted if it is finite, x_i >= -kTolerance and |sum x - 1| <= kTolerance.
// Plus, PlusJacobian, RightMultiplyByPlusJacobian, Minus and MinusJacobian return false for any
// other x, and for a non-finite delta or y or an overflowing step; they never throw or abort.
// Minus(y, x) accepts any finite y: it is the linear map V^T (y - x), which lets Ceres and the tests
// differentiate it numerically. The object is immutable; all methods are thread-safe.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include <ceres/manifold.h>

#include "dse/error.hpp"
#include "dse/weights.hpp"

namespace dse {

class SimplexManifold final : public ceres::Manifold {
 public:
  // Tolerance of the membership test on x: sum and negativity, absolute.
  static constexpr double kTolerance = kSimplexTolerance;
  // Largest supported number of weights (keeps the integer rounding correction exact).
  static constexpr int kMaxWeights = 1 << 20;

  // num_weights = N + 1 in [2, kMaxWeights]; throws InvalidArgument otherwise.
  explicit SimplexManifold(int num_weights) : size_(num_weights) {
    if (num_weights < 2 || num_weights > kMaxWeights)
      throw InvalidArgument(
          formatMessage("SimplexManifold: num_weights must be in [2, ", kMaxWeights, "], got ", num_weights));
    scale_.resize(static_cast<std::size_t>(num_weights - 1));
    for (int k = 0; k + 1 < num_weights; ++k)
      scale_[static_cast<std::size_t>(k)] = 1.0 / std::sqrt(static_cast<double>(k + 1) * static_cast<double>(k + 2));
  }

  int AmbientSize() const override { return size_; }
  int TangentSize() const override { return size_ - 1; }

  // x_plus_delta may alias x.
  bool Plus(const double* x, const double* delta, double* x_plus_delta) const override {
    if (!contains(x) || !allFinite(delta, size_ - 1)) return false;
    addBasisTimes(x, delta, x_plus_delta);
    return project(x_plus_delta, x_plus_delta);
  }

  // Writes V, row-major (N+1) x N.
  bool PlusJacobian(const double* x, double* jacobian) const override {
    if (!contains(x)) return false;
    const int n = size_ - 1;
    for (int i = 0; i < size_; ++i)
      for (int k = 0; k < n; ++k) jacobian[i * n + k] = basis(i, k);
    return true;
  }

  // Row r of tangent_matrix = the tangent gradient of row r of ambient_matrix, as above: a V, or
  // -V^T P(-a) for a row that pushes a zero weight down. Row-major, num_rows x (N+1) -> num_rows x N.
  bool RightMultiplyByPlusJacobian(const double* x, const int num_rows, const double* ambient_matrix,
                                   double* tangent_matrix) const override {
    if (!contains(x) || num_rows < 0) return false;
    for (int r = 0; r < num_rows; ++r) {
      const double* a = ambient_matrix + r * size_;
      // The multiplier mu: sum over free weights of (mu - a_i) plus sum over zero weights of
      // max(0, mu - a_i) is 0. Newton's method on this convex piecewise-linear function, from mu
      // = mean over the free weights, decreases mu monotonically and stops on the right piece.
      double free_sum = 0.0;
      int free_count = 0;
      for (int i = 0; i < size_; ++i)
        if (x[i] > 0.0) {
          free_sum += a[i];
          ++free_count;
        }
      double mu = free_sum / free_count;
      for (int lifted = -1, pass = 0; pass <= size_; ++pass) {
        double sum = free_sum;
        int count = free_count;
        for (int i = 0; i < size_; ++i)
          if (!(x[i] > 0.0) && a[i] < mu) {
            sum += a[i];
            ++count;
          }
        if (count == free_count + lifted) break;
        lifted = count - free_count;
        mu = sum / count;
      }
      basisTransposeTimes([&](int i) { return x[i] > 0.0 || a[i] < mu ? a[i] : mu; }, tangent_matrix + r * (size_ - 1));
    }
    return true;
  }

  bool Minus(const double* y, const double* x, double* y_minus_x) const override {
    if (!contains(x) || !allFinite(y, size_)) return false;
    basisTransposeTimes([&](int i) { return y[i] - x[i]; }, y_minus_x);
    return true;
  }

  // Writes V^T, row-major N x (N+1).
  bool MinusJacobian(const double* x, double* jacobian) const override {
    if (!contains(x)) return false;
    for (int k = 0; k + 1 < size_; ++k)
      for (int i = 0; i < size_; ++i) jacobian[k * size_ + i] = basis(i, k);
    return true;
  }

  // Whether x (N+1 entries) passes the membership test above.
  [[nodiscard]] bool contains(const double* x) const {
    double sum = 0.0;
    for (int i = 0; i < size_; ++i) {
      if (!std::isfinite(x[i]) || x[i] < -kTolerance) return false;
      sum += x[i];
    }
    return std::abs(sum - 1.0) <= kTolerance;
  }

  // w = the Euclidean projection of y onto Delta^N (Michelot's algorithm: tau solving
  // sum_i max(y_i - tau, 0) = 1, then w_i = max(y_i - tau, 0)), with the zero threshold and the
  // rounding onto the 2^-53 grid described above. Returns false if y is not finite. w may alias y.
  bool project(const double* y, double* w) const {
    if (!allFinite(y, size_)) return false;
    double tau = 0.0;
    {
      double sum = 0.0;
      for (int i = 0; i < size_; ++i) sum += y[i];
      tau = (sum - 1.0) / size_;
    }
    // The active set {y_i > tau} only shrinks and tau only grows, so this takes at most N+1 passes.
    int active = size_;
    for (int pass = 0; pass <= size_; ++pass) {
      double sum = 0.0;
      int count = 0;
      for (int i = 0; i < size_; ++i)
        if (y[i] > tau) {
          sum += y[i];
          ++count;
        }
      if (count == active || count == 0) break;
      active = count;
      tau = (sum - 1.0) / count;
    }
    int largest = 0;
    for (int i = 1; i < size_; ++i)
      if (y[i] > y[largest]) largest = i;
    double magnitude = 1.0;
    for (int i = 0; i < size_; ++i) magnitude = std::max(magnitude, std::abs(y[i]));
    const double zero_below = static_cast<double>(size_) * std::ldexp(magnitude, -53);
    double sum = 0.0;
    for (int i = 0; i < size_; ++i) {
      const double wi = y[i] - tau;
      w[i] = wi > zero_below ? wi : 0.0;
      sum += w[i];
    }
    // Only when |y| is so large that y_i - tau lost every digit: the nearest vertex.
    if (!(sum > 0.0)) {
      for (int i = 0; i < size_; ++i) w[i] = i == largest ? 1.0 : 0.0;
      return true;
    }
    constexpr std::int64_t kOne = std::int64_t{1} << 53;
    std::int64_t total = 0;
    for (int i = 0; i < size_; ++i) {
      w[i] = std::nearbyint(std::ldexp(w[i] / sum, 53));
      total += static_cast<std::int64_t>(w[i]);
    }
    largest = 0;
    for (int i = 1; i < size_; ++i)
      if (w[i] > w[largest]) largest = i;
    w[largest] += static_cast<double>(kOne - total);
    for (int i = 0; i < size_; ++i) w[i] = std::ldexp(w[i], -53);
    return true;
  }

 private:
  static bool allFinite(const double* v, int size) {
    for (int i = 0; i < size; ++i)
      if (!std::isfinite(v[i])) return false;
    return true;
  }

  // V(i, k).
  [[nodiscard]] double basis(int i, int k) const {
    const double c = scale_[static_cast<std::size_t>(k)];
    return i <= k ? c : (i == k + 1 ? -static_cast<double>(k + 1) * c : 0.0);
  }

  // out = x + V delta, by suffix sums: (V delta)_i = sum_{k >= i} c_k delta_k - i c_{i-1} delta_{i-1}.
  // Writes out[i] only after reading x[i], so out may alias x.
  void addBasisTimes(const double* x, const double* delta, double* out) const {
    double suffix = 0.0;
    for (int i = size_ - 1; i >= 0; --i) {
      const double below = i >= 1 ? scale_[static_cast<std::size_t>(i - 1)] * delta[i - 1] : 0.0;
      out[i] = x[i] + (suffix - static_cast<double>(i) * below);
      suffix += below;
    }
  }

  // out = V^T u for u_i = u(i), by prefix sums: (V^T u)_k = c_k (sum_{i <= k} u_i - (k+1) u_{k+1}).
  template <class Entry>
  void basisTransposeTimes(const Entry& u, double* out) const {
    double prefix = 0.0;
    for (int k = 0; k + 1 < size_; ++k) {
      prefix += u(k);
      out[k] = scale_[static_cast<std::size_t>(k)] * (prefix - static_cast<double>(k + 1) * u(k + 1));
    }
  }

  int size_;
  std::vector<double> scale_;  // c_k = 1 / sqrt((k+1)(k+2))
};

}  // namespace dse
