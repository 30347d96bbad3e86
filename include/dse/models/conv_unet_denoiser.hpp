#pragma once
// ConvUnetDenoiser: a temporal 1-D convolutional U-Net with FiLM conditioning that predicts the
// noise of a trajectory, Diffusion Policy's ConditionalUnet1D (Chi et al. 2023, with
// cond_predict_scale, the global condition only).
//
// A row a_t of horizon * dof entries (waypoint-major, dse/batch.hpp) is a dof-channel signal of
// H = horizon positions (dse/models/conv1d.hpp). With C_l = channels 2^l and H_l = H / 2^l at
// levels l = 0 .. L-1, E = time_embedding, per sample:
//
//   g      = [W_t2 Mish(W_t1 emb_E(t) + b_t1) + b_t2, o]        the global condition, E + obs entries
//   m      = Mish(g)                                            shared by every FiLM layer
//   Block(cin -> cout), on a signal x of cin channels:
//     [s f] = W_film m + b_film                                 2 cout entries, per sample
//     h     = s * Mish(GN(Conv_k(x))) + f                        FiLM, broadcast over positions
//     out   = Mish(GN(Conv_k(h))) + R(x)                        R = Conv_1 if cin != cout, else identity
//   down:  x = a_t as a signal; level l: x = Block(x), x = Block(x), skip_l = x,
//          and below the last level x = Down(x) (Conv_3, stride 2, padding 1: H_l -> H_{l+1})
//   mid:   x = Block(x), x = Block(x)                           at C_{L-1}, H_{L-1}
//   up:    l = L-1 .. 1: x = Block([x, skip_l]) (2 C_l -> C_{l-1}), x = Block(x), x = Up(x) (H_l -> H_{l-1})
//   eps    = Conv_1(Mish(GN(Conv_k(x))))                         C_0 -> dof channels
//
// Conv_k is a kernel-k convolution with 'same' zero padding k / 2; GN is GroupNorm(groups, eps
// 1e-5) with affine parameters (dse/models/group_norm.hpp); Mish(z) = z tanh(softplus(z))
// (dse/models/mish.hpp); emb_E the sinusoidal embedding of dse/models/time_embedding.hpp; W_t1 is
// 4E x E as DP's diffusion_step_encoder. Up is ConvTranspose1d(C, C, 4, stride 2, padding 1),
// written as its two phases: with w (C_in, C_out, 4) the transposed conv's weight,
//   Up(x)[2m]     = U_e [x[m-1], x[m]]   + b,   U_e[o] = [w[:, o, 3], w[:, o, 1]]
//   Up(x)[2m + 1] = U_o [x[m],   x[m+1]] + b,   U_o[o] = [w[:, o, 2], w[:, o, 0]]
// i.e. both phases are products with one kernel-3 im2col of x. As in DP, skip_0 is not used: the
// up path concatenates at the lower resolution before upsampling, so L levels use L - 1 skips.
//
// Parameters live in ONE contiguous vector (dse/models/linear_layout.hpp), in forward order:
//   time           W_t1 (4E x E), b_t1, W_t2 (E x 4E), b_t2
//   block          conv1 W (cout x k cin), b; norm1 gamma, beta; conv2 W (cout x k cout), b;
//                  norm2 gamma, beta; film W (2 cout x (E + obs)), b; residual W (cout x cin), b
//                  if cin != cout  (DP's order inside ConditionalResidualBlock1D)
//   level l        block, block, then Down W (C_l x 3 C_l), b below the last level
//   mid            block, block
//   up stage       block, block, then Up [U_e; U_o] (2C x 2C, C = C_{l-1}), b (C)
//   final          conv W (C_0 x k C_0), b; norm gamma, beta; output W (dof x C_0), b
// A convolution's W is out x (k in), column j in + c the weight of input channel c at tap j:
// PyTorch's (out, in, k) permuted to (out, k, in).
//
// Initialisation (PyTorch's defaults): every weight and bias uniform in [-1/sqrt(fan_in),
// 1/sqrt(fan_in)) with fan_in = in * k (C * 4 for Up, as PyTorch computes it for ConvTranspose1d),
// drawn through the Rng in parameter order; GroupNorm gamma 1 and beta 0.
//
// A batch of B samples is evaluated as dense matrix products over all of its positions: every
// convolution is an im2col ((samples positions) x (k cin), scratch in the workspace) times W^T. In
// predictNoise / noiseVjp the time MLP, common to all rows, runs once per call, and the samples are
// split into ceil(B / max(1, kPositionsPerChunk / horizon)) near-equal chunks (dse/row_chunks.hpp)
// run on dse::currentThreadPool(): results are bit-identical for any number of threads.
//
// Models dse::ScoreModel, dse::DifferentiableScoreModel, dse::TrainableModel and (with
// dse/persistence/policy_file.hpp) dse::PersistentModel; declares horizon(). The model is immutable during
// evaluation; every method taking a Workspace is const and may be called from several threads at
// once with distinct workspaces. A workspace grows to the largest batch seen and is reused
// afterwards: dse allocates nothing per call (Eigen's matrix product may still take a packing
// buffer from the heap for large operands, as it does for every dynamic-size product). Every call
// keeps all activations, seven signals of a block's output size per block.

#include <algorithm>
#include <array>
#include <cstdint>
#include <ostream>
#include <span>
#include <string_view>
#include <vector>

#include <Eigen/Core>

