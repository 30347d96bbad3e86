#pragma once
// DitDenoiser: a DiT-style temporal transformer that predicts the noise of a trajectory, the network
// of the paper's §IV-A ("the smallest variant of DiT, conditioned on the initial state of the robot
// in configuration space ... using AdaLN"; Peebles & Xie 2023, adaLN-Zero blocks).
//
// A row a_t of horizon * dof entries (waypoint-major, dse/batch.hpp) is a sequence of `horizon`
// tokens of `dof` entries. With C = hidden, per sample:
//
//   x     = A W_x^T + 1 b_x^T + P                  A: horizon x dof, the row as tokens; x: horizon x C
//   P[k]  = emb_C(k)                               fixed (not learned) sinusoidal position of waypoint k
//   c     = W_t2 SiLU(W_t1 emb_E(t) + b_t1) + b_t2 + W_o o          the condition, C entries
//   s     = SiLU(c)
//   block l = 0 .. depth-1 (dse/models/dit_block.hpp), with [sh1 sc1 g1 sh2 sc2 g2] = W_m s + b_m:
//     x  <- x + g1 * Attn(LN(x) (1 + sc1) + sh1)
//     x  <- x + g2 * Mlp(LN(x) (1 + sc2) + sh2)
//   [sh sc] = W_f s + b_f
//   eps   = (LN(x) (1 + sc) + sh) W_out^T + 1 b_out^T                horizon x dof, the row of eps
//
// The modulations are per sample and broadcast over its tokens (* is element-wise per token).
// emb_n is the sinusoidal embedding of dse/models/layers/time_embedding.hpp (sine half first; DiT puts
// cosines first, which only permutes W_t1's columns). LN is layer normalisation without affine
// parameters, eps 1e-6 (dse/models/layers/layer_norm.hpp). Attn(u) = MHA(u W_qkv^T + b_qkv) W_proj^T + b_proj
// with `heads` heads of C / heads columns over the horizon (dse/models/layers/multi_head_attention.hpp).
// Mlp(u) = GELU(u W_1^T + b_1) W_2^T + b_2 with mlp_ratio * C hidden units and the tanh GELU
// (dse/models/layers/gelu.hpp). SiLU is that of dse/models/layers/silu.hpp; the adaLN modulations are
// dse/models/layers/adaptive_layer_norm.hpp.
//
// Parameters live in ONE contiguous vector (dse/models/layers/linear_layout.hpp): every weight as
// out x in row-major (PyTorch's nn.Linear.weight) followed by its bias, in this order:
//   x_embedder      W_x (C x dof), b_x
//   t_embedder      W_t1 (C x E), b_t1, W_t2 (C x C), b_t2
//   o_embedder      W_o (C x obs), no bias (b_t2 is already a constant of c)
//   blocks[l]       W_qkv (3C x C), b_qkv, W_proj (C x C), b_proj, W_1 (RC x C), b_1,
//                   W_2 (C x RC), b_2, W_m (6C x C), b_m
//   final_layer     W_out (dof x C), b_out, W_f (2C x C), b_f
// the registration order of DiT's modules, which benchmarks/compare/torch_dit_reference.py
// follows: its state_dict flattened in order is this vector.
//
// Initialisation (DiT's): adaLN modulations (W_m, b_m, W_f, b_f) and the output layer (W_out,
// b_out) zero, so a fresh model predicts exactly 0 and every block starts as the identity; W_t1,
// W_t2, W_o normal with standard deviation 0.02; every other weight Xavier-uniform; other biases 0.
//
// A batch of B samples is evaluated as dense matrix products over all of its B * horizon tokens
// (token embedding, qkv, projection, MLP, output: (tokens x in)(in x out)), attention as
// (horizon x C / heads) products per sample and head. In predictNoise / noiseVjp the time
// embedding MLP, common to all rows, runs once per call, and samples are split into
// ceil(B / max(1, kTokensPerChunk / horizon)) near-equal chunks (dse/row_chunks.hpp) run on
// dse::currentThreadPool(): results are bit-identical for any number of threads.
//
// Models dse::ScoreModel, dse::DifferentiableScoreModel and dse::TrainableModel. The model is
// immutable during evaluation; every method taking a Workspace is const and may be called from
// several threads at once with distinct workspaces. A workspace grows to the largest batch seen
// and is reused afterwards: dse allocates nothing per call (Eigen's matrix product may still take a
// packing buffer from the heap for large operands, as it does for every dynamic-size product).
// A workspace with gradients keeps every block's activations (dse/models/dit_workspace.hpp).

