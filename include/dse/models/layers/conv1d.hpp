#pragma once
// One-dimensional convolution (PyTorch's nn.Conv1d with one group and no dilation) over a batch of
// signals as one dense matrix product.
//
// Layout: a signal of `length` positions and C channels is `length` consecutive rows of a row-major
// matrix, one row per position (a trajectory row of dse/batch.hpp, waypoint-major, is exactly its
// dof-channel signal); a batch of samples is their rows stacked, (samples length) x C. Output
// position p of a kernel of k taps with the given stride and zero padding reads input positions
// p stride - padding + j, j = 0 .. k-1, so
//
//   Lout = (length + 2 padding - k) / stride + 1
//   im2col(x) row (b, p) = [x(b, p s - pad + 0), ..., x(b, p s - pad + k-1)]     k Cin entries
//   y = im2col(x) W^T + 1 b^T                                                     (samples Lout) x Cout
//
// with zeros for positions outside [0, length). W is Cout x (k Cin), column j Cin + c the weight of
// input channel c at tap j: PyTorch's Conv1d weight (Cout, Cin, k) permuted to (Cout, k, Cin), so
// that a tap reads one contiguous input row. The reverse mode is the same product transposed:
//
//   dW += dy^T im2col(x),   db += column sums of dy,   dx += im2col^T(dy W)   (col2im: scatter-add)
//
// The im2col matrix is caller-owned scratch (a workspace's), so a call allocates nothing beyond
// what Eigen's matrix product may take for packing. Thread-safe: pure functions of their arguments.

#include <algorithm>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"

namespace dse {

struct Conv1dGeometry {
  Index kernel = 1;
  Index stride = 1;
  Index padding = 0;

  // Stride 1 and kernel / 2 zeros each side: Lout = length for an odd kernel.
  static constexpr Conv1dGeometry same(Index kernel) { return {kernel, 1, kernel / 2}; }