#include "dse/assert.hpp"
#include "dse/batch.hpp"
#include "dse/diffusion/score_model.hpp"
#include "dse/diffusion/score_model_arguments.hpp"
#include "dse/error.hpp"
#include "dse/models/conv1d.hpp"
#include "dse/models/conv_unet_architecture.hpp"
#include "dse/models/denoiser_base.hpp"
#include "dse/models/group_norm.hpp"
#include "dse/models/linear_layout.hpp"
#include "dse/models/mish.hpp"
#include "dse/models/time_embedding.hpp"
#include "dse/models/time_mlp.hpp"
#include "dse/rng.hpp"
#include "dse/row_chunks.hpp"
#include "dse/training/trainable_model.hpp"

namespace dse {

template <class Scalar>
class ConvUnetDenoiser : public DenoiserBase<ConvUnetDenoiser, ConvUnetArchitecture, Scalar> {
  using Base = DenoiserBase<ConvUnetDenoiser, ConvUnetArchitecture, Scalar>;

 public:
  using Base::actionDim, Base::observationDim;

  static constexpr std::string_view kName = "ConvUnetDenoiser";
  static constexpr Index kPositionsPerChunk = 512;

  // Scratch of one evaluation, owned by the caller (Pinocchio's Data). Contents are unspecified
  // between calls, except that trainingBackward reads what the last trainingForward left. Signals
  // have one row per (sample, position); per-sample quantities one row per sample.
  struct Workspace {
    // The activations of one conditional residual block, kept for its reverse mode.
    struct Block {
      Batch<Scalar> film;       // samples x 2 cout: the FiLM scale s, then bias f
      Batch<Scalar> normed1;    // conv1's output, normalised in place (xhat of GN)
      Batch<Scalar> pre1;       // gamma xhat + beta: Mish's input
      Batch<Scalar> act1;       // Mish(pre1)
      Batch<Scalar> modulated;  // s act1 + f: conv2's input
      Batch<Scalar> normed2, pre2;
      Batch<Scalar> out;           // Mish(pre2) + R(x): the block's output
      Batch<Scalar> rstd1, rstd2;  // samples x groups
    };
    std::vector<Block> blocks;
    std::vector<Batch<Scalar>> downsampled;   // level l < L-1: (samples H_{l+1}) x C_l
    std::vector<Batch<Scalar>> concatenated;  // up stage u (level l = L-1-u): [x, skip_l], 2 C_l channels
    std::vector<Batch<Scalar>> upsampled;     // up stage u: (samples H_{l-1}) x C_{l-1}
    Batch<Scalar> input;                      // (samples H) x dof: a_t as a signal
    Batch<Scalar> final_normed, final_pre, final_act, final_rstd;
    Batch<Scalar> output;        // (samples H) x dof: eps as a signal
    Batch<Scalar> embedding;     // rows x E: emb(t); one row unless training
    Batch<Scalar> time_pre;      // rows x 4E: W_t1 emb + b_t1
    Batch<Scalar> time_hidden;   // rows x 4E: Mish(time_pre)
    Batch<Scalar> time_feature;  // rows x E: W_t2 time_hidden + b_t2
    Batch<Scalar> global;        // samples x (E + obs): g
    Batch<Scalar> condition;     // samples x (E + obs): m = Mish(g)
    Vector<Scalar> columns;      // im2col scratch, a fixed stretch per sample
    // Reverse mode.
    Vector<Scalar> d_columns;                 // as columns
    std::array<Vector<Scalar>, 4> gradients;  // signal gradients, a fixed stretch per sample each
    std::vector<Batch<Scalar>> d_skip;        // level l >= 1: dL/d skip_l from the up path
    Batch<Scalar> d_film;                     // samples x 2 C_max
    Batch<Scalar> d_condition;                // samples x (E + obs): dL/dm, then dL/dg
    Batch<Scalar> d_time;                     // samples x 4E
    Index training_rows = -1;                 // samples of the last trainingForward, -1 if none
  };
  using TrainingWorkspace = Workspace;

  // A model with every parameter zero. InvalidArgument for an invalid architecture.
  explicit ConvUnetDenoiser(const ConvUnetArchitecture& architecture) : Base(architecture) {
    const ConvUnetArchitecture& a = architecture_;
    const Index k = a.kernel_size, e = a.time_embedding, levels = a.levels;
    LinearLayout layout;
    const auto linear = [&](Index in, Index out, Index fan_in) {
      const LinearLayer l = layout.linear(in, out);
      uniform_.push_back({l.weight, l.end(), fan_in});
      return l;
    };
    const auto norm = [&](Index c) {
      const Index gamma = layout.span(2 * c);
      const Norm n{c, gamma, gamma + c};
      norms_.push_back(n);
      return n;
    };
    Source current{Source::kActions, 0};  // the signal the next layer reads, in forward order
    const auto block = [&](Index cin, Index cout, Index length) {
      ResidualBlock b{cin, cout, length, current, {}, {}, {}, {}, {}, {}};
      b.conv1 = linear(k * cin, cout, k * cin);
      b.norm1 = norm(cout);
      b.conv2 = linear(k * cout, cout, k * cout);
      b.norm2 = norm(cout);
      b.film = linear(a.conditionDim(), 2 * cout, a.conditionDim());
      if (cin != cout) b.residual = linear(cin, cout, cin);
      blocks_.push_back(b);
      current = {Source::kBlock, blocks_.size() - 1};
    };
    time1_ = linear(e, 4 * e, e);
    time2_ = linear(4 * e, e, 4 * e);
    for (Index l = 0; l < levels; ++l) {
      const Index c = a.levelChannels(l);
      block(l == 0 ? a.dof : a.levelChannels(l - 1), c, a.levelLength(l));
      block(c, c, a.levelLength(l));
      if (l + 1 < levels) {
        down_.push_back(linear(3 * c, c, 3 * c));
        current = {Source::kDownsampled, static_cast<std::size_t>(l)};
      }
    }
    for (int i = 0; i < 2; ++i)
      block(a.levelChannels(levels - 1), a.levelChannels(levels - 1), a.levelLength(levels - 1));
    for (Index l = levels - 1; l >= 1; --l) {
      const Index c = a.levelChannels(l - 1);
      const std::size_t u = up_.size();
      const Source left = current;
      current = {Source::kConcatenated, u};
      block(2 * a.levelChannels(l), c, a.levelLength(l));
      block(c, c, a.levelLength(l));
      const Index weight = layout.span(4 * c * c + c);
      up_.push_back({c, a.levelLength(l), weight, weight + 4 * c * c, current, left});
      uniform_.push_back({weight, layout.size(), 4 * c});
      current = {Source::kUpsampled, u};
    }
    final_input_ = current;
    final_conv_ = linear(k * a.channels, a.channels, k * a.channels);
    final_norm_ = norm(a.channels);
    output_ = linear(a.channels, a.dof, a.channels);
    DSE_ASSERT(layout.size() == params_.size());

    // Scratch stretches per sample: the largest im2col and the largest signal (gradient).
    const auto signal = [&](Index length, Index c) { signal_per_sample_ = std::max(signal_per_sample_, length * c); };
    const auto conv = [&](Index out_length, Index kernel, Index cin) {
      columns_per_sample_ = std::max(columns_per_sample_, out_length * kernel * cin);
    };
    signal(a.horizon, a.dof);
    for (const ResidualBlock& b : blocks_) {
      signal(b.length, std::max(b.in_channels, b.out_channels));
      conv(b.length, k, std::max(b.in_channels, b.out_channels));
    }
    for (Index l = 0; l + 1 < levels; ++l) conv(a.levelLength(l + 1), 3, a.levelChannels(l));
    for (const Upsample& u : up_) conv(u.length, 3, u.channels);
    conv(a.horizon, k, a.channels);
  }

