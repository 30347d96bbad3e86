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
//   block l = 0 .. depth-1, with [sh1 sc1 g1 sh2 sc2 g2] = W_m s + b_m  (6 C entries):
//     x  <- x + g1 * Attn(LN(x) (1 + sc1) + sh1)
//     x  <- x + g2 * Mlp(LN(x) (1 + sc2) + sh2)
//   [sh sc] = W_f s + b_f
//   eps   = (LN(x) (1 + sc) + sh) W_out^T + 1 b_out^T                horizon x dof, the row of eps
//
// The modulations are per sample and broadcast over its tokens (* is element-wise per token).
// emb_n is the sinusoidal embedding of dse/models/time_embedding.hpp (sine half first; DiT puts
// cosines first, which only permutes W_t1's columns). LN is layer normalisation without affine
// parameters, eps 1e-6 (dse/models/layer_norm.hpp). Attn(u) = MHA(u W_qkv^T + b_qkv) W_proj^T + b_proj
// with `heads` heads of C / heads columns over the horizon (dse/models/multi_head_attention.hpp).
// Mlp(u) = GELU(u W_1^T + b_1) W_2^T + b_2 with mlp_ratio * C hidden units and the tanh GELU
// (dse/models/gelu.hpp). SiLU(z) = z sigmoid(z).
//
// Parameters live in ONE contiguous vector (for the optimiser and the file): every weight as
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
// embedding MLP, common to all rows, runs once per call, and samples are split into chunks of
// max(1, kTokensPerChunk / horizon) samples, bounds that depend only on B, run on
// dse::currentThreadPool(): results are bit-identical for any number of threads.
//
// Models dse::ScoreModel, dse::DifferentiableScoreModel and dse::TrainableModel. The model is
// immutable during evaluation; every method taking a Workspace is const and may be called from
// several threads at once with distinct workspaces. A workspace grows to the largest batch seen
// and is reused afterwards: dse allocates nothing per call (Eigen's matrix product may still take a
// packing buffer from the heap for large operands, as it does for every dynamic-size product).
// A workspace with gradients keeps every block's activations, (8 + mlp_ratio) C + heads horizon
// scalars per token and block (54 MB in float for 64 samples at the default size and horizon 32).

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <ostream>
#include <span>
#include <string_view>
#include <type_traits>
#include <vector>

#include <Eigen/Core>

#include "dse/assert.hpp"
#include "dse/batch.hpp"
#include "dse/diffusion/score_model.hpp"
#include "dse/diffusion/score_model_arguments.hpp"
#include "dse/error.hpp"
#include "dse/models/gelu.hpp"
#include "dse/models/layer_norm.hpp"
#include "dse/models/multi_head_attention.hpp"
#include "dse/models/time_embedding.hpp"
#include "dse/rng.hpp"
#include "dse/thread_pool.hpp"
#include "dse/training/trainable_model.hpp"

namespace dse {

// The hyper-parameters of a DitDenoiser. The defaults (hidden 128, depth 4, 4 heads, MLP ratio 4,
// about 1.25 M parameters at horizon 32 x dof 7) train on two cores in minutes; the data sizes
// have no default.
struct DitArchitecture {
  Index horizon = 0;           // tokens per sample: the trajectory's waypoints
  Index dof = 0;               // entries per token: the robot's joints
  Index observation_dim = 0;   // columns of an observation batch; 0 for an unconditional model
  Index hidden = 128;          // C, the width of a token, even
  Index depth = 4;             // transformer blocks
  Index heads = 4;             // attention heads; divides hidden
  Index mlp_ratio = 4;         // the blocks' MLPs have mlp_ratio * hidden hidden units
  Index time_embedding = 64;   // E, the size of the sinusoidal step embedding, even

  // Bounds that keep every size product inside 64 bits.
  static constexpr Index kMaxSize = Index{1} << 20;
  static constexpr Index kMaxDepth = 1024;
  static constexpr Index kMaxMlpRatio = 64;
  // Field names, in the order of hyperParameters(), for messages and the policy file.
  static constexpr std::array<std::string_view, 8> kFieldNames{
      "horizon", "dof", "observation_dim", "hidden", "depth", "heads", "mlp_ratio", "time_embedding"};

  [[nodiscard]] Index actionDim() const { return horizon * dof; }
  [[nodiscard]] Index headDim() const { return hidden / heads; }
  [[nodiscard]] Index mlpWidth() const { return mlp_ratio * hidden; }