  // Lout; DimensionMismatch unless kernel, stride >= 1, padding in [0, kernel) and the padded
  // signal holds at least one kernel.
  [[nodiscard]] Index outputLength(Index length) const {
    if (kernel < 1 || stride < 1 || padding < 0 || padding >= kernel || length < 1 || length + 2 * padding < kernel)
      throw DimensionMismatch(formatMessage("Conv1dGeometry: kernel ", kernel, ", stride ", stride, ", padding ",
                                            padding, " do not fit a signal of length ", length));
    return (length + 2 * padding - kernel) / stride + 1;
  }
};

namespace detail {

inline Index checkConv1d(const char* who, Index x_rows, Index x_cols, Index samples, Index length,
                         const Conv1dGeometry& g, Index cols_rows, Index cols_cols) {
  const Index out_length = g.outputLength(length);
  if (samples < 0 || x_rows != samples * length)
    throw DimensionMismatch(formatMessage(who, ": the input has ", x_rows, " rows, expected ", samples, " samples x ",
                                          length, " positions"));
  if (cols_rows != samples * out_length || cols_cols != g.kernel * x_cols)
    throw DimensionMismatch(formatMessage(who, ": the im2col matrix is ", cols_rows, " x ", cols_cols, ", expected ",
                                          samples * out_length, " x ", g.kernel * x_cols));
  return out_length;
}

}  // namespace detail

// cols = im2col(x) for `samples` samples of `length` positions: x (samples length) x Cin, cols
// (samples Lout) x (kernel Cin). DimensionMismatch on other sizes.
template <class Scalar>
void im2col(ConstBatchRef<Scalar> x, Index samples, Index length, const Conv1dGeometry& g, BatchRef<Scalar> cols) {
  const Index cin = x.cols();
  const Index out_length = detail::checkConv1d("im2col", x.rows(), cin, samples, length, g, cols.rows(), cols.cols());
  const bool contiguous = x.outerStride() == cin;  // then a row's in-range taps are one stretch of x
  for (Index b = 0; b < samples; ++b)
    for (Index p = 0; p < out_length; ++p) {
      auto row = cols.row(b * out_length + p);
      const Index first = p * g.stride - g.padding;  // the source of tap 0
      const Index lo = std::min(g.kernel, std::max<Index>(0, -first));
      const Index hi = std::max(lo, std::min(g.kernel, length - first));  // taps [lo, hi) are in range
      row.head(lo * cin).setZero();
      row.tail((g.kernel - hi) * cin).setZero();
      if (hi == lo) continue;
      if (contiguous) {
        const Index size = (hi - lo) * cin;
        const Scalar* source = x.data() + (b * length + first + lo) * cin;
        row.segment(lo * cin, size) = Eigen::Map<const Eigen::Matrix<Scalar, 1, Dynamic>>(source, size);
      } else {
        for (Index j = lo; j < hi; ++j) row.segment(j * cin, cin) = x.row(b * length + first + j);
      }
    }
}

// dx += im2col^T(d_cols), the adjoint of im2col: every entry of d_cols is added to the input entry
// it was copied from. Sizes as im2col; DimensionMismatch otherwise.
template <class Scalar>
void col2imAdd(ConstBatchRef<Scalar> d_cols, Index samples, Index length, const Conv1dGeometry& g,
               BatchRef<Scalar> dx) {
  const Index cin = dx.cols();
  const Index out_length =
      detail::checkConv1d("col2imAdd", dx.rows(), cin, samples, length, g, d_cols.rows(), d_cols.cols());
  const bool contiguous = dx.outerStride() == cin;
  for (Index b = 0; b < samples; ++b)
    for (Index p = 0; p < out_length; ++p) {
      const auto row = d_cols.row(b * out_length + p);
      const Index first = p * g.stride - g.padding;
      const Index lo = std::min(g.kernel, std::max<Index>(0, -first));
      const Index hi = std::max(lo, std::min(g.kernel, length - first));
      if (hi == lo) continue;
      if (contiguous) {
        Eigen::Map<Eigen::Matrix<Scalar, 1, Dynamic>>(dx.data() + (b * length + first + lo) * cin, (hi - lo) * cin) +=
            row.segment(lo * cin, (hi - lo) * cin);
      } else {
        for (Index j = lo; j < hi; ++j) dx.row(b * length + first + j) += row.segment(j * cin, cin);
      }
    }
}

// y = conv(x) = im2col(x) W^T + 1 b^T. x: (samples length) x Cin; weight: Cout x (kernel Cin);
// bias: Cout; cols: scratch (samples Lout) x (kernel Cin); y: (samples Lout) x Cout, aliasing
// neither x nor cols. DimensionMismatch on other sizes.
template <class Scalar>
void conv1d(ConstBatchRef<Scalar> x, Index samples, Index length, const Conv1dGeometry& g, ConstBatchRef<Scalar> weight,
            Eigen::Ref<const Eigen::Matrix<Scalar, 1, Dynamic>> bias, BatchRef<Scalar> cols, BatchRef<Scalar> y) {
  im2col<Scalar>(x, samples, length, g, cols);
  if (weight.cols() != cols.cols() || bias.size() != weight.rows() || y.rows() != cols.rows() ||
      y.cols() != weight.rows())
    throw DimensionMismatch(formatMessage("conv1d: weight is ", weight.rows(), " x ", weight.cols(), ", bias has ",
                                          bias.size(), " entries, y is ", y.rows(), " x ", y.cols(),
                                          "; expected Cout x ", cols.cols(), ", Cout and ", cols.rows(), " x Cout"));
  y.rowwise() = bias;  // then accumulate: Eigen would otherwise zero y before the product
  y.noalias() += cols * weight.transpose();
}

// dx += d(conv)/dx^T dy = im2col^T(dy W). dy: (samples Lout) x Cout; d_cols: scratch (samples Lout) x
// (kernel Cin); dx: (samples length) x Cin. DimensionMismatch on other sizes.
template <class Scalar>
void conv1dInputGradient(ConstBatchRef<Scalar> dy, Index samples, Index length, const Conv1dGeometry& g,
                         ConstBatchRef<Scalar> weight, BatchRef<Scalar> d_cols, BatchRef<Scalar> dx) {
  if (dy.cols() != weight.rows() || d_cols.rows() != dy.rows() || d_cols.cols() != weight.cols())
    throw DimensionMismatch(formatMessage("conv1dInputGradient: dy is ", dy.rows(), " x ", dy.cols(), ", weight ",
                                          weight.rows(), " x ", weight.cols(), ", d_cols ", d_cols.rows(), " x ",
                                          d_cols.cols()));
  d_cols.noalias() = dy * weight;
  col2imAdd<Scalar>(d_cols, samples, length, g, dx);
}

// d_weight += dy^T im2col(x) and d_bias += the column sums of dy. cols: scratch as in conv1d;
// d_weight: Cout x (kernel Cin); d_bias: Cout. DimensionMismatch on other sizes.
template <class Scalar>
void conv1dParameterGradient(ConstBatchRef<Scalar> x, Index samples, Index length, const Conv1dGeometry& g,
                             ConstBatchRef<Scalar> dy, BatchRef<Scalar> cols, BatchRef<Scalar> d_weight,
                             Eigen::Ref<Eigen::Matrix<Scalar, 1, Dynamic>> d_bias) {
  im2col<Scalar>(x, samples, length, g, cols);
  if (dy.rows() != cols.rows() || d_weight.rows() != dy.cols() || d_weight.cols() != cols.cols() ||
      d_bias.size() != dy.cols())
    throw DimensionMismatch(formatMessage("conv1dParameterGradient: dy is ", dy.rows(), " x ", dy.cols(), ", d_weight ",
                                          d_weight.rows(), " x ", d_weight.cols(), ", d_bias has ", d_bias.size(),
                                          " entries; im2col is ", cols.rows(), " x ", cols.cols()));
  d_weight.noalias() += dy.transpose() * cols;
  d_bias += dy.colwise().sum();
}

}  // namespace dse