#include <algorithm>
#include <span>
#include <string_view>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "dse/assert.hpp"
#include "dse/batch.hpp"
#include "dse/diffusion/score_model.hpp"
#include "dse/diffusion/score_model_arguments.hpp"
#include "dse/error.hpp"
#include "dse/models/denoiser_base.hpp"
#include "dse/models/dit_architecture.hpp"
#include "dse/models/dit_block.hpp"
#include "dse/models/dit_workspace.hpp"
#include "dse/models/layers/adaptive_layer_norm.hpp"
#include "dse/models/layers/layer_norm.hpp"
#include "dse/models/layers/linear_layout.hpp"
#include "dse/models/layers/silu.hpp"
#include "dse/models/layers/time_embedding.hpp"
#include "dse/models/layers/time_mlp.hpp"
#include "dse/rng.hpp"
#include "dse/row_chunks.hpp"
#include "dse/training/trainable_model.hpp"

namespace dse {

template <class Scalar>
class DitDenoiser : public DenoiserBase<DitDenoiser, DitArchitecture, Scalar> {
  using Base = DenoiserBase<DitDenoiser, DitArchitecture, Scalar>;

 public:
  using Workspace = DitWorkspace<Scalar>;
  using TrainingWorkspace = Workspace;
  using Base::actionDim, Base::observationDim;

  static constexpr std::string_view kName = "DitDenoiser";
  static constexpr Index kTokensPerChunk = 256;

  // A model with every parameter zero. InvalidArgument for an invalid architecture.
  explicit DitDenoiser(const DitArchitecture& architecture)
      : Base(architecture), adaln_{architecture.horizon, architecture.hidden} {
    const Index c = architecture_.hidden, r = architecture_.mlpWidth();
    LinearLayout layout;
    token_ = layout.linear(architecture_.dof, c);
    time1_ = layout.linear(architecture_.time_embedding, c);
    time2_ = layout.linear(c, c);
    observation_ = layout.linear(architecture_.observation_dim, c, false);
    for (Index l = 0; l < architecture_.depth; ++l) blocks_.push_back(DitBlock<Scalar>::layOut(layout, c, r));
    output_ = layout.linear(c, architecture_.dof);
    final_modulation_ = layout.linear(c, 2 * c);
    DSE_ASSERT(layout.size() == params_.size());
    position_.resize(architecture_.horizon, c);
    for (Index k = 0; k < architecture_.horizon; ++k) sinusoidalTimeEmbedding(static_cast<double>(k), position_.row(k));
  }

  // DiT's initialisation (see the header comment), drawn through `rng` in parameter order.
  DitDenoiser(const DitArchitecture& architecture, Rng& rng) : DitDenoiser(architecture) {
    initXavierUniform(params_, token_, rng);
    for (const LinearLayer* l : {&time1_, &time2_, &observation_}) initNormal(params_, *l, 0.02, rng);
    for (const DitBlock<Scalar>& b : blocks_) b.initialize(params_, rng);
  }

  [[nodiscard]] Index horizon() const { return architecture_.horizon; }
  [[nodiscard]] Index dof() const { return architecture_.dof; }

  // eps(i, :) = eps_theta(a_t(i, :), t, obs(i, :)) with t >= 0. a_t, eps: B x actionDim; obs:
  // B x observationDim (or 0 x 0 when observationDim is 0); eps must not alias a_t or obs.
  // DimensionMismatch on wrong sizes, InvalidArgument for t < 0.
  void predictNoise(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, BatchRef<Scalar> eps,
                    Workspace& ws) const {
    detail::checkNoiseCall("DitDenoiser::predictNoise", actionDim(), observationDim(), t, 0, a_t, obs, eps);
    this->forEachForwardChunk(a_t, t, obs, false, ws, [&](Index s0, Index n) { fromTokens(ws.output, s0, n, eps); });
  }

  // grad(i, :) = cotangent(i, :) * d eps(i, :) / d a_t(i, :) by exact reverse mode (hand-written
  // backpropagation). cotangent, grad: B x actionDim; other arguments and errors as predictNoise;
  // grad must not alias the inputs.
  void noiseVjp(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, ConstBatchRef<Scalar> cotangent,
                BatchRef<Scalar> grad, Workspace& ws) const {
    detail::checkVjpCall("DitDenoiser::noiseVjp", actionDim(), observationDim(), t, 0, a_t, obs, cotangent, grad);
    this->forEachForwardChunk(a_t, t, obs, true, ws, [&](Index s0, Index n) {
      toTokens(cotangent, s0, n, ws.d_output);
      backward(s0, n, nullptr, ws);
      const auto rows = tokenRows(s0, n);
      ws.d_tokens.middleRows(rows.first, rows.second).noalias() =
          ws.d_stream.middleRows(rows.first, rows.second) * weight(token_);
      fromTokens(ws.d_tokens, s0, n, grad);
    });
  }