  // PyTorch's default initialisation (see the header comment), drawn through `rng` in parameter
  // order.
  ConvUnetDenoiser(const ConvUnetArchitecture& architecture, Rng& rng) : ConvUnetDenoiser(architecture) {
    for (const UniformRange& r : uniform_) initPyTorchDefault(params_, r.begin, r.end, r.fan_in, rng);
    for (const Norm& n : norms_) params_.segment(n.gamma, n.channels).setOnes();
  }

  [[nodiscard]] Index horizon() const { return architecture_.horizon; }
  [[nodiscard]] Index dof() const { return architecture_.dof; }

  // eps(i, :) = eps_theta(a_t(i, :), t, obs(i, :)) with t >= 0. a_t, eps: B x actionDim; obs:
  // B x observationDim (or 0 x 0 when observationDim is 0); eps must not alias a_t or obs.
  // DimensionMismatch on wrong sizes, InvalidArgument for t < 0.
  void predictNoise(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, BatchRef<Scalar> eps,
                    Workspace& ws) const {
    detail::checkNoiseCall("ConvUnetDenoiser::predictNoise", actionDim(), observationDim(), t, 0, a_t, obs, eps);
    this->forEachForwardChunk(a_t, t, obs, false, ws,
                              [&](Index s0, Index n) { fromSignal(ws.output.data() + s0 * actionDim(), s0, n, eps); });
  }

  // grad(i, :) = cotangent(i, :) * d eps(i, :) / d a_t(i, :) by exact reverse mode (hand-written
  // backpropagation). cotangent, grad: B x actionDim; other arguments and errors as predictNoise;
  // grad must not alias the inputs.
  void noiseVjp(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, ConstBatchRef<Scalar> cotangent,
                BatchRef<Scalar> grad, Workspace& ws) const {
    detail::checkVjpCall("ConvUnetDenoiser::noiseVjp", actionDim(), observationDim(), t, 0, a_t, obs, cotangent, grad);
    this->forEachForwardChunk(a_t, t, obs, true, ws, [&](Index s0, Index n) {
      toSignal(cotangent, s0, n, gradientSlot(ws, 0, s0));
      fromSignal(backward(s0, n, nullptr, ws), s0, n, grad);
    });
  }

  // As predictNoise with a step per row (t.size() == B, each >= 0). Keeps copies of the inputs and
  // every activation in ws for trainingBackward. Runs on the calling thread (a trainer
  // parallelises over minibatch chunks).
  void trainingForward(ConstBatchRef<Scalar> a_t, std::span<const int> t, ConstBatchRef<Scalar> obs,
                       BatchRef<Scalar> eps, Workspace& ws) const {
    this->checkTrainingForward("ConvUnetDenoiser::trainingForward", a_t, t, obs, eps);
    const Index samples = a_t.rows();
    ws.training_rows = -1;
    if (samples > 0) {
      prepare(ws, samples, samples, true);
      auto emb = ws.embedding.topRows(samples);
      for (Index i = 0; i < samples; ++i)
        sinusoidalTimeEmbedding(static_cast<double>(t[static_cast<std::size_t>(i)]), emb.row(i));
      timeFeature(samples, ws);
      auto global = ws.global.topRows(samples);
      global.leftCols(architecture_.time_embedding) = ws.time_feature.topRows(samples);
      if (observationDim() > 0) global.rightCols(observationDim()) = obs;
      mish<Scalar>(global, ws.condition.topRows(samples));
      toSignal(a_t, 0, samples, ws.input.data());
      forward(0, samples, ws);
      fromSignal(ws.output.data(), 0, samples, eps);
    }
    ws.training_rows = samples;
  }

