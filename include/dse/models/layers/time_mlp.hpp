#pragma once
// The diffusion-step encoder of the DiT and the U-Net (DiT's TimestepEmbedder, Diffusion Policy's
// diffusion_step_encoder): two linear layers of a parameter vector (dse/models/layers/linear_layout.hpp)
// around an activation, applied to rows of step embeddings,
//
//   pre = emb W_1^T + 1 b_1^T,   hidden = act(pre),   out = hidden W_2^T + 1 b_2^T
//
// and its reverse mode. `act(z, out)` and `act_backward(z, d)` are the activation's forward and
// reverse mode (dse/models/layers/silu.hpp, dse/models/layers/mish.hpp). Thread-safe: pure functions.

#include "dse/batch.hpp"
#include "dse/models/layers/linear_layout.hpp"

namespace dse {

template <class Scalar, class Activation>
void timeMlpForward(const Scalar* params, const LinearLayer& first, const LinearLayer& second,
                    ConstBatchRef<Scalar> emb, BatchRef<Scalar> pre, BatchRef<Scalar> hidden, BatchRef<Scalar> out,
                    Activation&& act) {
  pre.noalias() = emb * weightOf(params, first).transpose();
  pre.rowwise() += biasOf(params, first);
  act(pre, hidden);
  out.noalias() = hidden * weightOf(params, second).transpose();
  out.rowwise() += biasOf(params, second);
}

// grad += d L / d (W_1, b_1, W_2, b_2) for d_out = d L / d out; d_hidden (rows x hidden) is scratch.
template <class Scalar, class ActivationBackward>
void timeMlpBackward(const Scalar* params, const LinearLayer& first, const LinearLayer& second,
                     ConstBatchRef<Scalar> emb, ConstBatchRef<Scalar> pre, ConstBatchRef<Scalar> hidden,
                     ConstBatchRef<Scalar> d_out, BatchRef<Scalar> d_hidden, Scalar* grad,
                     ActivationBackward&& act_backward) {
  weightOf(grad, second).noalias() += d_out.transpose() * hidden;
  biasOf(grad, second) += d_out.colwise().sum();
  d_hidden.noalias() = d_out * weightOf(params, second);
  act_backward(pre, d_hidden);
  weightOf(grad, first).noalias() += d_hidden.transpose() * emb;
  biasOf(grad, first) += d_hidden.colwise().sum();
}

}  // namespace dse