  // As predictNoise with a step per row (t.size() == B, each >= 0). Keeps copies of the inputs and
  // every activation in ws for trainingBackward. Runs on the calling thread (a trainer
  // parallelises over minibatch chunks).
  void trainingForward(ConstBatchRef<Scalar> a_t, std::span<const int> t, ConstBatchRef<Scalar> obs,
                       BatchRef<Scalar> eps, Workspace& ws) const {
    this->checkTrainingForward("DitDenoiser::trainingForward", a_t, t, obs, eps);
    const Index samples = a_t.rows();
    ws.training_rows = -1;
    prepare(ws, samples, samples, true);
    auto emb = ws.embedding.topRows(samples);
    for (Index i = 0; i < samples; ++i)
      sinusoidalTimeEmbedding(static_cast<double>(t[static_cast<std::size_t>(i)]), emb.row(i));
    auto cond = ws.condition.topRows(samples);
    timeMlpForward<Scalar>(params_.data(), time1_, time2_, emb, ws.time_pre.topRows(samples),
                           ws.time_hidden.topRows(samples), cond, kSilu);
    if (observationDim() > 0) {
      ws.observations.topRows(samples) = obs;
      cond.noalias() += ws.observations.topRows(samples) * weight(observation_).transpose();
    }
    silu<Scalar>(cond, ws.silu_condition.topRows(samples));
    toTokens(a_t, 0, samples, ws.tokens);
    forward(0, samples, true, ws);
    fromTokens(ws.output, 0, samples, eps);
    ws.training_rows = samples;
  }

  // grad += d L / d theta for d_eps = d L / d eps of the last trainingForward on ws (same rows).
  // grad has numParameters() entries. DimensionMismatch on wrong sizes, InvalidArgument if ws holds
  // no training forward.
  void trainingBackward(ConstBatchRef<Scalar> d_eps, Eigen::Ref<Vector<Scalar>> grad, Workspace& ws) const {
    const Index samples = this->checkTrainingBackward("DitDenoiser::trainingBackward", d_eps, grad, ws);
    if (samples == 0) return;
    Scalar* g = grad.data();
    toTokens(d_eps, 0, samples, ws.d_output);
    backward(0, samples, g, ws);
    const Index tokens = samples * horizon();
    const auto dx = ws.d_stream.topRows(tokens);
    gradWeight(g, token_).noalias() += dx.transpose() * ws.tokens.topRows(tokens);
    gradBias(g, token_) += dx.colwise().sum();
    // s = SiLU(c), c = W_t2 SiLU(pre) + b_t2 + W_o o, pre = W_t1 emb + b_t1.
    auto dc = ws.d_condition.topRows(samples);
    siluBackward<Scalar>(ws.condition.topRows(samples), dc);
    if (observationDim() > 0)
      gradWeight(g, observation_).noalias() += dc.transpose() * ws.observations.topRows(samples);
    timeMlpBackward<Scalar>(params_.data(), time1_, time2_, ws.embedding.topRows(samples), ws.time_pre.topRows(samples),
                            ws.time_hidden.topRows(samples), dc, ws.d_time_hidden.topRows(samples), g, kSiluBackward);
  }

 private:
  using Base::architecture_, Base::params_, Base::weight, Base::bias, Base::gradWeight, Base::gradBias, Base::grow;
  friend Base;
  static constexpr auto kSilu = [](ConstBatchRef<Scalar> z, BatchRef<Scalar> out) { silu<Scalar>(z, out); };
  static constexpr auto kSiluBackward = [](ConstBatchRef<Scalar> z, BatchRef<Scalar> d) { siluBackward<Scalar>(z, d); };

  std::pair<Index, Index> tokenRows(Index s0, Index n) const { return {s0 * horizon(), n * horizon()}; }