  // grad += d L / d theta for d_eps = d L / d eps of the last trainingForward on ws (same rows).
  // grad has numParameters() entries. DimensionMismatch on wrong sizes, InvalidArgument if ws holds
  // no training forward.
  void trainingBackward(ConstBatchRef<Scalar> d_eps, Eigen::Ref<Vector<Scalar>> grad, Workspace& ws) const {
    const Index samples = this->checkTrainingBackward("ConvUnetDenoiser::trainingBackward", d_eps, grad, ws);
    if (samples == 0) return;
    Scalar* g = grad.data();
    auto d_condition = ws.d_condition.topRows(samples);
    d_condition.setZero();
    toSignal(d_eps, 0, samples, gradientSlot(ws, 0, 0));
    backward(0, samples, g, ws);
    // m = Mish(g), g = [W_t2 Mish(pre) + b_t2, o], pre = W_t1 emb + b_t1.
    mishBackward<Scalar>(ws.global.topRows(samples), d_condition);
    timeMlpBackward<Scalar>(params_.data(), time1_, time2_, ws.embedding.topRows(samples), ws.time_pre.topRows(samples),
                            ws.time_hidden.topRows(samples), d_condition.leftCols(architecture_.time_embedding),
                            ws.d_time.topRows(samples), g, &mishBackward<Scalar>);
  }

 private:
  using Base::architecture_, Base::params_, Base::weight, Base::bias, Base::gradWeight, Base::gradBias, Base::grow;
  friend Base;
  // A dense layer or convolution (in = k cin); an identity residual is absent (dse/models/linear_layout.hpp).
  using Linear = LinearLayer;
  struct Norm {
    Index channels = 0, gamma = -1, beta = -1;
  };
  // Where a layer's input signal lives in the workspace: a_t, a block's output, a Down, concat or
  // Up output (index: of the block, level or up stage).
  struct Source {
    enum Kind { kActions, kBlock, kDownsampled, kConcatenated, kUpsampled } kind = kActions;
    std::size_t index = 0;
  };
  struct ResidualBlock {
    Index in_channels, out_channels, length;
    Source input;
    Linear conv1;
    Norm norm1;
    Linear conv2;
    Norm norm2;
    Linear film;
    Linear residual;
  };
  // The transposed convolution: [U_e; U_o] (2C x 2C) at `weight`, b (C) at `bias`; `length` is its
  // input's.
  struct Upsample {
    Index channels, length, weight, bias;
    Source input, concat_left;  // its input; the up path's signal its stage concatenates with skip_l
  };
  struct UniformRange {
    Index begin, end, fan_in;
  };
  using WeightMap = dse::WeightMap<Scalar>;
  using MutableWeightMap = dse::MutableWeightMap<Scalar>;
  using RowMap = BiasMap<Scalar>;
  using MutableRowMap = MutableBiasMap<Scalar>;
  using SignalMap = Eigen::Map<Batch<Scalar>>;

  RowMap gamma(const Norm& n) const { return RowMap(params_.data() + n.gamma, n.channels); }
  RowMap beta(const Norm& n) const { return RowMap(params_.data() + n.beta, n.channels); }
  static MutableRowMap gradGamma(Scalar* grad, const Norm& n) { return MutableRowMap(grad + n.gamma, n.channels); }
  static MutableRowMap gradBeta(Scalar* grad, const Norm& n) { return MutableRowMap(grad + n.beta, n.channels); }

  // Samples s0 .. s0+n of a signal buffer with `length` rows per sample.
  static auto signalRows(Batch<Scalar>& m, Index s0, Index n, Index length) {
    return m.middleRows(s0 * length, n * length);
  }
  // Samples s0 .. s0+n of a flat scratch as an (n length) x channels signal.
  SignalMap gradientSignal(Workspace& ws, int slot, Index s0, Index n, Index length, Index channels) const {
    DSE_ASSERT(length * channels <= signal_per_sample_);
    return SignalMap(gradientSlot(ws, slot, s0), n * length, channels);
  }
  Scalar* gradientSlot(Workspace& ws, int slot, Index s0) const {
    return ws.gradients[static_cast<std::size_t>(slot)].data() + s0 * signal_per_sample_;
  }
  SignalMap columnsOf(Vector<Scalar>& scratch, Index s0, Index n, Index out_length, Index width) const {
    DSE_ASSERT(out_length * width <= columns_per_sample_);
    return SignalMap(scratch.data() + s0 * columns_per_sample_, n * out_length, width);
  }

  // Sizes ws for `samples` samples and `condition_rows` rows of time embedding; with `gradients`
  // also the reverse-mode buffers.
  void prepare(Workspace& ws, Index samples, Index condition_rows, bool gradients) const {
    const ConvUnetArchitecture& a = architecture_;
    const Index levels = a.levels, groups = a.groups, e = a.time_embedding;
    ws.blocks.resize(blocks_.size());
    for (std::size_t i = 0; i < blocks_.size(); ++i) {
      const ResidualBlock& b = blocks_[i];
      auto& w = ws.blocks[i];
      const Index rows = samples * b.length, c = b.out_channels;
      grow(w.film, samples, 2 * c);
      for (Batch<Scalar>* m : {&w.normed1, &w.pre1, &w.act1, &w.modulated, &w.normed2, &w.pre2, &w.out})
        grow(*m, rows, c);
      grow(w.rstd1, samples, groups);
      grow(w.rstd2, samples, groups);
    }
    const auto stages = static_cast<std::size_t>(levels - 1);
    ws.downsampled.resize(stages);
    ws.concatenated.resize(stages);
    ws.upsampled.resize(stages);
    for (Index l = 0; l + 1 < levels; ++l)
      grow(ws.downsampled[static_cast<std::size_t>(l)], samples * a.levelLength(l + 1), a.levelChannels(l));
    for (std::size_t u = 0; u < stages; ++u) {
      const Index l = levels - 1 - static_cast<Index>(u);
      grow(ws.concatenated[u], samples * a.levelLength(l), 2 * a.levelChannels(l));
      grow(ws.upsampled[u], samples * a.levelLength(l - 1), a.levelChannels(l - 1));
    }
    const Index signal_rows = samples * a.horizon;
    grow(ws.input, signal_rows, a.dof);
    for (Batch<Scalar>* m : {&ws.final_normed, &ws.final_pre, &ws.final_act}) grow(*m, signal_rows, a.channels);
    grow(ws.final_rstd, samples, groups);
    grow(ws.output, signal_rows, a.dof);
    grow(ws.embedding, condition_rows, e);
    grow(ws.time_pre, condition_rows, a.timeHidden());
    grow(ws.time_hidden, condition_rows, a.timeHidden());
    grow(ws.time_feature, condition_rows, e);
    grow(ws.global, samples, a.conditionDim());
    grow(ws.condition, samples, a.conditionDim());
    grow(ws.columns, samples * columns_per_sample_);
    if (gradients) {
      grow(ws.d_columns, samples * columns_per_sample_);
      for (Vector<Scalar>& v : ws.gradients) grow(v, samples * signal_per_sample_);
      ws.d_skip.resize(static_cast<std::size_t>(levels));
      for (Index l = 1; l < levels; ++l)
        grow(ws.d_skip[static_cast<std::size_t>(l)], samples * a.levelLength(l), a.levelChannels(l));
      grow(ws.d_film, samples, 2 * a.levelChannels(levels - 1));
      grow(ws.d_condition, samples, a.conditionDim());
      grow(ws.d_time, samples, a.timeHidden());
    }
  }

