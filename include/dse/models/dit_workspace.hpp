#pragma once
// DitDenoiser's Workspace (dse/models/dit_denoiser.hpp): the scratch of one evaluation, owned by
// the caller (Pinocchio's Data). Contents are unspecified between calls, except that
// trainingBackward reads what the last trainingForward left. Tokens are rows, one per (sample,
// waypoint); per-sample quantities have one row per sample. With gradients it keeps every block's
// activations, (8 + mlp_ratio) C + heads horizon scalars per token and block.

#include <vector>

#include "dse/batch.hpp"

namespace dse {

template <class Scalar>
struct DitWorkspace {
  // The activations of one block that its reverse mode reads. Without gradients every block
  // uses the first.
  struct Block {
    Batch<Scalar> modulation;        // samples x 6C: sh1 sc1 g1 sh2 sc2 g2
    Batch<Scalar> normed_attention;  // tokens x C: LN(x) before the attention
    Vector<Scalar> rstd_attention;   // tokens
    Batch<Scalar> qkv;               // tokens x 3C
    Batch<Scalar> probabilities;     // (samples heads horizon) x horizon: P per sample and head
    Batch<Scalar> attention;         // tokens x C: the heads' outputs side by side
    Batch<Scalar> projected;         // tokens x C: Attn(.)
    Batch<Scalar> normed_mlp;        // tokens x C: LN(x) before the MLP
    Vector<Scalar> rstd_mlp;         // tokens
    Batch<Scalar> expanded;          // tokens x RC: W_1 u + b_1, before GELU
    Batch<Scalar> mlp;               // tokens x C: Mlp(.)
  };
  std::vector<Block> blocks;
  Batch<Scalar> tokens;            // tokens x dof: a_t, one token per row
  Batch<Scalar> position;          // horizon x C: P + b_x
  Batch<Scalar> stream;            // tokens x C: the residual stream x
  Batch<Scalar> modulated;         // tokens x C: LN(x) (1 + sc) + sh, scratch
  Batch<Scalar> activated;         // tokens x RC: GELU(expanded), scratch
  Batch<Scalar> final_modulation;  // samples x 2C: sh sc
  Batch<Scalar> normed_final;      // tokens x C
  Vector<Scalar> rstd_final;       // tokens
  Batch<Scalar> output;            // tokens x dof: eps, one token per row
  Batch<Scalar> embedding;         // rows x E: emb(t); one row unless training
  Batch<Scalar> time_pre;          // rows x C: W_t1 emb + b_t1
  Batch<Scalar> time_hidden;       // rows x C: SiLU(time_pre)
  Batch<Scalar> time_condition;    // 1 x C: W_t2 SiLU(time_pre) + b_t2 of predictNoise / noiseVjp
  Batch<Scalar> condition;         // samples x C: c
  Batch<Scalar> silu_condition;    // samples x C: s
  Batch<Scalar> observations;      // samples x obs: trainingForward's copy of its input
  // Reverse mode.
  Batch<Scalar> d_output;       // tokens x dof
  Batch<Scalar> d_stream;       // tokens x C
  Batch<Scalar> d_modulated;    // tokens x C
  Batch<Scalar> d_attention;    // tokens x C
  Batch<Scalar> d_qkv;          // tokens x 3C
  Batch<Scalar> d_expanded;     // tokens x RC
  Batch<Scalar> d_scores;       // tokens x horizon: one horizon x horizon scratch per sample
  Batch<Scalar> d_modulation;   // samples x 6C (2C for the final layer)
  Batch<Scalar> d_condition;    // samples x C: dL/ds, then dL/dc
  Batch<Scalar> d_time_hidden;  // samples x C
  Batch<Scalar> d_tokens;       // tokens x dof
  Index training_rows = -1;     // samples of the last trainingForward, -1 if none
};

}  // namespace dse
