#pragma once
// MMD-FK: the maximum mean discrepancy (Gretton et al. 2012) between two sets of trajectories
// under the forward-kinematics kernel K_FK (dse/mmd/fk_kernel.hpp), from their FK features.
//
// For samples X = {x_1..x_m} and demonstrations Y = {y_1..y_n} (paper Eq. 5):
//
//   MMD^2_u(X, Y) = 1/(m(m-1)) sum_{i != j} K(x_i, x_j) + 1/(n(n-1)) sum_{i != j} K(y_i, y_j)
//                   - 2/(mn) sum_{i, j} K(x_i, y_j)                     (unbiased U-statistic)
//   MMD^2_b(X, Y) = 1/m^2 sum_{i, j} K(x_i, x_j) + 1/n^2 sum_{i, j} K(y_i, y_j)
//                   - 2/(mn) sum_{i, j} K(x_i, y_j)                     (biased V-statistic)
//
// MMD^2_u has expectation MMD^2(P, Q), which is 0 iff P = Q for a characteristic kernel; it can be
// negative. MMD^2_b >= 0 but is biased upwards by O(1/m + 1/n).
//
// The free functions evaluate one pair of sets through the pooled Gram matrix. MmdFkObjective is
// the weight search's form: it precomputes everything about Y once and then evaluates
// MMD^2_u(X, Y) and its exact gradient with respect to X's features many times without allocating.

#include <cmath>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/mmd/fk_kernel.hpp"
#include "dse/thread_pool.hpp"

namespace dse {

// MMD^2_u from the pooled Gram matrix G of Z = (x_1..x_m, y_1..y_n): G(i, j) = K(z_i, z_j).
// Throws DimensionMismatch unless G is square, InvalidArgument unless 2 <= m <= rows - 2.
[[nodiscard]] inline double mmdSquaredUnbiasedFromGram(const Eigen::MatrixXd& pooled_gram, Index num_first) {
  const Index total = pooled_gram.rows();
  if (pooled_gram.cols() != total)
    throw DimensionMismatch(formatMessage("mmdSquaredUnbiasedFromGram: the Gram matrix is ", total, " x ",
                                          pooled_gram.cols(), ", expected square"));
  const Index m = num_first, n = total - num_first;
  if (m < 2 || n < 2)
    throw InvalidArgument(
        formatMessage("mmdSquaredUnbiasedFromGram: the U-statistic needs at least 2 points per "
                      "set, got m = ",
                      m, " and n = ", n));
  double xx = 0.0, yy = 0.0, xy = 0.0;
  for (Index j = 0; j < total; ++j)
    for (Index i = 0; i < j; ++i) {
      const double g = pooled_gram(i, j);
      if (j < m)
        xx += g;
      else if (i >= m)
        yy += g;
      else
        xy += g;
    }
  const auto md = static_cast<double>(m), nd = static_cast<double>(n);
  return 2.0 * xx / (md * (md - 1.0)) + 2.0 * yy / (nd * (nd - 1.0)) - 2.0 * xy / (md * nd);
}

// MMD^2_b from the pooled Gram matrix; 1 <= m <= rows - 1.
[[nodiscard]] inline double mmdSquaredBiasedFromGram(const Eigen::MatrixXd& pooled_gram, Index num_first) {
  const Index total = pooled_gram.rows();
  if (pooled_gram.cols() != total)
    throw DimensionMismatch(formatMessage("mmdSquaredBiasedFromGram: the Gram matrix is ", total, " x ",
                                          pooled_gram.cols(), ", expected square"));
  const Index m = num_first, n = total - num_first;
  if (m < 1 || n < 1)
    throw InvalidArgument(
        formatMessage("mmdSquaredBiasedFromGram: both sets must be non-empty, got m = ", m, " and n = ", n));
  const auto md = static_cast<double>(m), nd = static_cast<double>(n);
  return pooled_gram.topLeftCorner(m, m).sum() / (md * md) + pooled_gram.bottomRightCorner(n, n).sum() / (nd * nd) -
         2.0 * pooled_gram.topRightCorner(m, n).sum() / (md * nd);
}

// MMD^2_u(X, Y) for feature batches x (m x featureDim, m >= 2) and y (n x featureDim, n >= 2).
// Throws DimensionMismatch / InvalidArgument (sizes, non-finite features). Allocates.
template <Kernel K>
[[nodiscard]] double mmdSquaredUnbiased(const FkKernel<K>& kernel, ConstBatchRef<double> x, ConstBatchRef<double> y) {
  return mmdSquaredUnbiasedFromGram(kernel.pooledGram(x, y), x.rows());
}

// MMD^2_b(X, Y), m, n >= 1. Throws as mmdSquaredUnbiased. Allocates.
template <Kernel K>
[[nodiscard]] double mmdSquaredBiased(const FkKernel<K>& kernel, ConstBatchRef<double> x, ConstBatchRef<double> y) {
  return mmdSquaredBiasedFromGram(kernel.pooledGram(x, y), x.rows());
}

namespace detail {
// values = k(d2) entrywise, and, with `derivatives`, d2 <- scale * k'(d2). Branch- and
// reduction-free so that the compiler vectorises it; the sums are taken afterwards by Eigen.
template <Kernel K>
void applyKernel(const FkKernel<K>& k, bool derivatives, double scale, Eigen::MatrixXd& d2, Eigen::MatrixXd& values) {
  values.resize(d2.rows(), d2.cols());
  double* d = d2.data();
  double* v = values.data();
  const Index size = d2.size();
  if (derivatives) {
    for (Index i = 0; i < size; ++i) {
      const double r2 = d[i];
      v[i] = k.kernelAt(r2);
      d[i] = scale * k.kernelDerivativeAt(r2);
    }
  } else {
    for (Index i = 0; i < size; ++i) v[i] = k.kernelAt(d[i]);
  }
}
}  // namespace detail

// MMD^2_u(X, Y) against fixed demonstrations Y, with its gradient in X's features:
//
//   dMMD^2_u / dx_i|_m = 4 w_m / (H m (m-1)) sum_{j != i} k'(d2_m(x_i, x_j)) (x_im - x_jm)
//                      - 4 w_m / (H m n)     sum_j       k'(d2_m(x_i, y_j)) (x_im - y_jm),
//
// x_im the block of control point m of row i and w_m the normalised weights; the gradient has X's
// shape (m x M * H * 3, same layout). Per control point this is a rank update and three dense
// products (the Gram blocks X X^T, X Y^T and the two back-propagations), run in parallel over
// control points when the batch is large enough to pay for it. The work split is by control
// point only, so results are bit-identical for any thread count.
//
// Construction centres Y, stores its block norms and the constant term 1/(n(n-1)) sum K(y_i, y_j).
// Against a single trajectory y (n = 1) the target is the point mass at y and the constant term is
// K(y, y): the value is then the unbiased estimate of MMD^2(P, delta_y), the kernel score of P at y
// shifted by K(y, y) (what a held-out demonstration scores a model's samples from its start with).
// Evaluation is const: one Workspace per thread makes concurrent use safe. A workspace grows on
// first use and is reused without allocation for sample batches of one size.
template <Kernel K>
class MmdFkObjective {
 public:
  class Workspace {
    friend class MmdFkObjective;
    struct Scratch {
      Eigen::MatrixXd xx, xy;    // cross products, then squared distances, then scaled k'
      Eigen::MatrixXd kxx, kxy;  // kernel values
      Eigen::VectorXd norms, row_sums;
    };
    Batch<double> centred_;
    Eigen::VectorXd partial_;
    std::vector<char> overflow_;
    std::vector<Scratch> scratch_;
  };