  // Throws InvalidArgument naming the first field outside its domain: horizon, dof in
  // [1, kMaxSize], observation_dim in [0, kMaxSize], hidden even in [2, kMaxSize], depth in
  // [1, kMaxDepth], heads in [1, hidden] dividing hidden, mlp_ratio in [1, kMaxMlpRatio],
  // time_embedding even in [2, kMaxSize].
  void validate() const {
    const auto check = [](std::string_view name, Index value, Index lo, Index hi) {
      if (value < lo || value > hi)
        throw InvalidArgument(detail::message("DitArchitecture: ", name, " = ", value, " is outside [", lo, ", ",
                                              hi, "]"));
    };
    const auto even = [](std::string_view name, Index value) {
      if (value % 2 != 0)
        throw InvalidArgument(detail::message("DitArchitecture: ", name, " = ", value, " is not even"));
    };
    check("horizon", horizon, 1, kMaxSize);
    check("dof", dof, 1, kMaxSize);
    check("observation_dim", observation_dim, 0, kMaxSize);
    check("hidden", hidden, 2, kMaxSize);
    even("hidden", hidden);
    check("depth", depth, 1, kMaxDepth);
    check("heads", heads, 1, hidden);
    if (hidden % heads != 0)
      throw InvalidArgument(detail::message("DitArchitecture: heads = ", heads, " does not divide hidden = ", hidden));
    check("mlp_ratio", mlp_ratio, 1, kMaxMlpRatio);
    check("time_embedding", time_embedding, 2, kMaxSize);
    even("time_embedding", time_embedding);
  }

  // P = C (dof + 1) + C (E + 1) + C (C + 1) + C obs
  //   + depth (3C (C + 1) + C (C + 1) + RC (C + 1) + C (RC + 1) + 6C (C + 1))
  //   + dof (C + 1) + 2C (C + 1).  Validates first.
  [[nodiscard]] Index numParameters() const {
    validate();
    const Index c = hidden, r = mlpWidth();
    const Index block = 3 * c * (c + 1) + c * (c + 1) + r * (c + 1) + c * (r + 1) + 6 * c * (c + 1);
    return c * (dof + 1) + c * (time_embedding + 1) + c * (c + 1) + c * observation_dim + depth * block +
           dof * (c + 1) + 2 * c * (c + 1);
  }

  [[nodiscard]] std::vector<std::int64_t> hyperParameters() const {
    return {horizon, dof, observation_dim, hidden, depth, heads, mlp_ratio, time_embedding};
  }

  // The inverse of hyperParameters(); InvalidArgument for a wrong count or an invalid value.
  static DitArchitecture fromHyperParameters(std::span<const std::int64_t> values) {
    if (values.size() != kFieldNames.size())
      throw InvalidArgument(detail::message("DitArchitecture: expected ", kFieldNames.size(),
                                            " hyper-parameters, got ", values.size()));
    DitArchitecture a{values[0], values[1], values[2], values[3], values[4], values[5], values[6], values[7]};
    a.validate();
    return a;
  }

  friend bool operator==(const DitArchitecture&, const DitArchitecture&) = default;

  friend std::ostream& operator<<(std::ostream& os, const DitArchitecture& a) {
    return os << "dit(horizon " << a.horizon << ", dof " << a.dof << ", observation_dim " << a.observation_dim
              << ", hidden " << a.hidden << ", depth " << a.depth << ", heads " << a.heads << ", mlp_ratio "
              << a.mlp_ratio << ", time_embedding " << a.time_embedding << ")";
  }
};

template <class ScalarT>
class DitDenoiser {
  static_assert(std::is_floating_point_v<ScalarT>, "DitDenoiser: Scalar must be float or double");

 public:
  using Scalar = ScalarT;
  using Architecture = DitArchitecture;

  // The architecture tag of the policy file (dse/io/policy_file.hpp).
  static constexpr std::string_view kArchitectureTag = "dit";
  static constexpr Index kTokensPerChunk = 256;

  // Scratch of one evaluation, owned by the caller (Pinocchio's Data). Contents are unspecified
  // between calls, except that trainingBackward reads what the last trainingForward left.
  struct Workspace {
    // The activations of one block that its reverse mode reads. Without gradients every block
    // uses the first.
    struct Block {
      Batch<Scalar> modulation;      // samples x 6C: sh1 sc1 g1 sh2 sc2 g2
      Batch<Scalar> normed_attention;  // tokens x C: LN(x) before the attention
      Vector<Scalar> rstd_attention;   // tokens
      Batch<Scalar> qkv;             // tokens x 3C
      Batch<Scalar> probabilities;   // (samples heads horizon) x horizon: P per sample and head
      Batch<Scalar> attention;       // tokens x C: the heads' outputs side by side
      Batch<Scalar> projected;       // tokens x C: Attn(.)
      Batch<Scalar> normed_mlp;      // tokens x C: LN(x) before the MLP
      Vector<Scalar> rstd_mlp;       // tokens
      Batch<Scalar> expanded;        // tokens x RC: W_1 u + b_1, before GELU
      Batch<Scalar> mlp;             // tokens x C: Mlp(.)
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
    Vector<Scalar> time_condition;   // C: W_t2 SiLU(time_pre) + b_t2 of predictNoise / noiseVjp
    Batch<Scalar> condition;         // samples x C: c
    Batch<Scalar> silu_condition;    // samples x C: s
    Batch<Scalar> observations;      // samples x obs: trainingForward's copy of its input
    // Reverse mode.
    Batch<Scalar> d_output;          // tokens x dof
    Batch<Scalar> d_stream;          // tokens x C
    Batch<Scalar> d_modulated;       // tokens x C
    Batch<Scalar> d_attention;       // tokens x C
    Batch<Scalar> d_qkv;             // tokens x 3C
    Batch<Scalar> d_expanded;        // tokens x RC
    Batch<Scalar> d_scores;          // tokens x horizon: one horizon x horizon scratch per sample
    Batch<Scalar> d_modulation;      // samples x 6C (2C for the final layer)
    Batch<Scalar> d_condition;       // samples x C: dL/ds, then dL/dc
    Batch<Scalar> d_time_hidden;     // samples x C
    Batch<Scalar> d_tokens;          // tokens x dof
    Index training_rows = -1;        // samples of the last trainingForward, -1 if none
  };
  using TrainingWorkspace = Workspace;