  // Sizes ws for `samples` samples, `condition_rows` rows of time embedding, and with `gradients`
  // every block's activations and the reverse-mode buffers.
  void prepare(Workspace& ws, Index samples, Index condition_rows, bool gradients) const {
    const Index tokens = samples * horizon(), c = architecture_.hidden, r = architecture_.mlpWidth();
    const Index h = horizon(), heads = architecture_.heads, d = dof();
    ws.blocks.resize(gradients ? static_cast<std::size_t>(architecture_.depth)
                               : std::max<std::size_t>(ws.blocks.size(), 1));
    const std::size_t used = gradients ? ws.blocks.size() : 1;
    for (std::size_t l = 0; l < used; ++l) {
      auto& b = ws.blocks[l];
      for (Batch<Scalar>* m : {&b.normed_attention, &b.attention, &b.projected, &b.normed_mlp, &b.mlp})
        grow(*m, tokens, c);
      for (Vector<Scalar>* v : {&b.rstd_attention, &b.rstd_mlp}) grow(*v, tokens);
      grow(b.modulation, samples, 6 * c);
      grow(b.qkv, tokens, 3 * c);
      grow(b.probabilities, tokens * heads, h);
      grow(b.expanded, tokens, r);
    }
    for (Batch<Scalar>* m : {&ws.stream, &ws.modulated, &ws.normed_final}) grow(*m, tokens, c);
    for (Batch<Scalar>* m : {&ws.tokens, &ws.output}) grow(*m, tokens, d);
    for (Batch<Scalar>* m : {&ws.time_pre, &ws.time_hidden}) grow(*m, condition_rows, c);
    for (Batch<Scalar>* m : {&ws.condition, &ws.silu_condition}) grow(*m, samples, c);
    grow(ws.activated, tokens, r);
    grow(ws.final_modulation, samples, 2 * c);
    grow(ws.rstd_final, tokens);
    grow(ws.embedding, condition_rows, architecture_.time_embedding);
    grow(ws.time_condition, 1, c);
    grow(ws.observations, samples, observationDim());
    if (gradients) {
      for (Batch<Scalar>* m : {&ws.d_stream, &ws.d_modulated, &ws.d_attention}) grow(*m, tokens, c);
      for (Batch<Scalar>* m : {&ws.d_output, &ws.d_tokens}) grow(*m, tokens, d);
      for (Batch<Scalar>* m : {&ws.d_condition, &ws.d_time_hidden}) grow(*m, samples, c);
      grow(ws.d_qkv, tokens, 3 * c);
      grow(ws.d_expanded, tokens, r);
      grow(ws.d_scores, tokens, h);
      grow(ws.d_modulation, samples, 6 * c);
    }
    ws.position = position_;
    ws.position.rowwise() += bias(token_);
  }

  // The hooks of DenoiserBase::forEachForwardChunk: chunks of max(1, kTokensPerChunk / horizon)
  // samples, each a_t's tokens through the forward pass (keeping every block's activations with
  // `gradients`).
  Index samplesPerChunk() const { return std::max<Index>(1, kTokensPerChunk / horizon()); }
  void forwardChunk(const ConstBatchRef<Scalar>& a_t, Index s0, Index n, bool gradients, Workspace& ws) const {
    toTokens(a_t, s0, n, ws.tokens);
    forward(s0, n, gradients, ws);
  }

  // c = MLP(emb(t)) + W_o o and s = SiLU(c) for every row, the time MLP evaluated once.
  void sharedCondition(int t, const ConstBatchRef<Scalar>& obs, Index samples, Workspace& ws) const {
    sinusoidalTimeEmbedding(static_cast<double>(t), ws.embedding.row(0));
    timeMlpForward<Scalar>(params_.data(), time1_, time2_, ws.embedding.topRows(1), ws.time_pre.topRows(1),
                           ws.time_hidden.topRows(1), ws.time_condition, kSilu);
    const auto shared = ws.time_condition.row(0);
    auto cond = ws.condition.topRows(samples);
    if (observationDim() > 0) {
      cond.noalias() = obs * weight(observation_).transpose();
      cond.rowwise() += shared;
    } else {
      cond.rowwise() = shared;
    }
    silu<Scalar>(cond, ws.silu_condition.topRows(samples));
  }

  // Rows s0 .. s0+n of `rows` (B x horizon*dof) as their tokens, rows s0*horizon .. of `tokens`.
  void toTokens(const ConstBatchRef<Scalar>& rows, Index s0, Index n, Batch<Scalar>& tokens) const {
    const Index width = actionDim();
    for (Index i = s0; i < s0 + n; ++i)
      Eigen::Map<Eigen::Matrix<Scalar, 1, Dynamic>>(tokens.data() + i * width, width) = rows.row(i);
  }

