#pragma once
// Multi-head scaled dot-product self-attention over one sequence of L tokens, and its reverse mode
// (Vaswani et al. 2017; the attention of DiT's blocks without its projections).
//
// The input is the output of the qkv projection, L x 3C row-major with columns [Q | K | V] and head
// h owning columns [h d, (h + 1) d) of each, d = C / heads (timm's Attention layout). Per head
//
//   S_h = Q_h K_h^T / sqrt(d),   P_h = softmax of each row of S_h,   out[:, h d : (h + 1) d] = P_h V_h
//
// The softmax subtracts each row's maximum before exp, so no score overflows, and holds the shifted
// scores at kAttentionScoreFloor (-80 in float, -700 in double): a weight below e^-80 of the row's
// largest stays a normal number instead of a subnormal, which x86 multiplies far more slowly; the
// change is below the rounding of the row's sum. The reverse mode,
// given dO = dL/dout and the P_h of the forward pass, is
//
//   dV_h = P_h^T dO_h,   dP_h = dO_h V_h^T,   dS_h = P_h * (dP_h - rowsum(dP_h * P_h)),
//   dQ_h = dS_h K_h / sqrt(d),   dK_h = dS_h^T Q_h / sqrt(d)
//
// Products are dense (L x d)(d x L) and (L x L)(L x d) matrix products per head.
// Thread-safe: pure functions of their arguments.

#include <cmath>
#include <type_traits>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/models/layers/subnormal_floor.hpp"

namespace dse {

template <class Scalar>
inline constexpr Scalar kAttentionScoreFloor = kSubnormalFloor<Scalar>;

namespace detail {
inline void checkAttentionSizes(const char* who, Index tokens, Index qkv_cols, Index heads, Index probs_rows,
                                Index probs_cols, Index out_rows, Index out_cols) {
  if (heads < 1 || qkv_cols % 3 != 0 || (qkv_cols / 3) % heads != 0 || qkv_cols == 0)
    throw DimensionMismatch(formatMessage(who, ": qkv has ", qkv_cols,
                                          " columns, not 3 C with C a positive multiple of ", "heads = ", heads));
  if (probs_rows != heads * tokens || probs_cols != tokens || out_rows != tokens || out_cols != qkv_cols / 3)
    throw DimensionMismatch(formatMessage(who, ": for ", tokens, " tokens, ", heads, " heads and C = ", qkv_cols / 3,
                                          " the probabilities must be ", heads * tokens, " x ", tokens, " (are ",
                                          probs_rows, " x ", probs_cols, ") and the output ", tokens, " x ",
                                          qkv_cols / 3, " (is ", out_rows, " x ", out_cols, ")"));
}
}  // namespace detail

// out = the heads' attention outputs side by side (L x C); probs = P_0 .. P_{heads-1} stacked
// ((heads L) x L), kept for the reverse mode. qkv: L x 3C. out and probs must not alias qkv.
// DimensionMismatch on other sizes.
template <class Scalar>
void multiHeadAttention(ConstBatchRef<Scalar> qkv, Index heads, BatchRef<Scalar> probs, BatchRef<Scalar> out) {
  const Index tokens = qkv.rows();
  detail::checkAttentionSizes("multiHeadAttention", tokens, qkv.cols(), heads, probs.rows(), probs.cols(), out.rows(),
                              out.cols());
  const Index c = qkv.cols() / 3, d = c / heads;
  const auto scale = static_cast<Scalar>(1.0 / std::sqrt(static_cast<double>(d)));
  for (Index h = 0; h < heads; ++h) {
    auto p = probs.middleRows(h * tokens, tokens);
    p.noalias() = scale * qkv.middleCols(h * d, d) * qkv.middleCols(c + h * d, d).transpose();
    for (Index i = 0; i < tokens; ++i) {
      auto row = p.row(i).array();
      row = (row - row.maxCoeff()).max(kAttentionScoreFloor<Scalar>).exp();
      row *= Scalar(1) / row.sum();
    }
    out.middleCols(h * d, d).noalias() = p * qkv.middleCols(2 * c + h * d, d);
  }
}

// d_qkv = dL/dqkv (L x 3C) for d_out = dL/dout (L x C), given the qkv and probs of the forward
// pass. scratch: L x L, overwritten. d_qkv and scratch must not alias the inputs.
// DimensionMismatch on other sizes.
template <class Scalar>
void multiHeadAttentionBackward(ConstBatchRef<Scalar> qkv, Index heads, ConstBatchRef<Scalar> probs,
                                ConstBatchRef<Scalar> d_out, BatchRef<Scalar> d_qkv, BatchRef<Scalar> scratch) {
  const Index tokens = qkv.rows();
  detail::checkAttentionSizes("multiHeadAttentionBackward", tokens, qkv.cols(), heads, probs.rows(), probs.cols(),
                              d_out.rows(), d_out.cols());
  if (d_qkv.rows() != tokens || d_qkv.cols() != qkv.cols() || scratch.rows() != tokens || scratch.cols() != tokens)
    throw DimensionMismatch(formatMessage("multiHeadAttentionBackward: d_qkv is ", d_qkv.rows(), " x ", d_qkv.cols(),
                                          " and scratch ", scratch.rows(), " x ", scratch.cols(), ", expected ", tokens,
                                          " x ", qkv.cols(), " and ", tokens, " x ", tokens));
  const Index c = qkv.cols() / 3, d = c / heads;
  const auto scale = static_cast<Scalar>(1.0 / std::sqrt(static_cast<double>(d)));
  for (Index h = 0; h < heads; ++h) {
    const auto p = probs.middleRows(h * tokens, tokens);
    const auto d_head = d_out.middleCols(h * d, d);
    d_qkv.middleCols(2 * c + h * d, d).noalias() = p.transpose() * d_head;
    scratch.noalias() = d_head * qkv.middleCols(2 * c + h * d, d).transpose();
    for (Index i = 0; i < tokens; ++i) {
      const Scalar dot = scratch.row(i).dot(p.row(i));
      scratch.row(i).array() = p.row(i).array() * (scratch.row(i).array() - dot);
    }
    d_qkv.middleCols(h * d, d).noalias() = scale * scratch * qkv.middleCols(c + h * d, d);
    d_qkv.middleCols(c + h * d, d).noalias() = scale * scratch.transpose() * qkv.middleCols(h * d, d);
  }
}

}  // namespace dse