  // A model with every parameter zero. InvalidArgument for an invalid architecture.
  explicit DitDenoiser(const DitArchitecture& architecture)
      : architecture_(architecture), params_(Vector<Scalar>::Zero(architecture.numParameters())) {
    const Index c = architecture_.hidden, r = architecture_.mlpWidth();
    Index offset = 0;
    const auto linear = [&](Index in, Index out, bool bias) {
      const Linear l{in, out, offset, bias ? offset + out * in : -1};
      offset += out * in + (bias ? out : 0);
      return l;
    };
    token_ = linear(architecture_.dof, c, true);
    time1_ = linear(architecture_.time_embedding, c, true);
    time2_ = linear(c, c, true);
    observation_ = linear(architecture_.observation_dim, c, false);
    blocks_.resize(static_cast<std::size_t>(architecture_.depth));
    for (BlockLayers& b : blocks_) {
      b.qkv = linear(c, 3 * c, true);
      b.proj = linear(c, c, true);
      b.fc1 = linear(c, r, true);
      b.fc2 = linear(r, c, true);
      b.modulation = linear(c, 6 * c, true);
    }
    output_ = linear(c, architecture_.dof, true);
    final_modulation_ = linear(c, 2 * c, true);
    DSE_ASSERT(offset == params_.size());
    position_.resize(architecture_.horizon, c);
    for (Index k = 0; k < architecture_.horizon; ++k) sinusoidalTimeEmbedding(static_cast<double>(k), position_.row(k));
  }

  // DiT's initialisation (see the header comment), drawn through `rng` in parameter order.
  DitDenoiser(const DitArchitecture& architecture, Rng& rng) : DitDenoiser(architecture) {
    const auto xavier = [&](const Linear& l) {
      const double bound = std::sqrt(6.0 / static_cast<double>(l.in + l.out));
      for (Index i = 0; i < l.out * l.in; ++i) params_[l.weight + i] = static_cast<Scalar>(rng.uniform(-bound, bound));
    };
    const auto normal = [&](const Linear& l) {
      for (Index i = 0; i < l.out * l.in; ++i) params_[l.weight + i] = static_cast<Scalar>(0.02 * rng.normal());
    };
    xavier(token_);
    normal(time1_);
    normal(time2_);
    normal(observation_);
    for (const BlockLayers& b : blocks_) {
      xavier(b.qkv);
      xavier(b.proj);
      xavier(b.fc1);
      xavier(b.fc2);
    }
  }

  [[nodiscard]] const DitArchitecture& architecture() const { return architecture_; }
  [[nodiscard]] Index actionDim() const { return architecture_.actionDim(); }
  [[nodiscard]] Index observationDim() const { return architecture_.observation_dim; }
  [[nodiscard]] Index horizon() const { return architecture_.horizon; }
  [[nodiscard]] Index dof() const { return architecture_.dof; }
  [[nodiscard]] Index numParameters() const { return params_.size(); }
  [[nodiscard]] const Vector<Scalar>& parameters() const { return params_; }

  // Throws DimensionMismatch unless p has numParameters() entries, InvalidArgument if one is not
  // finite (the model is then unchanged).
  void setParameters(const Eigen::Ref<const Vector<Scalar>>& p) {
    if (p.size() != params_.size())
      throw DimensionMismatch(detail::message("DitDenoiser::setParameters: got ", p.size(),
                                              " parameters, expected ", params_.size()));
    if (!p.allFinite())
      for (Index i = 0; i < p.size(); ++i)
        if (!std::isfinite(p[i]))
          throw InvalidArgument(
              detail::message("DitDenoiser::setParameters: parameter ", i, " = ", p[i], " is not finite"));
    params_ = p;
  }

  // eps(i, :) = eps_theta(a_t(i, :), t, obs(i, :)) with t >= 0. a_t, eps: B x actionDim; obs:
  // B x observationDim (or 0 x 0 when observationDim is 0); eps must not alias a_t or obs.
  // DimensionMismatch on wrong sizes, InvalidArgument for t < 0.
  void predictNoise(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, BatchRef<Scalar> eps,
                    Workspace& ws) const {
    detail::checkNoiseCall("DitDenoiser::predictNoise", actionDim(), observationDim(), t, 0, a_t, obs, eps);
    const Index samples = a_t.rows();
    if (samples == 0) return;
    prepare(ws, samples, 1, false);
    sharedCondition(t, obs, samples, ws);
    forEachChunk(samples, [&](Index s0, Index n) {
      toTokens(a_t, s0, n, ws.tokens);
      forward(s0, n, false, ws);
      fromTokens(ws.output, s0, n, eps);
    });
  }

