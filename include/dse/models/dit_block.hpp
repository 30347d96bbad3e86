#pragma once
// DitBlock: one adaLN-Zero transformer block of the DitDenoiser (dse/models/dit_denoiser.hpp), its
// place in the parameter vector, its initialisation, and its forward and reverse passes over the
// tokens of a range of samples. With C = hidden and s = SiLU(c) the sample's condition,
//   [sh1 sc1 g1 sh2 sc2 g2] = W_m s + b_m                          (6 C entries per sample)
//   x <- x + g1 * Attn(LN(x) (1 + sc1) + sh1),  Attn(u) = MHA(u W_qkv^T + b_qkv) W_proj^T + b_proj
//   x <- x + g2 * Mlp(LN(x) (1 + sc2) + sh2),   Mlp(u) = GELU(u W_1^T + b_1) W_2^T + b_2
// The residual stream x, the condition and the scratch are the DitWorkspace's
// (dse/models/dit_workspace.hpp); the activations the reverse pass reads are one of its Blocks.

#include <cstddef>

#include "dse/batch.hpp"
#include "dse/models/dit_workspace.hpp"
#include "dse/models/layers/adaptive_layer_norm.hpp"
#include "dse/models/layers/gelu.hpp"
#include "dse/models/layers/layer_norm.hpp"
#include "dse/models/layers/linear_layout.hpp"
#include "dse/models/layers/multi_head_attention.hpp"
#include "dse/rng.hpp"

namespace dse {

template <class Scalar>
struct DitBlock {
  LinearLayer qkv, proj, fc1, fc2, modulation;

  // The block's layers appended to `layout`, in the parameter vector's order.
  static DitBlock layOut(LinearLayout& layout, Index hidden, Index mlp_width) {
    DitBlock b;
    b.qkv = layout.linear(hidden, 3 * hidden);
    b.proj = layout.linear(hidden, hidden);
    b.fc1 = layout.linear(hidden, mlp_width);
    b.fc2 = layout.linear(mlp_width, hidden);
    b.modulation = layout.linear(hidden, 6 * hidden);
    return b;
  }

  // DiT's: Xavier-uniform weights of the attention and the MLP; the modulation stays zero, so the
  // block starts as the identity (adaLN-Zero).
  void initialize(Vector<Scalar>& params, Rng& rng) const {
    for (const LinearLayer* l : {&qkv, &proj, &fc1, &fc2}) initXavierUniform(params, *l, rng);
  }

  // The block on the tokens of samples s0 .. s0+n of ws.stream (updated in place), with the
  // activations kept in ws.blocks[slot].
  void forward(const Scalar* params, const AdaLnModulation& adaln, Index heads, Index s0, Index n,
               DitWorkspace<Scalar>& ws, std::size_t slot) const {
    const Index h = adaln.horizon, c = adaln.hidden, t0 = s0 * h, nt = n * h;
    auto x = ws.stream.middleRows(t0, nt);
    const auto s = ws.silu_condition.middleRows(s0, n);
    auto& a = ws.blocks[slot];
    auto mod = a.modulation.middleRows(s0, n);
    mod.noalias() = s * weightOf(params, modulation).transpose();
    mod.rowwise() += biasOf(params, modulation);
    // Attention branch.
    layerNorm<Scalar>(x, a.normed_attention.middleRows(t0, nt), a.rstd_attention.segment(t0, nt));
    adaln.modulate(a.normed_attention, a.modulation, 0, s0, n, ws.modulated);
    auto q = a.qkv.middleRows(t0, nt);
    q.noalias() = ws.modulated.middleRows(t0, nt) * weightOf(params, qkv).transpose();
    q.rowwise() += biasOf(params, qkv);
    for (Index b = s0; b < s0 + n; ++b)
      multiHeadAttention<Scalar>(a.qkv.middleRows(b * h, h), heads,
                                 a.probabilities.middleRows(b * heads * h, heads * h),
                                 a.attention.middleRows(b * h, h));
    auto projected = a.projected.middleRows(t0, nt);
    projected.noalias() = a.attention.middleRows(t0, nt) * weightOf(params, proj).transpose();
    projected.rowwise() += biasOf(params, proj);
    adaln.addGated(a.projected, a.modulation, 2 * c, s0, n, ws.stream);
    // MLP branch.
    layerNorm<Scalar>(x, a.normed_mlp.middleRows(t0, nt), a.rstd_mlp.segment(t0, nt));
    adaln.modulate(a.normed_mlp, a.modulation, 3 * c, s0, n, ws.modulated);
    auto expanded = a.expanded.middleRows(t0, nt);
    expanded.noalias() = ws.modulated.middleRows(t0, nt) * weightOf(params, fc1).transpose();
    expanded.rowwise() += biasOf(params, fc1);
    gelu<Scalar>(expanded, ws.activated.middleRows(t0, nt));
    auto mlp = a.mlp.middleRows(t0, nt);
    mlp.noalias() = ws.activated.middleRows(t0, nt) * weightOf(params, fc2).transpose();
    mlp.rowwise() += biasOf(params, fc2);
    adaln.addGated(a.mlp, a.modulation, 5 * c, s0, n, ws.stream);
  }