  // The hooks of DenoiserBase::forEachForwardChunk: chunks of max(1, kPositionsPerChunk / horizon)
  // samples, each a_t's signal through the forward pass.
  Index samplesPerChunk() const { return std::max<Index>(1, kPositionsPerChunk / horizon()); }
  void forwardChunk(const ConstBatchRef<Scalar>& a_t, Index s0, Index n, bool, Workspace& ws) const {
    toSignal(a_t, s0, n, ws.input.data() + s0 * actionDim());
    forward(s0, n, ws);
  }

  // Rows s0 .. s0+n of `rows` (B x horizon*dof) as their signals, written contiguously at `chunk`.
  void toSignal(const ConstBatchRef<Scalar>& rows, Index s0, Index n, Scalar* chunk) const {
    const Index width = actionDim();
    for (Index i = 0; i < n; ++i)
      Eigen::Map<Eigen::Matrix<Scalar, 1, Dynamic>>(chunk + i * width, width) = rows.row(s0 + i);
  }

  // The inverse of toSignal: the signals of samples s0 .. s0+n at `chunk` back into rows of `rows`.
  void fromSignal(const Scalar* chunk, Index s0, Index n, BatchRef<Scalar>& rows) const {
    const Index width = actionDim();
    for (Index i = 0; i < n; ++i)
      rows.row(s0 + i) = Eigen::Map<const Eigen::Matrix<Scalar, 1, Dynamic>>(chunk + i * width, width);
  }

  // time_feature rows = W_t2 Mish(W_t1 emb + b_t1) + b_t2 for the first `rows` embeddings.
  void timeFeature(Index rows, Workspace& ws) const {
    timeMlpForward<Scalar>(params_.data(), time1_, time2_, ws.embedding.topRows(rows), ws.time_pre.topRows(rows),
                           ws.time_hidden.topRows(rows), ws.time_feature.topRows(rows), &mish<Scalar>);
  }

  // g = [time feature, o] and m = Mish(g) for every row, the time MLP evaluated once.
  void sharedCondition(int t, const ConstBatchRef<Scalar>& obs, Index samples, Workspace& ws) const {
    sinusoidalTimeEmbedding(static_cast<double>(t), ws.embedding.row(0));
    timeFeature(1, ws);
    auto global = ws.global.topRows(samples);
    global.leftCols(architecture_.time_embedding).rowwise() = ws.time_feature.row(0);
    if (observationDim() > 0) global.rightCols(observationDim()) = obs;
    mish<Scalar>(global, ws.condition.topRows(samples));
  }

  // The buffer holding a source signal.
  static Batch<Scalar>& buffer(Workspace& ws, const Source& source) {
    switch (source.kind) {
      case Source::kBlock:
        return ws.blocks[source.index].out;
      case Source::kDownsampled:
        return ws.downsampled[source.index];
      case Source::kConcatenated:
        return ws.concatenated[source.index];
      case Source::kUpsampled:
        return ws.upsampled[source.index];
      case Source::kActions:
        break;
    }
    return ws.input;
  }
  // Samples s0 .. s0+n of a source signal of `length` positions.
  static auto sourceRows(Workspace& ws, const Source& source, Index s0, Index n, Index length) {
    return signalRows(buffer(ws, source), s0, n, length);
  }