  // grad(i, :) = cotangent(i, :) * d eps(i, :) / d a_t(i, :) by exact reverse mode (hand-written
  // backpropagation). cotangent, grad: B x actionDim; other arguments and errors as predictNoise;
  // grad must not alias the inputs.
  void noiseVjp(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, ConstBatchRef<Scalar> cotangent,
                BatchRef<Scalar> grad, Workspace& ws) const {
    detail::checkVjpCall("DitDenoiser::noiseVjp", actionDim(), observationDim(), t, 0, a_t, obs, cotangent, grad);
    const Index samples = a_t.rows();
    if (samples == 0) return;
    prepare(ws, samples, 1, true);
    sharedCondition(t, obs, samples, ws);
    forEachChunk(samples, [&](Index s0, Index n) {
      toTokens(a_t, s0, n, ws.tokens);
      forward(s0, n, true, ws);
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
    constexpr const char* kWho = "DitDenoiser::trainingForward";
    const Index samples = a_t.rows();
    detail::checkBatch(kWho, "a_t", samples, a_t.cols(), samples, actionDim());
    detail::checkObservations(kWho, samples, observationDim(), obs.rows(), obs.cols());
    detail::checkBatch(kWho, "eps", eps.rows(), eps.cols(), samples, actionDim());
    if (static_cast<Index>(t.size()) != samples)
      throw DimensionMismatch(detail::message(kWho, ": ", t.size(), " steps for ", samples, " rows"));
    for (std::size_t i = 0; i < t.size(); ++i)
      if (t[i] < 0) throw InvalidArgument(detail::message(kWho, ": t[", i, "] = ", t[i], " < 0"));
    ws.training_rows = -1;
    prepare(ws, samples, samples, true);
    auto emb = ws.embedding.topRows(samples);
    for (Index i = 0; i < samples; ++i) sinusoidalTimeEmbedding(static_cast<double>(t[static_cast<std::size_t>(i)]), emb.row(i));
    auto pre = ws.time_pre.topRows(samples);
    auto hid = ws.time_hidden.topRows(samples);
    pre.noalias() = emb * weight(time1_).transpose();
    pre.rowwise() += bias(time1_);
    hid.array() = pre.array() * pre.array().logistic();
    auto cond = ws.condition.topRows(samples);
    cond.noalias() = hid * weight(time2_).transpose();
    cond.rowwise() += bias(time2_);
    if (observationDim() > 0) {
      ws.observations.topRows(samples) = obs;
      cond.noalias() += ws.observations.topRows(samples) * weight(observation_).transpose();
    }
    ws.silu_condition.topRows(samples).array() = cond.array() * cond.array().logistic();
    toTokens(a_t, 0, samples, ws.tokens);
    forward(0, samples, true, ws);
    fromTokens(ws.output, 0, samples, eps);
    ws.training_rows = samples;
  }

  // grad += d L / d theta for d_eps = d L / d eps of the last trainingForward on ws (same rows).
  // grad has numParameters() entries. DimensionMismatch on wrong sizes, InvalidArgument if ws holds
  // no training forward.
  void trainingBackward(ConstBatchRef<Scalar> d_eps, Eigen::Ref<Vector<Scalar>> grad, Workspace& ws) const {
    const Index samples = ws.training_rows;
    if (samples < 0) throw InvalidArgument("DitDenoiser::trainingBackward: the workspace holds no trainingForward");
    detail::checkBatch("DitDenoiser::trainingBackward", "d_eps", d_eps.rows(), d_eps.cols(), samples, actionDim());
    if (grad.size() != numParameters())
      throw DimensionMismatch(detail::message("DitDenoiser::trainingBackward: grad has ", grad.size(),
                                              " entries, expected ", numParameters()));
    if (samples == 0) return;
    Scalar* g = grad.data();
    toTokens(d_eps, 0, samples, ws.d_output);
    backward(0, samples, g, ws);
    const Index tokens = samples * horizon();
    const auto dx = ws.d_stream.topRows(tokens);
    gradWeight(g, token_).noalias() += dx.transpose() * ws.tokens.topRows(tokens);
    gradBias(g, token_) += dx.colwise().sum().transpose();
    // s = SiLU(c), c = W_t2 SiLU(pre) + b_t2 + W_o o, pre = W_t1 emb + b_t1.
    auto dc = ws.d_condition.topRows(samples);
    siluBackward(ws.condition.topRows(samples), dc);
    gradWeight(g, time2_).noalias() += dc.transpose() * ws.time_hidden.topRows(samples);
    gradBias(g, time2_) += dc.colwise().sum().transpose();
    if (observationDim() > 0)
      gradWeight(g, observation_).noalias() += dc.transpose() * ws.observations.topRows(samples);
    auto dh = ws.d_time_hidden.topRows(samples);
    dh.noalias() = dc * weight(time2_);
    siluBackward(ws.time_pre.topRows(samples), dh);
    gradWeight(g, time1_).noalias() += dh.transpose() * ws.embedding.topRows(samples);
    gradBias(g, time1_) += dh.colwise().sum().transpose();
  }

  // The same network in another scalar type (parameters rounded once). InvalidArgument if a
  // parameter does not fit the new type.
  template <class NewScalar>
  [[nodiscard]] DitDenoiser<NewScalar> cast() const {
    DitDenoiser<NewScalar> out(architecture_);
    out.setParameters(params_.template cast<NewScalar>());
    return out;
  }

 private:
  // A linear layer's place in the parameter vector; bias < 0 when it has none.
  struct Linear {
    Index in = 0, out = 0, weight = 0, bias = -1;
  };
  struct BlockLayers {
    Linear qkv, proj, fc1, fc2, modulation;
  };
  using WeightMap = Eigen::Map<const Eigen::Matrix<Scalar, Dynamic, Dynamic, Eigen::RowMajor>>;
  using MutableWeightMap = Eigen::Map<Eigen::Matrix<Scalar, Dynamic, Dynamic, Eigen::RowMajor>>;
  using RowMap = Eigen::Map<const Eigen::Matrix<Scalar, 1, Dynamic>>;
  using MutableBiasMap = Eigen::Map<Vector<Scalar>>;

  WeightMap weight(const Linear& l) const { return WeightMap(params_.data() + l.weight, l.out, l.in); }
  RowMap bias(const Linear& l) const { return RowMap(params_.data() + l.bias, l.out); }
  static MutableWeightMap gradWeight(Scalar* grad, const Linear& l) { return MutableWeightMap(grad + l.weight, l.out, l.in); }
  static MutableBiasMap gradBias(Scalar* grad, const Linear& l) { return MutableBiasMap(grad + l.bias, l.out); }

  std::pair<Index, Index> tokenRows(Index s0, Index n) const { return {s0 * horizon(), n * horizon()}; }

  static void grow(Batch<Scalar>& m, Index rows, Index cols) {
    if (m.rows() < rows || m.cols() != cols) m.resize(std::max(rows, m.rows()), cols);
  }
  static void grow(Vector<Scalar>& v, Index size) {
    if (v.size() < size) v.resize(size);
  }

  // Sizes ws for `samples` samples, `condition_rows` rows of time embedding, and with `gradients`
  // every block's activations and the reverse-mode buffers.
  void prepare(Workspace& ws, Index samples, Index condition_rows, bool gradients) const {
    const Index tokens = samples * horizon(), c = architecture_.hidden, r = architecture_.mlpWidth();
    const Index h = horizon(), heads = architecture_.heads, d = dof();
    ws.blocks.resize(gradients ? static_cast<std::size_t>(architecture_.depth) : std::max<std::size_t>(ws.blocks.size(), 1));
    const std::size_t used = gradients ? ws.blocks.size() : 1;
    for (std::size_t l = 0; l < used; ++l) {
      auto& b = ws.blocks[l];
      grow(b.modulation, samples, 6 * c);
      grow(b.normed_attention, tokens, c);
      grow(b.rstd_attention, tokens);
      grow(b.qkv, tokens, 3 * c);
      grow(b.probabilities, tokens * heads, h);
      grow(b.attention, tokens, c);
      grow(b.projected, tokens, c);
      grow(b.normed_mlp, tokens, c);
      grow(b.rstd_mlp, tokens);
      grow(b.expanded, tokens, r);
      grow(b.mlp, tokens, c);
    }
    grow(ws.tokens, tokens, d);
    grow(ws.stream, tokens, c);
    grow(ws.modulated, tokens, c);
    grow(ws.activated, tokens, r);
    grow(ws.final_modulation, samples, 2 * c);
    grow(ws.normed_final, tokens, c);
    grow(ws.rstd_final, tokens);
    grow(ws.output, tokens, d);
    grow(ws.embedding, condition_rows, architecture_.time_embedding);
    grow(ws.time_pre, condition_rows, c);
    grow(ws.time_hidden, condition_rows, c);
    grow(ws.time_condition, c);
    grow(ws.condition, samples, c);
    grow(ws.silu_condition, samples, c);
    grow(ws.observations, samples, observationDim());
    if (gradients) {
      grow(ws.d_output, tokens, d);
      grow(ws.d_stream, tokens, c);
      grow(ws.d_modulated, tokens, c);
      grow(ws.d_attention, tokens, c);
      grow(ws.d_qkv, tokens, 3 * c);
      grow(ws.d_expanded, tokens, r);
      grow(ws.d_scores, tokens, h);
      grow(ws.d_modulation, samples, 6 * c);
      grow(ws.d_condition, samples, c);
      grow(ws.d_time_hidden, samples, c);
      grow(ws.d_tokens, tokens, d);
    }
    ws.position = position_;
    ws.position.rowwise() += bias(token_);
  }

  // Samples split into ceil(B / per-chunk) chunks of max(1, kTokensPerChunk / horizon) samples
  // (the last may be shorter): bounds depend only on B and the architecture.
  template <class Body>
  void forEachChunk(Index samples, Body&& body) const {
    const Index per_chunk = std::max<Index>(1, kTokensPerChunk / horizon());
    const Index chunks = (samples + per_chunk - 1) / per_chunk;
    if (chunks == 1) {
      body(Index{0}, samples);
      return;
    }
    currentThreadPool().parallelFor(chunks, [&](Index k, int) {
      const Index begin = k * per_chunk;
      body(begin, std::min(per_chunk, samples - begin));
    });
  }

  // c = MLP(emb(t)) + W_o o and s = SiLU(c) for every row, the time MLP evaluated once.
  void sharedCondition(int t, const ConstBatchRef<Scalar>& obs, Index samples, Workspace& ws) const {
    auto emb = ws.embedding.row(0);
    sinusoidalTimeEmbedding(static_cast<double>(t), emb);
    auto pre = ws.time_pre.row(0);
    auto hid = ws.time_hidden.row(0);
    pre.noalias() = emb * weight(time1_).transpose();
    pre += bias(time1_);
    hid.array() = pre.array() * pre.array().logistic();
    auto shared = ws.time_condition.head(architecture_.hidden).transpose();
    shared.noalias() = hid * weight(time2_).transpose();
    shared += bias(time2_);
    auto cond = ws.condition.topRows(samples);
    if (observationDim() > 0) {
      cond.noalias() = obs * weight(observation_).transpose();
      cond.rowwise() += shared;
    } else {
      cond.rowwise() = shared;
    }
    ws.silu_condition.topRows(samples).array() = cond.array() * cond.array().logistic();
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

  // out_b = normed_b (1 + mod_b[shift + C .. shift + 2C)) + mod_b[shift .. shift + C) per sample b.
  void modulate(const Batch<Scalar>& normed, const Batch<Scalar>& modulation, Index shift, Index s0, Index n,
                Batch<Scalar>& out) const {
    const Index h = horizon(), c = architecture_.hidden;
    for (Index b = s0; b < s0 + n; ++b) {
      const auto sh = modulation.row(b).segment(shift, c).array();
      const auto sc = modulation.row(b).segment(shift + c, c).array() + Scalar(1);
      out.middleRows(b * h, h).array() = (normed.middleRows(b * h, h).array().rowwise() * sc).rowwise() + sh;
    }
  }

  // x_b += gate_b * branch_b per sample b, gate_b = mod_b[gate .. gate + C).
  void addGated(const Batch<Scalar>& branch, const Batch<Scalar>& modulation, Index gate, Index s0, Index n,
                Batch<Scalar>& x) const {
    const Index h = horizon(), c = architecture_.hidden;
    for (Index b = s0; b < s0 + n; ++b)
      x.middleRows(b * h, h).array() +=
          branch.middleRows(b * h, h).array().rowwise() * modulation.row(b).segment(gate, c).array();
  }

  // The forward pass of samples s0 .. s0+n, whose tokens and s are in ws; leaves eps tokens in
  // ws.output. With `keep` every block's activations stay in ws.blocks[l] for backward.
  void forward(Index s0, Index n, bool keep, Workspace& ws) const {
    const auto [t0, nt] = tokenRows(s0, n);
    const Index h = horizon(), c = architecture_.hidden, heads = architecture_.heads;
    auto x = ws.stream.middleRows(t0, nt);
    x.noalias() = ws.tokens.middleRows(t0, nt) * weight(token_).transpose();
    for (Index b = s0; b < s0 + n; ++b) ws.stream.middleRows(b * h, h) += ws.position;
    const auto s = ws.silu_condition.middleRows(s0, n);
    for (std::size_t l = 0; l < blocks_.size(); ++l) {
      const BlockLayers& layers = blocks_[l];
      auto& a = ws.blocks[keep ? l : 0];
      auto mod = a.modulation.middleRows(s0, n);
      mod.noalias() = s * weight(layers.modulation).transpose();
      mod.rowwise() += bias(layers.modulation);
      // Attention branch.
      layerNorm<Scalar>(x, a.normed_attention.middleRows(t0, nt), a.rstd_attention.segment(t0, nt));
      modulate(a.normed_attention, a.modulation, 0, s0, n, ws.modulated);
      auto qkv = a.qkv.middleRows(t0, nt);
      qkv.noalias() = ws.modulated.middleRows(t0, nt) * weight(layers.qkv).transpose();
      qkv.rowwise() += bias(layers.qkv);
      for (Index b = s0; b < s0 + n; ++b)
        multiHeadAttention<Scalar>(a.qkv.middleRows(b * h, h), heads, a.probabilities.middleRows(b * heads * h, heads * h),
                                   a.attention.middleRows(b * h, h));
      auto projected = a.projected.middleRows(t0, nt);
      projected.noalias() = a.attention.middleRows(t0, nt) * weight(layers.proj).transpose();
      projected.rowwise() += bias(layers.proj);
      addGated(a.projected, a.modulation, 2 * c, s0, n, ws.stream);
      // MLP branch.
      layerNorm<Scalar>(x, a.normed_mlp.middleRows(t0, nt), a.rstd_mlp.segment(t0, nt));
      modulate(a.normed_mlp, a.modulation, 3 * c, s0, n, ws.modulated);
      auto expanded = a.expanded.middleRows(t0, nt);
      expanded.noalias() = ws.modulated.middleRows(t0, nt) * weight(layers.fc1).transpose();
      expanded.rowwise() += bias(layers.fc1);
      gelu<Scalar>(expanded, ws.activated.middleRows(t0, nt));
      auto mlp = a.mlp.middleRows(t0, nt);
      mlp.noalias() = ws.activated.middleRows(t0, nt) * weight(layers.fc2).transpose();
      mlp.rowwise() += bias(layers.fc2);
      addGated(a.mlp, a.modulation, 5 * c, s0, n, ws.stream);
    }
    auto mod = ws.final_modulation.middleRows(s0, n);
    mod.noalias() = s * weight(final_modulation_).transpose();
    mod.rowwise() += bias(final_modulation_);
    layerNorm<Scalar>(x, ws.normed_final.middleRows(t0, nt), ws.rstd_final.segment(t0, nt));
    modulate(ws.normed_final, ws.final_modulation, 0, s0, n, ws.modulated);
    auto out = ws.output.middleRows(t0, nt);
    out.noalias() = ws.modulated.middleRows(t0, nt) * weight(output_).transpose();
    out.rowwise() += bias(output_);
  }

  // Reverse mode of the modulation u_b = n_b (1 + sc_b) + sh_b for samples s0 .. s0+n: with `grad`
  // writes d sh_b, d sc_b into d_mod; then du <- du (1 + sc_b), the gradient of n.
  void modulateBackward(const Batch<Scalar>& normed, const Batch<Scalar>& modulation, Index shift, Index s0,
                        Index n, bool grad, Batch<Scalar>& d_mod, Index d_shift, Batch<Scalar>& du) const {
    const Index h = horizon(), c = architecture_.hidden;
    for (Index b = s0; b < s0 + n; ++b) {
      auto dub = du.middleRows(b * h, h);
      if (grad) {
        d_mod.row(b).segment(d_shift, c) = dub.colwise().sum();
        d_mod.row(b).segment(d_shift + c, c) =
            (dub.array() * normed.middleRows(b * h, h).array()).matrix().colwise().sum();
      }
      dub.array().rowwise() *= modulation.row(b).segment(shift + c, c).array() + Scalar(1);
    }
  }

  // Reverse mode of x += g_b * branch_b: with `grad` d g_b into d_mod[gate ..); d_branch = dx * g_b.
  void gatedBackward(const Batch<Scalar>& branch, const Batch<Scalar>& modulation, Index gate, Index s0, Index n,
                     bool grad, const Batch<Scalar>& dx, Batch<Scalar>& d_mod, Batch<Scalar>& d_branch) const {
    const Index h = horizon(), c = architecture_.hidden;
    for (Index b = s0; b < s0 + n; ++b) {
      const auto dxb = dx.middleRows(b * h, h);
      if (grad)
        d_mod.row(b).segment(gate, c) = (dxb.array() * branch.middleRows(b * h, h).array()).matrix().colwise().sum();
      d_branch.middleRows(b * h, h).array() = dxb.array().rowwise() * modulation.row(b).segment(gate, c).array();
    }
  }

  // Reverse mode of forward(s0, n, keep = true) for the eps tokens' gradient in ws.d_output: leaves
  // dL/dx_0 in ws.d_stream and, with `grad`, adds the gradients of every block and the final layer
  // to grad and dL/ds to ws.d_condition.
  void backward(Index s0, Index n, Scalar* grad, Workspace& ws) const {
    const auto [t0, nt] = tokenRows(s0, n);
    const Index h = horizon(), c = architecture_.hidden, heads = architecture_.heads;
    const bool g = grad != nullptr;
    const auto s = ws.silu_condition.middleRows(s0, n);
    const auto d_out = ws.d_output.middleRows(t0, nt);
    auto du = ws.d_modulated.middleRows(t0, nt);
    auto dx = ws.d_stream.middleRows(t0, nt);
    auto d_mod = ws.d_modulation.middleRows(s0, n);
    auto d_s = ws.d_condition.middleRows(s0, n);
    // Final layer.
    if (g) {
      modulate(ws.normed_final, ws.final_modulation, 0, s0, n, ws.modulated);
      gradWeight(grad, output_).noalias() += d_out.transpose() * ws.modulated.middleRows(t0, nt);
      gradBias(grad, output_) += d_out.colwise().sum().transpose();
    }
    du.noalias() = d_out * weight(output_);
    modulateBackward(ws.normed_final, ws.final_modulation, 0, s0, n, g, ws.d_modulation, 0, ws.d_modulated);
    if (g) {
      const auto dm = d_mod.leftCols(2 * c);
      gradWeight(grad, final_modulation_).noalias() += dm.transpose() * s;
      gradBias(grad, final_modulation_) += dm.colwise().sum().transpose();
      d_s.noalias() = dm * weight(final_modulation_);
    }
    dx.setZero();
    layerNormBackward<Scalar>(ws.normed_final.middleRows(t0, nt), ws.rstd_final.segment(t0, nt), du, dx);
    for (std::size_t l = blocks_.size(); l-- > 0;) {
      const BlockLayers& layers = blocks_[l];
      auto& a = ws.blocks[l];
      // MLP branch: x += g2 * (GELU(u W_1^T + b_1) W_2^T + b_2), u = LN(x) (1 + sc2) + sh2.
      gatedBackward(a.mlp, a.modulation, 5 * c, s0, n, g, ws.d_stream, ws.d_modulation, ws.d_modulated);
      auto d_expanded = ws.d_expanded.middleRows(t0, nt);
      if (g) {
        gelu<Scalar>(a.expanded.middleRows(t0, nt), ws.activated.middleRows(t0, nt));
        gradWeight(grad, layers.fc2).noalias() += du.transpose() * ws.activated.middleRows(t0, nt);
        gradBias(grad, layers.fc2) += du.colwise().sum().transpose();
      }
      d_expanded.noalias() = du * weight(layers.fc2);
      geluBackward<Scalar>(a.expanded.middleRows(t0, nt), d_expanded);
      if (g) {
        modulate(a.normed_mlp, a.modulation, 3 * c, s0, n, ws.modulated);
        gradWeight(grad, layers.fc1).noalias() += d_expanded.transpose() * ws.modulated.middleRows(t0, nt);
        gradBias(grad, layers.fc1) += d_expanded.colwise().sum().transpose();
      }
      du.noalias() = d_expanded * weight(layers.fc1);
      modulateBackward(a.normed_mlp, a.modulation, 3 * c, s0, n, g, ws.d_modulation, 3 * c, ws.d_modulated);
      layerNormBackward<Scalar>(a.normed_mlp.middleRows(t0, nt), a.rstd_mlp.segment(t0, nt), du, dx);
      // Attention branch: x += g1 * (MHA(u W_qkv^T + b_qkv) W_proj^T + b_proj), u = LN(x) (1 + sc1) + sh1.
      gatedBackward(a.projected, a.modulation, 2 * c, s0, n, g, ws.d_stream, ws.d_modulation, ws.d_modulated);
      if (g) {
        gradWeight(grad, layers.proj).noalias() += du.transpose() * a.attention.middleRows(t0, nt);
        gradBias(grad, layers.proj) += du.colwise().sum().transpose();
      }
      ws.d_attention.middleRows(t0, nt).noalias() = du * weight(layers.proj);
      for (Index b = s0; b < s0 + n; ++b)
        multiHeadAttentionBackward<Scalar>(a.qkv.middleRows(b * h, h), heads,
                                           a.probabilities.middleRows(b * heads * h, heads * h),
                                           ws.d_attention.middleRows(b * h, h), ws.d_qkv.middleRows(b * h, h),
                                           ws.d_scores.middleRows(b * h, h));
      const auto d_qkv = ws.d_qkv.middleRows(t0, nt);
      if (g) {
        modulate(a.normed_attention, a.modulation, 0, s0, n, ws.modulated);
        gradWeight(grad, layers.qkv).noalias() += d_qkv.transpose() * ws.modulated.middleRows(t0, nt);
        gradBias(grad, layers.qkv) += d_qkv.colwise().sum().transpose();
      }
      du.noalias() = d_qkv * weight(layers.qkv);
      modulateBackward(a.normed_attention, a.modulation, 0, s0, n, g, ws.d_modulation, 0, ws.d_modulated);
      layerNormBackward<Scalar>(a.normed_attention.middleRows(t0, nt), a.rstd_attention.segment(t0, nt), du, dx);
      if (g) {
        gradWeight(grad, layers.modulation).noalias() += d_mod.transpose() * s;
        gradBias(grad, layers.modulation) += d_mod.colwise().sum().transpose();
        d_s.noalias() += d_mod * weight(layers.modulation);
      }
    }
  }

  // d <- d * SiLU'(z), SiLU'(z) = sigmoid(z) (1 + z (1 - sigmoid(z))).
  template <class Z, class D>
  static void siluBackward(const Z& z, D& d) {
    const auto sig = z.array().logistic();
    d.array() *= sig * (Scalar(1) + z.array() * (Scalar(1) - sig));
  }

  DitArchitecture architecture_;
  Vector<Scalar> params_;
  Linear token_, time1_, time2_, observation_, output_, final_modulation_;
  std::vector<BlockLayers> blocks_;
  Batch<Scalar> position_;  // horizon x C: emb_C(k), k = 0 .. horizon-1
};

static_assert(DifferentiableScoreModel<DitDenoiser<float>>);
static_assert(DifferentiableScoreModel<DitDenoiser<double>>);
static_assert(TrainableModel<DitDenoiser<float>>);
static_assert(TrainableModel<DitDenoiser<double>>);

}  // namespace dse