  // Reverse mode of forward(..., slot) for dL/dx (after the block) in ws.d_stream, left there as
  // dL/dx before the block; ws.d_modulated is scratch. With `grad`, adds the block's parameter
  // gradients to grad and dL/ds to ws.d_condition.
  void backward(const Scalar* params, const AdaLnModulation& adaln, Index heads, Index s0, Index n, Scalar* grad,
                DitWorkspace<Scalar>& ws, std::size_t slot) const {
    const Index h = adaln.horizon, c = adaln.hidden, t0 = s0 * h, nt = n * h;
    const bool g = grad != nullptr;
    const auto s = ws.silu_condition.middleRows(s0, n);
    auto du = ws.d_modulated.middleRows(t0, nt);
    auto dx = ws.d_stream.middleRows(t0, nt);
    auto d_mod = ws.d_modulation.middleRows(s0, n);
    auto d_s = ws.d_condition.middleRows(s0, n);
    const auto& a = ws.blocks[slot];
    // MLP branch: x += g2 * (GELU(u W_1^T + b_1) W_2^T + b_2), u = LN(x) (1 + sc2) + sh2.
    adaln.gatedBackward(a.mlp, a.modulation, 5 * c, s0, n, g, ws.d_stream, ws.d_modulation, ws.d_modulated);
    auto d_expanded = ws.d_expanded.middleRows(t0, nt);
    if (g) {
      gelu<Scalar>(a.expanded.middleRows(t0, nt), ws.activated.middleRows(t0, nt));
      weightOf(grad, fc2).noalias() += du.transpose() * ws.activated.middleRows(t0, nt);
      biasOf(grad, fc2) += du.colwise().sum();
    }
    d_expanded.noalias() = du * weightOf(params, fc2);
    geluBackward<Scalar>(a.expanded.middleRows(t0, nt), d_expanded);
    if (g) {
      adaln.modulate(a.normed_mlp, a.modulation, 3 * c, s0, n, ws.modulated);
      weightOf(grad, fc1).noalias() += d_expanded.transpose() * ws.modulated.middleRows(t0, nt);
      biasOf(grad, fc1) += d_expanded.colwise().sum();
    }
    du.noalias() = d_expanded * weightOf(params, fc1);
    adaln.modulateBackward(a.normed_mlp, a.modulation, 3 * c, s0, n, g, ws.d_modulation, 3 * c, ws.d_modulated);
    layerNormBackward<Scalar>(a.normed_mlp.middleRows(t0, nt), a.rstd_mlp.segment(t0, nt), du, dx);
    // Attention branch: x += g1 * (MHA(u W_qkv^T + b_qkv) W_proj^T + b_proj), u = LN(x) (1 + sc1) + sh1.
    adaln.gatedBackward(a.projected, a.modulation, 2 * c, s0, n, g, ws.d_stream, ws.d_modulation, ws.d_modulated);
    if (g) {
      weightOf(grad, proj).noalias() += du.transpose() * a.attention.middleRows(t0, nt);
      biasOf(grad, proj) += du.colwise().sum();
    }
    ws.d_attention.middleRows(t0, nt).noalias() = du * weightOf(params, proj);
    for (Index b = s0; b < s0 + n; ++b)
      multiHeadAttentionBackward<Scalar>(
          a.qkv.middleRows(b * h, h), heads, a.probabilities.middleRows(b * heads * h, heads * h),
          ws.d_attention.middleRows(b * h, h), ws.d_qkv.middleRows(b * h, h), ws.d_scores.middleRows(b * h, h));
    const auto d_qkv = ws.d_qkv.middleRows(t0, nt);
    if (g) {
      adaln.modulate(a.normed_attention, a.modulation, 0, s0, n, ws.modulated);
      weightOf(grad, qkv).noalias() += d_qkv.transpose() * ws.modulated.middleRows(t0, nt);
      biasOf(grad, qkv) += d_qkv.colwise().sum();
    }
    du.noalias() = d_qkv * weightOf(params, qkv);
    adaln.modulateBackward(a.normed_attention, a.modulation, 0, s0, n, g, ws.d_modulation, 0, ws.d_modulated);
    layerNormBackward<Scalar>(a.normed_attention.middleRows(t0, nt), a.rstd_attention.segment(t0, nt), du, dx);
    if (g) {
      weightOf(grad, modulation).noalias() += d_mod.transpose() * s;
      biasOf(grad, modulation) += d_mod.colwise().sum();
      d_s.noalias() += d_mod * weightOf(params, modulation);
    }
  }
};

}  // namespace dse