  // demos: n x featureDim FK features, n >= 1. Throws as FkKernel::requireFeatures.
  MmdFkObjective(FkKernel<K> kernel, ConstBatchRef<double> demos) : kernel_(std::move(kernel)) {
    kernel_.requireFeatures(demos, "MmdFkObjective demos", 1);
    mean_ = demos.colwise().mean();
    demos_ = demos.rowwise() - mean_;
    demo_norms_.resize(demos_.rows(), kernel_.numControlPoints());
    for (Index p = 0; p < kernel_.numControlPoints(); ++p)
      demo_norms_.col(p) = demos_.middleCols(p * kernel_.blockDim(), kernel_.blockDim()).rowwise().squaredNorm();
    const Eigen::MatrixXd gram = kernel_.gram(demos_);
    const auto n = static_cast<double>(demos_.rows());
    demo_term_ = demos_.rows() == 1 ? gram(0, 0) : (gram.sum() - gram.trace()) / (n * (n - 1.0));
  }

  [[nodiscard]] const FkKernel<K>& kernel() const { return kernel_; }
  [[nodiscard]] Index numDemos() const { return demos_.rows(); }
  // 1/(n(n-1)) sum_{i != j} K(y_i, y_j), the constant part of MMD^2_u; K(y, y) for one demo.
  [[nodiscard]] double demoTerm() const { return demo_term_; }

  // MMD^2_u(X, Y); samples: m x featureDim, m >= 2. Throws DimensionMismatch for the wrong number
  // of columns, InvalidArgument for m < 2 or a non-finite entry (naming it), NumericalError if
  // the features are too large to square.
  [[nodiscard]] double value(ConstBatchRef<double> samples, Workspace& workspace) const {
    return evaluate(samples, nullptr, workspace);
  }

  // MMD^2_u(X, Y), and gradient = dMMD^2_u / dX (m x featureDim). Throws as value(), and
  // DimensionMismatch if gradient is not samples' shape.
  double valueAndGradient(ConstBatchRef<double> samples, BatchRef<double> gradient, Workspace& workspace) const {
    if (gradient.rows() != samples.rows() || gradient.cols() != samples.cols())
      throw DimensionMismatch(formatMessage("MmdFkObjective: gradient is ", gradient.rows(), " x ", gradient.cols(),
                                            ", samples are ", samples.rows(), " x ", samples.cols()));
    return evaluate(samples, &gradient, workspace);
  }