  // The forward pass of samples s0 .. s0+n, whose signal is in ws.input and condition in
  // ws.condition; leaves every activation in ws and eps as a signal in ws.output.
  void forward(Index s0, Index n, Workspace& ws) const {
    const ConvUnetArchitecture& a = architecture_;
    const Index levels = a.levels;
    std::size_t b = 0;  // the next block
    const auto run = [&] {
      blockForward(b, sourceRows(ws, blocks_[b].input, s0, n, blocks_[b].length), s0, n, ws);
      ++b;
    };
    for (Index l = 0; l < levels; ++l) {
      run();
      run();
      if (l + 1 < levels) {
        const auto level = static_cast<std::size_t>(l);
        const Index length = a.levelLength(l);
        conv1d<Scalar>(signalRows(ws.blocks[b - 1].out, s0, n, length), n, length, kDownsample, weight(down_[level]),
                       bias(down_[level]), columnsOf(ws.columns, s0, n, length / 2, 3 * a.levelChannels(l)),
                       signalRows(ws.downsampled[level], s0, n, length / 2));
      }
    }
    run();
    run();
    for (std::size_t u = 0; u < up_.size(); ++u) {
      const Index l = levels - 1 - static_cast<Index>(u), length = a.levelLength(l), c = a.levelChannels(l);
      auto cat = signalRows(ws.concatenated[u], s0, n, length);
      cat.leftCols(c) = sourceRows(ws, up_[u].concat_left, s0, n, length);
      cat.rightCols(c) = signalRows(ws.blocks[skipBlock(l)].out, s0, n, length);
      run();
      run();
      upsampleForward(u, s0, n, ws);
    }
    DSE_ASSERT(b == blocks_.size());
    // Final layers.
    const Index h = a.horizon;
    auto normed = signalRows(ws.final_normed, s0, n, h);
    conv1d<Scalar>(sourceRows(ws, final_input_, s0, n, h), n, h, Conv1dGeometry::same(a.kernel_size),
                   weight(final_conv_), bias(final_conv_), columnsOf(ws.columns, s0, n, h, a.kernel_size * a.channels),
                   normed);
    groupNorm<Scalar>(normed, h, a.groups, gamma(final_norm_), beta(final_norm_), normed,
                      signalRows(ws.final_pre, s0, n, h), ws.final_rstd.middleRows(s0, n));
    mish<Scalar>(signalRows(ws.final_pre, s0, n, h), signalRows(ws.final_act, s0, n, h));
    auto out = signalRows(ws.output, s0, n, h);
    out.noalias() = signalRows(ws.final_act, s0, n, h) * weight(output_).transpose();
    out.rowwise() += bias(output_);
  }

  // skip_l: the output of level l's second block.
  static std::size_t skipBlock(Index level) { return static_cast<std::size_t>(2 * level + 1); }

  // Block i on the signal x of samples s0 .. s0+n; leaves its activations in ws.blocks[i].
  void blockForward(std::size_t i, ConstBatchRef<Scalar> x, Index s0, Index n, Workspace& ws) const {
    const ResidualBlock& rb = blocks_[i];
    auto& w = ws.blocks[i];
    const Index length = rb.length, c = rb.out_channels, groups = architecture_.groups, k = architecture_.kernel_size;
    const auto geometry = Conv1dGeometry::same(k);
    auto film = w.film.middleRows(s0, n);
    film.noalias() = ws.condition.middleRows(s0, n) * weight(rb.film).transpose();
    film.rowwise() += bias(rb.film);
    // Conv -> GN -> Mish, then FiLM.
    auto normed1 = signalRows(w.normed1, s0, n, length);
    conv1d<Scalar>(x, n, length, geometry, weight(rb.conv1), bias(rb.conv1),
                   columnsOf(ws.columns, s0, n, length, k * rb.in_channels), normed1);
    groupNorm<Scalar>(normed1, length, groups, gamma(rb.norm1), beta(rb.norm1), normed1,
                      signalRows(w.pre1, s0, n, length), w.rstd1.middleRows(s0, n));
    mish<Scalar>(signalRows(w.pre1, s0, n, length), signalRows(w.act1, s0, n, length));
    for (Index j = 0; j < n; ++j)
      signalRows(w.modulated, s0 + j, 1, length).array() =
          (signalRows(w.act1, s0 + j, 1, length).array().rowwise() * film.row(j).head(c).array()).rowwise() +
          film.row(j).tail(c).array();
    // Conv -> GN -> Mish, then the residual.
    auto normed2 = signalRows(w.normed2, s0, n, length);
    conv1d<Scalar>(signalRows(w.modulated, s0, n, length), n, length, geometry, weight(rb.conv2), bias(rb.conv2),
                   columnsOf(ws.columns, s0, n, length, k * c), normed2);
    groupNorm<Scalar>(normed2, length, groups, gamma(rb.norm2), beta(rb.norm2), normed2,
                      signalRows(w.pre2, s0, n, length), w.rstd2.middleRows(s0, n));
    auto out = signalRows(w.out, s0, n, length);
    mish<Scalar>(signalRows(w.pre2, s0, n, length), out);
    if (!rb.residual.present()) {
      out += x;
    } else {
      out.noalias() += x * weight(rb.residual).transpose();
      out.rowwise() += bias(rb.residual);
    }
  }

  // Up stage u: the block output before it (C channels at length H_l) to ws.upsampled[u] (2 H_l),
  // both phases from one kernel-3 im2col; the output signal viewed as (n H_l) x 2C holds the even
  // positions in its left half and the odd ones in its right half.
  void upsampleForward(std::size_t u, Index s0, Index n, Workspace& ws) const {
    const Upsample& up = up_[u];
    const Index c = up.channels, length = up.length;
    auto cols = columnsOf(ws.columns, s0, n, length, 3 * c);
    im2col<Scalar>(sourceRows(ws, up.input, s0, n, length), n, length, Conv1dGeometry::same(3), cols);
    const WeightMap w(params_.data() + up.weight, 2 * c, 2 * c);
    const RowMap b(params_.data() + up.bias, c);
    SignalMap out(ws.upsampled[u].data() + s0 * 2 * length * c, n * length, 2 * c);
    out.leftCols(c).noalias() = cols.leftCols(2 * c) * w.topRows(c).transpose();
    out.rightCols(c).noalias() = cols.rightCols(2 * c) * w.bottomRows(c).transpose();
    out.leftCols(c).rowwise() += b;
    out.rightCols(c).rowwise() += b;
  }

