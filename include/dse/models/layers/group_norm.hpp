#pragma once
// Group normalisation (Wu & He 2018; PyTorch's nn.GroupNorm(groups, C, eps) with its per-channel
// affine weight gamma and bias beta, the norm of Diffusion Policy's Conv1dBlock) for signals laid
// out position-major: a sample is `length` consecutive rows of a row-major matrix, one row per
// position, one column per channel (dse/models/layers/conv1d.hpp). The C channels form `groups`
// consecutive groups of C / groups; every (sample, group) block of length x C / groups entries is
// normalised by its own mean and biased variance:
//
//   xhat = (x - mean) r,   r = 1 / sqrt(var + eps),   y = gamma xhat + beta   (per channel)
//
// and its reverse mode, from the xhat and r of the forward pass, over the same block:
//
//   dxhat = gamma dy,   dL/dx = r (dxhat - mean(dxhat) - xhat mean(dxhat xhat))
//   dL/dgamma = sum dy xhat,   dL/dbeta = sum dy   (over positions and samples)
//
// Both take two passes over a block (the mean, then the centred variance), so a signal with a
// large offset keeps its digits. Thread-safe: pure functions of their arguments.

#include <algorithm>
#include <cmath>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"

namespace dse {

inline constexpr double kGroupNormEpsilon = 1e-5;  // PyTorch's

template <class Scalar>
using ConstRowVectorRef = Eigen::Ref<const Eigen::Matrix<Scalar, 1, Dynamic>>;
template <class Scalar>
using RowVectorRef = Eigen::Ref<Eigen::Matrix<Scalar, 1, Dynamic>>;

namespace detail {

inline void checkSameShape(const char* who, const char* name, Index rows, Index cols, Index expected_rows,
                           Index expected_cols) {
  if (rows != expected_rows || cols != expected_cols)
    throw DimensionMismatch(
        formatMessage(who, ": ", name, " is ", rows, " x ", cols, ", expected ", expected_rows, " x ", expected_cols));
}

// The samples and group width of a (samples length) x C signal in `groups` groups, after checking
// it and the sizes of d (its xhat, y or gradient), rstd and gamma that every pass shares.
struct GroupNormShape {
  Index samples, width;
};
template <class Scalar>
GroupNormShape checkGroupNorm(const char* who, const ConstBatchRef<Scalar>& x, Index length, Index groups,
                              const char* d_name, const BatchRef<Scalar>& d, const ConstBatchRef<Scalar>& rstd,
                              const ConstRowVectorRef<Scalar>& gamma) {
  const Index rows = x.rows(), c = x.cols();
  if (length < 1 || rows % length != 0 || groups < 1 || c % groups != 0)
    throw DimensionMismatch(formatMessage(who, ": ", rows, " x ", c, " is not whole samples of length ", length, " in ",
                                          groups, " groups of channels"));
  checkSameShape(who, d_name, d.rows(), d.cols(), rows, c);
  checkSameShape(who, "rstd", rstd.rows(), rstd.cols(), rows / length, groups);
  checkSameShape(who, "gamma", 1, gamma.size(), 1, c);
  return {rows / length, c / groups};
}

// Narrow groups (Diffusion Policy's 8 groups of a few dozen channels) are too narrow for the
// widest packets, so statistics are gathered per channel over a sample's rows, vectorised along
// the row, then summed per group: in spans of whole groups held in stack rows of kGroupNormSpan
// channels. Groups wider than a span are reduced block by block, which vectorises well.
inline constexpr Index kGroupNormSpan = 256;
template <class Scalar>
using ChannelRow = Eigen::Matrix<Scalar, 1, Dynamic, Eigen::RowMajor, 1, kGroupNormSpan>;

// Calls body(c0, w) for consecutive spans [c0, c0 + w) of whole groups of `width` channels.
template <class Body>
void forEachGroupSpan(Index channels, Index width, Body&& body) {
  const Index span = std::max<Index>(1, kGroupNormSpan / width) * width;
  for (Index c0 = 0; c0 < channels; c0 += span) body(c0, std::min(span, channels - c0));
}

}  // namespace detail

// xhat, y = GroupNorm(x) and rstd(b, g) = r of sample b's group g. x, xhat, y: (samples length) x C
// (xhat may be x); gamma, beta: C; rstd: samples x groups. DimensionMismatch on other sizes,
// InvalidArgument unless eps > 0 and finite.
template <class Scalar>
void groupNorm(ConstBatchRef<Scalar> x, Index length, Index groups, ConstRowVectorRef<Scalar> gamma,
               ConstRowVectorRef<Scalar> beta, BatchRef<Scalar> xhat, BatchRef<Scalar> y, BatchRef<Scalar> rstd,
               double eps = kGroupNormEpsilon) {
  constexpr const char* kWho = "groupNorm";
  const Index c = x.cols();
  const auto shape = detail::checkGroupNorm<Scalar>(kWho, x, length, groups, "xhat", xhat, rstd, gamma);
  const Index samples = shape.samples, width = shape.width;
  detail::checkSameShape(kWho, "y", y.rows(), y.cols(), x.rows(), c);
  detail::checkSameShape(kWho, "beta", 1, beta.size(), 1, c);
  if (!(eps > 0.0) || !std::isfinite(eps))
    throw InvalidArgument(formatMessage(kWho, ": eps = ", eps, " is not finite and > 0"));
  const auto epsilon = static_cast<Scalar>(eps);
  const Scalar inv_n = Scalar(1) / static_cast<Scalar>(length * width);
  if (width > detail::kGroupNormSpan) {
    for (Index b = 0; b < samples; ++b)
      for (Index g = 0; g < groups; ++g) {
        const auto block = x.block(b * length, g * width, length, width);
        const Scalar mean = block.sum() * inv_n;
        const Scalar r = Scalar(1) / std::sqrt((block.array() - mean).square().sum() * inv_n + epsilon);
        rstd(b, g) = r;
        auto normed = xhat.block(b * length, g * width, length, width);
        normed.array() = (block.array() - mean) * r;
        y.block(b * length, g * width, length, width).array() =
            (normed.array().rowwise() * gamma.segment(g * width, width).array()).rowwise() +
            beta.segment(g * width, width).array();
      }
    return;
  }
  detail::ChannelRow<Scalar> sum, mean, r;
  for (Index b = 0; b < samples; ++b)
    detail::forEachGroupSpan(c, width, [&](Index c0, Index w) {
      const auto xs = x.block(b * length, c0, length, w);
      mean.resize(w);  // within the fixed capacity: no allocation
      r.resize(w);
      sum = xs.colwise().sum();
      for (Index g = 0; g < w; g += width) mean.segment(g, width).setConstant(sum.segment(g, width).sum() * inv_n);
      sum = (xs.rowwise() - mean.head(w)).array().square().matrix().colwise().sum();
      for (Index g = 0; g < w; g += width) {
        const Scalar rg = Scalar(1) / std::sqrt(sum.segment(g, width).sum() * inv_n + epsilon);
        rstd(b, (c0 + g) / width) = rg;
        r.segment(g, width).setConstant(rg);
      }
      auto normed = xhat.block(b * length, c0, length, w);
      normed.array() = (xs.rowwise() - mean.head(w)).array().rowwise() * r.head(w).array();  // after every read of xs
      y.block(b * length, c0, length, w).array() =
          (normed.array().rowwise() * gamma.segment(c0, w).array()).rowwise() + beta.segment(c0, w).array();
    });
}

// d_gamma += sum of dy xhat and d_beta += sum of dy over every row: the affine parameters' gradient.
// dy, xhat: n x C; d_gamma, d_beta: C. DimensionMismatch on other sizes.
template <class Scalar>
void groupNormAffineGradient(ConstBatchRef<Scalar> xhat, ConstBatchRef<Scalar> dy, RowVectorRef<Scalar> d_gamma,
                             RowVectorRef<Scalar> d_beta) {
  constexpr const char* kWho = "groupNormAffineGradient";
  detail::checkSameShape(kWho, "dy", dy.rows(), dy.cols(), xhat.rows(), xhat.cols());
  detail::checkSameShape(kWho, "d_gamma", 1, d_gamma.size(), 1, xhat.cols());
  detail::checkSameShape(kWho, "d_beta", 1, d_beta.size(), 1, xhat.cols());
  d_gamma += (dy.array() * xhat.array()).matrix().colwise().sum();
  d_beta += dy.colwise().sum();
}

// d = dL/dy on entry, dL/dx on return, given the xhat and rstd groupNorm wrote. xhat, d:
// (samples length) x C; gamma: C; rstd: samples x groups; d must not alias xhat.
// DimensionMismatch on other sizes.
template <class Scalar>
void groupNormBackward(ConstBatchRef<Scalar> xhat, ConstBatchRef<Scalar> rstd, Index length, Index groups,
                       ConstRowVectorRef<Scalar> gamma, BatchRef<Scalar> d) {
  const Index c = xhat.cols();
  const auto shape = detail::checkGroupNorm<Scalar>("groupNormBackward", xhat, length, groups, "d", d, rstd, gamma);
  const Index samples = shape.samples, width = shape.width;
  const Scalar inv_n = Scalar(1) / static_cast<Scalar>(length * width);
  if (width > detail::kGroupNormSpan) {
    for (Index b = 0; b < samples; ++b)
      for (Index g = 0; g < groups; ++g) {
        auto block = d.block(b * length, g * width, length, width);
        const auto normed = xhat.block(b * length, g * width, length, width);
        block.array().rowwise() *= gamma.segment(g * width, width).array();  // dxhat
        const Scalar mean = block.sum() * inv_n;
        const Scalar mean_x = (block.array() * normed.array()).sum() * inv_n;
        block.array() = rstd(b, g) * (block.array() - mean - normed.array() * mean_x);
      }
    return;
  }
  detail::ChannelRow<Scalar> sum, sum_x, mean, mean_x, r;
  for (Index b = 0; b < samples; ++b)
    detail::forEachGroupSpan(c, width, [&](Index c0, Index w) {
      auto ds = d.block(b * length, c0, length, w);
      const auto normed = xhat.block(b * length, c0, length, w);
      ds.array().rowwise() *= gamma.segment(c0, w).array();  // dxhat
      mean.resize(w);                                        // within the fixed capacity: no allocation
      mean_x.resize(w);
      r.resize(w);
      sum = ds.colwise().sum();
      sum_x = (ds.array() * normed.array()).matrix().colwise().sum();
      for (Index g = 0; g < w; g += width) {
        mean.segment(g, width).setConstant(sum.segment(g, width).sum() * inv_n);
        mean_x.segment(g, width).setConstant(sum_x.segment(g, width).sum() * inv_n);
        r.segment(g, width).setConstant(rstd(b, (c0 + g) / width));
      }
      ds.array() = ((ds.array().rowwise() - mean.head(w).array()) - normed.array().rowwise() * mean_x.head(w).array())
                       .rowwise() *
                   r.head(w).array();
    });
}

}  // namespace dse