  // As above with a temporary workspace (allocates).
  [[nodiscard]] double value(ConstBatchRef<double> samples) const {
    Workspace workspace;
    return value(samples, workspace);
  }
  double valueAndGradient(ConstBatchRef<double> samples, BatchRef<double> gradient) const {
    Workspace workspace;
    return valueAndGradient(samples, gradient, workspace);
  }

 private:
  // Below this many multiply-adds per evaluation (about 60 us of one core's work) waking the
  // pool's workers, tens of microseconds, costs more than it can save.
  static constexpr double kParallelMinMultiplyAdds = 1.0e6;

  double evaluate(ConstBatchRef<double> samples, BatchRef<double>* gradient, Workspace& ws) const {
    const char* const who = "MmdFkObjective samples";
    if (samples.cols() != kernel_.featureDim() || samples.rows() < 2)
      kernel_.requireFeatures(samples, who, 2);  // throws, naming the problem
    const Index m = samples.rows(), n = demos_.rows(), num_points = kernel_.numControlPoints();
    const Index block = kernel_.blockDim();
    const auto md = static_cast<double>(m), nd = static_cast<double>(n);
    const double inv_h = 1.0 / static_cast<double>(kernel_.horizon());

    // Multiply-adds per control point: X X^T (half), X Y^T, and with the gradient two products more.
    const double work = md * (0.5 * md + nd) * static_cast<double>(block) * (gradient ? 2.0 : 1.0);
    ThreadPool& pool = currentThreadPool();
    const bool parallel = work * static_cast<double>(num_points) >= kParallelMinMultiplyAdds;
    const auto num_workers = static_cast<std::size_t>(parallel ? pool.numThreads() : 1);
    ws.centred_.resize(m, kernel_.featureDim());
    ws.partial_.resize(num_points);
    ws.overflow_.assign(static_cast<std::size_t>(num_points), 0);
    if (ws.scratch_.size() < num_workers) ws.scratch_.resize(num_workers);

    auto task = [&](Index p, int worker) {
      const double w = kernel_.weights()[p];
      if (w == 0.0) {
        ws.partial_[p] = 0.0;
        if (gradient) gradient->middleCols(p * block, block).setZero();
        return;
      }
      auto& s = ws.scratch_[static_cast<std::size_t>(worker)];
      auto x = ws.centred_.middleCols(p * block, block);
      const auto y = demos_.middleCols(p * block, block);
      x = samples.middleCols(p * block, block).rowwise() - mean_.segment(p * block, block);
      s.norms = x.rowwise().squaredNorm();
      // A NaN or infinity anywhere in the block reaches its row's squared norm.
      if (!std::isfinite(s.norms.sum())) {
        ws.overflow_[static_cast<std::size_t>(p)] = 1;
        return;
      }
      detail::selfCrossProducts(x, s.xx);
      s.xy.noalias() = x * y.transpose();
      detail::crossToSquaredDistances(s.norms, s.norms, inv_h, s.xx);
      detail::crossToSquaredDistances(s.norms, demo_norms_.col(p), inv_h, s.xy);

      const double c_xx = 4.0 * w * inv_h / (md * (md - 1.0)), c_xy = -4.0 * w * inv_h / (md * nd);
      detail::applyKernel(kernel_, gradient != nullptr, c_xx, s.xx, s.kxx);
      detail::applyKernel(kernel_, gradient != nullptr, c_xy, s.xy, s.kxy);
      const double sum_xx = s.kxx.sum() - s.kxx.diagonal().sum();
      ws.partial_[p] = w * (sum_xx / (md * (md - 1.0)) - 2.0 * s.kxy.sum() / (md * nd));
      if (!gradient) return;

      s.xx.diagonal().setZero();  // the U-statistic leaves out i = j
      s.row_sums = s.xx.rowwise().sum() + s.xy.rowwise().sum();
      auto g = gradient->middleCols(p * block, block);
      g.noalias() = s.row_sums.asDiagonal() * x;
      g.noalias() -= s.xx * x;
      g.noalias() -= s.xy * y;
    };
    if (parallel)
      pool.parallelFor(num_points, task);
    else
      for (Index p = 0; p < num_points; ++p) task(p, 0);

    for (Index p = 0; p < num_points; ++p)
      if (ws.overflow_[static_cast<std::size_t>(p)]) {
        kernel_.requireFeatures(samples, who, 2);  // throws at the first non-finite entry
        throw NumericalError(formatMessage(who, ": features of control point ", p,
                                           " are too large to square (|x - mean(demos)|^2 overflows)"));
      }
    double value = demo_term_;
    for (Index p = 0; p < num_points; ++p) value += ws.partial_[p];
    return value;
  }

  FkKernel<K> kernel_;
  Eigen::RowVectorXd mean_;
  Batch<double> demos_;  // centred by mean_
  Eigen::MatrixXd demo_norms_;
  double demo_term_ = 0.0;
};

}  // namespace dse
