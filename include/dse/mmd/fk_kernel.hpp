#pragma once
// The forward-kinematics kernel on trajectories (paper Eq. 6, extended over the horizon):
//
//   K_FK(x, x') = sum_m w_m k(d2_m(x, x')) / sum_m w_m,
//   d2_m(x, x') = (1/H) sum_k |P_mk(x) - P_mk(x')|^2,
//
// for a Kernel k of the squared distance, control-point weights w_m >= 0 (the paper's 1/M each by
// default) and P_mk the position of control point m at waypoint k (dse/mmd/fk_features.hpp).
// The squared distance is AVERAGED over the H waypoints, not summed, so gamma (1/m^2 for positions
// in metres) means the same for any horizon: two trajectories that stay 1/sqrt(gamma) apart at
// every waypoint are at gamma * d2_m = 1 whether H is 1 or 64. For H = 1 it is the paper's kernel.
// K_FK is positive definite as a convex combination of positive-definite kernels.
//
// Gram matrices are computed per control point as dense products of the centred feature blocks,
// d2 = max(0, |a|^2 + |b|^2 - 2 a.b) / H. Centring (subtracting a common mean) keeps |a|^2 near
// the spread of the data, so the cancellation in that difference costs digits of d2 relative to
// the spread, not to the distance from the origin; the clamp removes the rounding below zero.

#include <algorithm>
#include <cmath>
#include <concepts>
#include <utility>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/finite_scan.hpp"
#include "dse/mmd/fk_features.hpp"
#include "dse/mmd/kernel.hpp"
#include "dse/weights.hpp"

namespace dse {

namespace detail {
// On entry d2(i, j) = a_i . b_j; on exit max(0, na(i) + nb(j) - 2 a_i . b_j) * inv_h.
inline void crossToSquaredDistances(Eigen::Ref<const Eigen::VectorXd> na, Eigen::Ref<const Eigen::VectorXd> nb,
                                    double inv_h, Eigen::MatrixXd& d2) {
  for (Index j = 0; j < d2.cols(); ++j) {
    double* column = d2.col(j).data();
    const double nbj = nb[j];
    for (Index i = 0; i < d2.rows(); ++i) column[i] = std::max(0.0, (na[i] + nbj - 2.0 * column[i]) * inv_h);
  }
}

// cross = a a^T, exactly symmetric: the lower triangle by a rank update (half a product's work),
// mirrored into the upper one.
template <class Block>
void selfCrossProducts(const Block& a, Eigen::MatrixXd& cross) {
  cross.setZero(a.rows(), a.rows());
  cross.selfadjointView<Eigen::Lower>().rankUpdate(a);
  for (Index j = 1; j < cross.cols(); ++j)
    for (Index i = 0; i < j; ++i) cross(i, j) = cross(j, i);
}
}  // namespace detail

// K_FK for a Kernel K of float or double: distances are computed in double and the kernel is
// evaluated in its own precision (kernelAt). A ceres::Jet kernel differentiates the kernel itself
// (dse/testing/kernel_properties.hpp), which MMD-FK has no use for. Immutable after construction:
// share it between threads.
template <Kernel K>
requires std::floating_point<typename K::Scalar>
class FkKernel {
 public:
  using KernelType = K;

  // weights: M entries, finite, >= 0, with a positive sum; horizon: H >= 1.
  // Throws InvalidArgument otherwise.
  FkKernel(K kernel, const Eigen::VectorXd& weights, Index horizon) : kernel_(std::move(kernel)), horizon_(horizon) {
    if (horizon < 1) throw InvalidArgument(formatMessage("FkKernel: horizon must be >= 1, got ", horizon));
    if (weights.size() < 1) throw InvalidArgument("FkKernel: at least one control point weight is needed");
    weights_ = weights / checkNonNegativeWeights("FkKernel", "control point weights", weights);
  }

  // The layout (weights, horizon) of `features`.
  FkKernel(K kernel, const FkFeatures& features) : FkKernel(std::move(kernel), features.weights, features.horizon) {}

  [[nodiscard]] const K& kernel() const { return kernel_; }
  // k(r2) and dk/d(r2) in double, whatever the kernel's Scalar.
  [[nodiscard]] double kernelAt(double r2) const {
    return static_cast<double>(kernel_.value(static_cast<typename K::Scalar>(r2)));
  }
  [[nodiscard]] double kernelDerivativeAt(double r2) const {
    return static_cast<double>(kernel_.derivative(static_cast<typename K::Scalar>(r2)));
  }
  // The normalised weights w_m / sum_m w_m.
  [[nodiscard]] const Eigen::VectorXd& weights() const { return weights_; }
  [[nodiscard]] Index horizon() const { return horizon_; }
  [[nodiscard]] Index numControlPoints() const { return weights_.size(); }
  // Columns of a feature batch: M * H * 3.
  [[nodiscard]] Index featureDim() const { return numControlPoints() * blockDim(); }
  // Columns of one control point's block: H * 3.
  [[nodiscard]] Index blockDim() const { return horizon_ * 3; }

