#pragma once
// Layer normalisation without affine parameters, one row at a time (PyTorch's
// nn.LayerNorm(C, eps, elementwise_affine=False), the norm of DiT's adaLN blocks):
//
//   y = (x - mean(x)) r,   r = 1 / sqrt(var(x) + eps),   var(x) = mean((x - mean(x))^2)  (biased)
//
// and its reverse mode, from the y and r of the forward pass:
//
//   dL/dx = r (dL/dy - mean(dL/dy) - y mean(dL/dy * y))
//
// Both take two passes over a row (the mean, then the centred variance), so a row with a large
// offset keeps its digits. Matrices are row-major, one normalised vector per row.
// Thread-safe: pure functions of their arguments.

#include <cmath>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"

namespace dse {

inline constexpr double kLayerNormEpsilon = 1e-6;  // DiT's

// y = LN(x) row by row and rstd(i) = r of row i. x, y: n x C (y may be x); rstd: n entries.
// DimensionMismatch on other sizes or C = 0, InvalidArgument unless eps > 0 and finite.
template <class Scalar>
void layerNorm(ConstBatchRef<Scalar> x, BatchRef<Scalar> y, Eigen::Ref<Vector<Scalar>> rstd,
               double eps = kLayerNormEpsilon) {
  if (y.rows() != x.rows() || y.cols() != x.cols() || rstd.size() != x.rows() || x.cols() == 0)
    throw DimensionMismatch(formatMessage("layerNorm: x is ", x.rows(), " x ", x.cols(), ", y ", y.rows(), " x ",
                                          y.cols(), ", rstd has ", rstd.size(),
                                          " entries; expected n x C twice (C >= 1) and n"));
  if (!(eps > 0.0) || !std::isfinite(eps))
    throw InvalidArgument(formatMessage("layerNorm: eps = ", eps, " is not finite and > 0"));
  const auto epsilon = static_cast<Scalar>(eps);
  for (Index i = 0; i < x.rows(); ++i) {
    const Scalar mean = x.row(i).mean();
    const Scalar variance = (x.row(i).array() - mean).square().mean();
    const Scalar r = Scalar(1) / std::sqrt(variance + epsilon);
    rstd[i] = r;
    y.row(i).array() = (x.row(i).array() - mean) * r;
  }
}

// dx += dL/dx for dy = dL/dy, given the y and rstd that layerNorm wrote. All matrices n x C, rstd n
// entries; dx must not alias y or dy. DimensionMismatch on other sizes.
template <class Scalar>
void layerNormBackward(ConstBatchRef<Scalar> y, Eigen::Ref<const Vector<Scalar>> rstd, ConstBatchRef<Scalar> dy,
                       BatchRef<Scalar> dx) {
  if (dy.rows() != y.rows() || dy.cols() != y.cols() || dx.rows() != y.rows() || dx.cols() != y.cols() ||
      rstd.size() != y.rows() || y.cols() == 0)
    throw DimensionMismatch(formatMessage("layerNormBackward: y is ", y.rows(), " x ", y.cols(), ", dy ", dy.rows(),
                                          " x ", dy.cols(), ", dx ", dx.rows(), " x ", dx.cols(), ", rstd has ",
                                          rstd.size(), " entries; expected n x C and n"));
  const Scalar inv_c = Scalar(1) / static_cast<Scalar>(y.cols());
  for (Index i = 0; i < y.rows(); ++i) {
    const Scalar mean_dy = dy.row(i).sum() * inv_c;
    const Scalar mean_dy_y = dy.row(i).dot(y.row(i)) * inv_c;
    dx.row(i).array() += rstd[i] * (dy.row(i).array() - mean_dy - y.row(i).array() * mean_dy_y);
  }
}

}  // namespace dse