  // Reverse mode of forward(s0, n) for dL/d eps as a signal in gradient slot 0; returns dL/d a_t as
  // a signal (in a gradient slot). With `grad`, adds every parameter gradient except the time
  // MLP's to it and dL/dm to ws.d_condition.
  Scalar* backward(Index s0, Index n, Scalar* grad, Workspace& ws) const {
    const ConvUnetArchitecture& a = architecture_;
    const Index levels = a.levels, h = a.horizon, c0 = a.channels, k = a.kernel_size;
    // Final layers.
    {
      const auto d_eps = gradientSignal(ws, 0, s0, n, h, a.dof);
      auto d_act = gradientSignal(ws, 1, s0, n, h, c0);
      if (grad) {
        gradWeight(grad, output_).noalias() += d_eps.transpose() * signalRows(ws.final_act, s0, n, h);
        gradBias(grad, output_) += d_eps.colwise().sum();
      }
      d_act.noalias() = d_eps * weight(output_);
      mishBackward<Scalar>(signalRows(ws.final_pre, s0, n, h), d_act);
      normBackward(final_norm_, signalRows(ws.final_normed, s0, n, h), ws.final_rstd.middleRows(s0, n), h, grad, d_act);
      const auto geometry = Conv1dGeometry::same(k);
      if (grad)
        conv1dParameterGradient<Scalar>(sourceRows(ws, final_input_, s0, n, h), n, h, geometry, d_act,
                                        columnsOf(ws.columns, s0, n, h, k * c0), gradWeight(grad, final_conv_),
                                        gradBias(grad, final_conv_));
      auto d_x = gradientSignal(ws, 0, s0, n, h, c0);
      d_x.setZero();
      conv1dInputGradient<Scalar>(d_act, n, h, geometry, weight(final_conv_), columnsOf(ws.d_columns, s0, n, h, k * c0),
                                  d_x);
    }
    int cur = 0;  // the gradient slot holding dL/d(the current signal)
    std::size_t b = blocks_.size();
    // Block b-1 from slot cur to the other slot.
    const auto run = [&] {
      const ResidualBlock& rb = blocks_[--b];
      blockBackward(b, sourceRows(ws, rb.input, s0, n, rb.length),
                    gradientSignal(ws, cur, s0, n, rb.length, rb.out_channels),
                    gradientSignal(ws, 1 - cur, s0, n, rb.length, rb.in_channels), s0, n, grad, ws);
      cur = 1 - cur;
    };
    for (std::size_t u = up_.size(); u-- > 0;) {
      const Index l = levels - 1 - static_cast<Index>(u), length = a.levelLength(l), c = a.levelChannels(l);
      upsampleBackward(u, s0, n, grad, cur, ws);
      cur = 1 - cur;
      run();
      run();
      // Split dL/d[x, skip_l]: the skip's part waits for the down path.
      const auto d_cat = gradientSignal(ws, cur, s0, n, length, 2 * c);
      signalRows(ws.d_skip[static_cast<std::size_t>(l)], s0, n, length) = d_cat.rightCols(c);
      gradientSignal(ws, 1 - cur, s0, n, length, c) = d_cat.leftCols(c);
      cur = 1 - cur;
    }
    run();
    run();
    for (Index l = levels - 1; l >= 0; --l) {
      const Index length = a.levelLength(l), c = a.levelChannels(l);
      if (l + 1 < levels) {
        const Linear& down = down_[static_cast<std::size_t>(l)];
        const auto d_y = gradientSignal(ws, cur, s0, n, length / 2, c);
        const auto x = signalRows(ws.blocks[skipBlock(l)].out, s0, n, length);
        if (grad)
          conv1dParameterGradient<Scalar>(x, n, length, kDownsample, d_y,
                                          columnsOf(ws.columns, s0, n, length / 2, 3 * c), gradWeight(grad, down),
                                          gradBias(grad, down));
        auto d_x = gradientSignal(ws, 1 - cur, s0, n, length, c);
        d_x.setZero();
        conv1dInputGradient<Scalar>(d_y, n, length, kDownsample, weight(down),
                                    columnsOf(ws.d_columns, s0, n, length / 2, 3 * c), d_x);
        cur = 1 - cur;
      }
      if (l >= 1)
        gradientSignal(ws, cur, s0, n, length, c) += signalRows(ws.d_skip[static_cast<std::size_t>(l)], s0, n, length);
      run();
      run();
    }
    DSE_ASSERT(b == 0);
    return gradientSlot(ws, cur, s0);
  }