  // Throws DimensionMismatch unless `features` has featureDim() columns (and at least
  // `min_rows` rows), InvalidArgument at the first non-finite entry. `what` names the argument.
  void requireFeatures(ConstBatchRef<double> features, const char* what, Index min_rows = 0) const {
    if (features.cols() != featureDim())
      throw DimensionMismatch(formatMessage(what, ": ", features.cols(), " feature columns, expected M * H * 3 = ",
                                            numControlPoints(), " * ", horizon_, " * 3 = ", featureDim()));
    if (features.rows() < min_rows)
      throw InvalidArgument(formatMessage(what, ": ", features.rows(), " rows, at least ", min_rows, " needed"));
    if (const auto bad = firstNonFinite(features)) {
      const Index c = bad->col;
      throw InvalidArgument(formatMessage(what, ": row ", bad->row, ", control point ", c / blockDim(), ", waypoint ",
                                          (c % blockDim()) / 3, ", coordinate ", c % 3, " is ", features(bad->row, c)));
    }
  }

  // d2_m(a, b) for two feature rows, from the differences (no cancellation).
  [[nodiscard]] double squaredDistance(Index m, Eigen::Ref<const Eigen::RowVectorXd> a,
                                       Eigen::Ref<const Eigen::RowVectorXd> b) const {
    return (a.segment(m * blockDim(), blockDim()) - b.segment(m * blockDim(), blockDim())).squaredNorm() /
           static_cast<double>(horizon_);
  }

  // K_FK(a, b) for two feature rows of featureDim() entries (unchecked).
  [[nodiscard]] double operator()(Eigen::Ref<const Eigen::RowVectorXd> a,
                                  Eigen::Ref<const Eigen::RowVectorXd> b) const {
    double value = 0.0;
    for (Index m = 0; m < numControlPoints(); ++m) value += weights_[m] * kernelAt(squaredDistance(m, a, b));
    return value;
  }

  // The Gram matrix G(i, j) = K_FK(a_i, b_j), a.rows() x b.rows(). Allocates; checks as
  // requireFeatures.
  [[nodiscard]] Eigen::MatrixXd gram(ConstBatchRef<double> a, ConstBatchRef<double> b) const {
    requireFeatures(a, "FkKernel::gram(a, b), a");
    requireFeatures(b, "FkKernel::gram(a, b), b");
    return gramOf(a, b, false);
  }

  // The Gram matrix G(i, j) = K_FK(a_i, a_j): exactly symmetric, G(i, i) = k(0) exactly.
  [[nodiscard]] Eigen::MatrixXd gram(ConstBatchRef<double> a) const {
    requireFeatures(a, "FkKernel::gram(a), a");
    return gramOf(a, a.topRows(0), true);
  }

  // The Gram matrix of the stacked rows z = (a_1..a_p, b_1..b_q), (p + q) x (p + q), as gram(z)
  // without forming z: the pooled matrix of a two-sample test.
  [[nodiscard]] Eigen::MatrixXd pooledGram(ConstBatchRef<double> a, ConstBatchRef<double> b) const {
    requireFeatures(a, "FkKernel::pooledGram(a, b), a");
    requireFeatures(b, "FkKernel::pooledGram(a, b), b");
    return gramOf(a, b, true);
  }

 private:
  // pooled: the Gram matrix of (a; b) with itself; otherwise of a against b. Each control point's
  // blocks are centred by the common mean into a buffer of (rows) x H*3, never the whole batch.
  Eigen::MatrixXd gramOf(ConstBatchRef<double> a, ConstBatchRef<double> b, bool pooled) const {
    const Index na = a.rows(), nb = b.rows(), total = na + nb;
    Eigen::MatrixXd g = Eigen::MatrixXd::Zero(pooled ? total : na, pooled ? total : nb);
    if (total == 0) return g;
    const Eigen::RowVectorXd mean = (a.colwise().sum() + b.colwise().sum()) / static_cast<double>(total);
    const double inv_h = 1.0 / static_cast<double>(horizon_);
    Batch<double> za(pooled ? total : na, blockDim()), zb(pooled ? 0 : nb, blockDim());
    Eigen::VectorXd norms_a, norms_b;
    Eigen::MatrixXd d2;
    for (Index m = 0; m < numControlPoints(); ++m) {
      if (weights_[m] == 0.0) continue;
      const auto centre = [&](const ConstBatchRef<double>& rows) {
        return rows.middleCols(m * blockDim(), blockDim()).rowwise() - mean.segment(m * blockDim(), blockDim());
      };
      za.topRows(na) = centre(a);
      if (pooled) {
        za.bottomRows(nb) = centre(b);
        norms_a = za.rowwise().squaredNorm();
        detail::selfCrossProducts(za, d2);
        detail::crossToSquaredDistances(norms_a, norms_a, inv_h, d2);
        d2.diagonal().setZero();
      } else {
        zb = centre(b);
        norms_a = za.rowwise().squaredNorm();
        norms_b = zb.rowwise().squaredNorm();
        d2.noalias() = za * zb.transpose();
        detail::crossToSquaredDistances(norms_a, norms_b, inv_h, d2);
      }
      for (Index j = 0; j < d2.cols(); ++j)
        for (Index i = 0; i < d2.rows(); ++i) g(i, j) += weights_[m] * kernelAt(d2(i, j));
    }
    return g;
  }

  K kernel_;
  Eigen::VectorXd weights_;
  Index horizon_;
};

}  // namespace dse