  // The inverse of toTokens: the tokens of samples s0 .. s0+n back into rows of `rows`.
  void fromTokens(const Batch<Scalar>& tokens, Index s0, Index n, BatchRef<Scalar>& rows) const {
    const Index width = actionDim();
    for (Index i = s0; i < s0 + n; ++i)
      rows.row(i) = Eigen::Map<const Eigen::Matrix<Scalar, 1, Dynamic>>(tokens.data() + i * width, width);
  }

  // The forward pass of samples s0 .. s0+n, whose tokens and s are in ws; leaves eps tokens in
  // ws.output. With `keep` every block's activations stay in ws.blocks[l] for backward.
  void forward(Index s0, Index n, bool keep, Workspace& ws) const {
    const auto [t0, nt] = tokenRows(s0, n);
    const Index h = horizon();
    auto x = ws.stream.middleRows(t0, nt);
    x.noalias() = ws.tokens.middleRows(t0, nt) * weight(token_).transpose();
    for (Index b = s0; b < s0 + n; ++b) ws.stream.middleRows(b * h, h) += ws.position;
    const auto s = ws.silu_condition.middleRows(s0, n);
    for (std::size_t l = 0; l < blocks_.size(); ++l)
      blocks_[l].forward(params_.data(), adaln_, architecture_.heads, s0, n, ws, keep ? l : 0);
    auto mod = ws.final_modulation.middleRows(s0, n);
    mod.noalias() = s * weight(final_modulation_).transpose();
    mod.rowwise() += bias(final_modulation_);
    layerNorm<Scalar>(x, ws.normed_final.middleRows(t0, nt), ws.rstd_final.segment(t0, nt));
    adaln_.modulate(ws.normed_final, ws.final_modulation, 0, s0, n, ws.modulated);
    auto out = ws.output.middleRows(t0, nt);
    out.noalias() = ws.modulated.middleRows(t0, nt) * weight(output_).transpose();
    out.rowwise() += bias(output_);
  }

  // Reverse mode of forward(s0, n, keep = true) for the eps tokens' gradient in ws.d_output: leaves
  // dL/dx_0 in ws.d_stream and, with `grad`, adds the gradients of every block and the final layer
  // to grad and dL/ds to ws.d_condition.
  void backward(Index s0, Index n, Scalar* grad, Workspace& ws) const {
    const auto [t0, nt] = tokenRows(s0, n);
    const Index c = architecture_.hidden;
    const bool g = grad != nullptr;
    const auto s = ws.silu_condition.middleRows(s0, n);
    const auto d_out = ws.d_output.middleRows(t0, nt);
    auto du = ws.d_modulated.middleRows(t0, nt);
    auto dx = ws.d_stream.middleRows(t0, nt);
    auto d_mod = ws.d_modulation.middleRows(s0, n);
    auto d_s = ws.d_condition.middleRows(s0, n);
    // Final layer.
    if (g) {
      adaln_.modulate(ws.normed_final, ws.final_modulation, 0, s0, n, ws.modulated);
      gradWeight(grad, output_).noalias() += d_out.transpose() * ws.modulated.middleRows(t0, nt);
      gradBias(grad, output_) += d_out.colwise().sum();
    }
    du.noalias() = d_out * weight(output_);
    adaln_.modulateBackward(ws.normed_final, ws.final_modulation, 0, s0, n, g, ws.d_modulation, 0, ws.d_modulated);
    if (g) {
      const auto dm = d_mod.leftCols(2 * c);
      gradWeight(grad, final_modulation_).noalias() += dm.transpose() * s;
      gradBias(grad, final_modulation_) += dm.colwise().sum();
      d_s.noalias() = dm * weight(final_modulation_);
    }
    dx.setZero();
    layerNormBackward<Scalar>(ws.normed_final.middleRows(t0, nt), ws.rstd_final.segment(t0, nt), du, dx);
    for (std::size_t l = blocks_.size(); l-- > 0;)
      blocks_[l].backward(params_.data(), adaln_, architecture_.heads, s0, n, grad, ws, l);
  }

  AdaLnModulation adaln_;
  LinearLayer token_, time1_, time2_, observation_, output_, final_modulation_;
  std::vector<DitBlock<Scalar>> blocks_;
  Batch<Scalar> position_;  // horizon x C: emb_C(k), k = 0 .. horizon-1
};

static_assert(DifferentiableScoreModel<DitDenoiser<float>>);
static_assert(DifferentiableScoreModel<DitDenoiser<double>>);
static_assert(TrainableModel<DitDenoiser<float>>);
static_assert(TrainableModel<DitDenoiser<double>>);

}  // namespace dse