  // Reverse mode of block i for d_out = dL/d(its output): d_in = dL/dx (overwritten); with `grad`
  // adds the block's parameter gradients and dL/dm to ws.d_condition. Uses gradient slots 2 and 3.
  void blockBackward(std::size_t i, ConstBatchRef<Scalar> x, ConstBatchRef<Scalar> d_out, BatchRef<Scalar> d_in,
                     Index s0, Index n, Scalar* grad, Workspace& ws) const {
    const ResidualBlock& rb = blocks_[i];
    auto& w = ws.blocks[i];
    const Index length = rb.length, c = rb.out_channels, cin = rb.in_channels, k = architecture_.kernel_size;
    const auto geometry = Conv1dGeometry::same(k);
    const auto film = w.film.middleRows(s0, n);
    // Through Mish(GN(conv2(.))) to dL/d modulated.
    auto d1 = gradientSignal(ws, 2, s0, n, length, c);
    d1 = d_out;
    mishBackward<Scalar>(signalRows(w.pre2, s0, n, length), d1);
    normBackward(rb.norm2, signalRows(w.normed2, s0, n, length), w.rstd2.middleRows(s0, n), length, grad, d1);
    const auto modulated = signalRows(w.modulated, s0, n, length);
    if (grad)
      conv1dParameterGradient<Scalar>(modulated, n, length, geometry, d1, columnsOf(ws.columns, s0, n, length, k * c),
                                      gradWeight(grad, rb.conv2), gradBias(grad, rb.conv2));
    auto d2 = gradientSignal(ws, 3, s0, n, length, c);
    d2.setZero();
    conv1dInputGradient<Scalar>(d1, n, length, geometry, weight(rb.conv2),
                                columnsOf(ws.d_columns, s0, n, length, k * c), d2);
    // FiLM: modulated = s act1 + f per sample.
    if (grad) {
      auto d_film = ws.d_film.middleRows(s0, n).leftCols(2 * c);
      for (Index j = 0; j < n; ++j) {
        const auto dj = d2.middleRows(j * length, length);
        d_film.row(j).head(c) = (dj.array() * signalRows(w.act1, s0 + j, 1, length).array()).matrix().colwise().sum();
        d_film.row(j).tail(c) = dj.colwise().sum();
      }
      gradWeight(grad, rb.film).noalias() += d_film.transpose() * ws.condition.middleRows(s0, n);
      gradBias(grad, rb.film) += d_film.colwise().sum();
      ws.d_condition.middleRows(s0, n).noalias() += d_film * weight(rb.film);
    }
    for (Index j = 0; j < n; ++j) d2.middleRows(j * length, length).array().rowwise() *= film.row(j).head(c).array();
    // Through Mish(GN(conv1(x))) to dL/dx.
    mishBackward<Scalar>(signalRows(w.pre1, s0, n, length), d2);
    normBackward(rb.norm1, signalRows(w.normed1, s0, n, length), w.rstd1.middleRows(s0, n), length, grad, d2);
    if (grad)
      conv1dParameterGradient<Scalar>(x, n, length, geometry, d2, columnsOf(ws.columns, s0, n, length, k * cin),
                                      gradWeight(grad, rb.conv1), gradBias(grad, rb.conv1));
    d_in.setZero();
    conv1dInputGradient<Scalar>(d2, n, length, geometry, weight(rb.conv1),
                                columnsOf(ws.d_columns, s0, n, length, k * cin), d_in);
    // The residual.
    if (!rb.residual.present()) {
      d_in += d_out;
    } else {
      d_in.noalias() += d_out * weight(rb.residual);
      if (grad) {
        gradWeight(grad, rb.residual).noalias() += d_out.transpose() * x;
        gradBias(grad, rb.residual) += d_out.colwise().sum();
      }
    }
  }

  // d = dL/dy on entry, dL/d(the normalised conv output) on return; with `grad` adds dL/dgamma,
  // dL/dbeta.
  void normBackward(const Norm& norm, ConstBatchRef<Scalar> xhat, ConstBatchRef<Scalar> rstd, Index length,
                    Scalar* grad, BatchRef<Scalar> d) const {
    if (grad) groupNormAffineGradient<Scalar>(xhat, d, gradGamma(grad, norm), gradBeta(grad, norm));
    groupNormBackward<Scalar>(xhat, rstd, length, architecture_.groups, gamma(norm), d);
  }

  // Reverse mode of up stage u from gradient slot `from` to the other slot.
  void upsampleBackward(std::size_t u, Index s0, Index n, Scalar* grad, int from, Workspace& ws) const {
    const Upsample& up = up_[u];
    const Index c = up.channels, length = up.length;
    const SignalMap d_out(gradientSlot(ws, from, s0), n * length, 2 * c);  // even | odd positions
    const auto d_even = d_out.leftCols(c);
    const auto d_odd = d_out.rightCols(c);
    const WeightMap w(params_.data() + up.weight, 2 * c, 2 * c);
    const auto geometry = Conv1dGeometry::same(3);
    const auto x = sourceRows(ws, up.input, s0, n, length);
    if (grad) {
      auto cols = columnsOf(ws.columns, s0, n, length, 3 * c);
      im2col<Scalar>(x, n, length, geometry, cols);
      MutableWeightMap gw(grad + up.weight, 2 * c, 2 * c);
      gw.topRows(c).noalias() += d_even.transpose() * cols.leftCols(2 * c);
      gw.bottomRows(c).noalias() += d_odd.transpose() * cols.rightCols(2 * c);
      MutableRowMap gb(grad + up.bias, c);
      gb += d_even.colwise().sum() + d_odd.colwise().sum();
    }
    auto d_cols = columnsOf(ws.d_columns, s0, n, length, 3 * c);
    d_cols.leftCols(2 * c).noalias() = d_even * w.topRows(c);
    d_cols.rightCols(c).setZero();
    d_cols.rightCols(2 * c).noalias() += d_odd * w.bottomRows(c);
    auto d_x = gradientSignal(ws, 1 - from, s0, n, length, c);
    d_x.setZero();
    col2imAdd<Scalar>(d_cols, n, length, geometry, d_x);
  }

  static constexpr Conv1dGeometry kDownsample{3, 2, 1};

  Linear time1_, time2_, final_conv_, output_;
  Norm final_norm_;
  Source final_input_;
  std::vector<ResidualBlock> blocks_;  // in forward order: levels, mid, up stages
  std::vector<Linear> down_;           // level l < L-1
  std::vector<Upsample> up_;           // up stage u = level L-1-u
  std::vector<UniformRange> uniform_;  // the parameters PyTorch draws uniformly, in order
  std::vector<Norm> norms_;
  Index signal_per_sample_ = 0;   // stretch of a gradient slot per sample
  Index columns_per_sample_ = 0;  // stretch of the im2col scratch per sample
};

static_assert(DifferentiableScoreModel<ConvUnetDenoiser<float>>);
static_assert(DifferentiableScoreModel<ConvUnetDenoiser<double>>);
static_assert(TrainableModel<ConvUnetDenoiser<float>>);
static_assert(TrainableModel<ConvUnetDenoiser<double>>);

}  // namespace dse
