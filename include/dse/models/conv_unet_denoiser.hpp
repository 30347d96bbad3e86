#pragma once
// ConvUnetDenoiser: a temporal 1-D convolutional U-Net with FiLM conditioning that predicts the
// noise of a trajectory, Diffusion Policy's ConditionalUnet1D (Chi et al. 2023, with
// cond_predict_scale, the global condition only).
//
// A row a_t of horizon * dof entries (waypoint-major, dse/batch.hpp) is a dof-channel signal of
// H = horizon positions (dse/models/layers/conv1d.hpp). With C_l = channels 2^l and H_l = H / 2^l at
// levels l = 0 .. L-1, E = time_embedding, per sample:
//
//   g      = [W_t2 Mish(W_t1 emb_E(t) + b_t1) + b_t2, o]        the global condition, E + obs entries
//   m      = Mish(g)                                            shared by every FiLM layer
//   Block(cin -> cout): a conditional residual block on m (dse/models/conv_unet_block.hpp)
//   down:  x = a_t as a signal; level l: x = Block(x), x = Block(x), skip_l = x,
//          and below the last level x = Down(x) (Conv_3, stride 2, padding 1: H_l -> H_{l+1})
//   mid:   x = Block(x), x = Block(x)                           at C_{L-1}, H_{L-1}
//   up:    l = L-1 .. 1: x = Block([x, skip_l]) (2 C_l -> C_{l-1}), x = Block(x), x = Up(x) (H_l -> H_{l-1})
//   eps    = Conv_1(Mish(GN(Conv_k(x))))                         C_0 -> dof channels
//
// Conv_k is a kernel-k convolution with 'same' zero padding k / 2; GN is GroupNorm(groups, eps
// 1e-5) with affine parameters (dse/models/layers/group_norm.hpp); Mish(z) = z tanh(softplus(z))
// (dse/models/layers/mish.hpp); emb_E the sinusoidal embedding of dse/models/layers/time_embedding.hpp; W_t1 is
// 4E x E as DP's diffusion_step_encoder. Up is ConvTranspose1d(C, C, 4, stride 2, padding 1),
// written as its two phases (dse/models/conv_unet_upsample.hpp). As in DP, skip_0 is not used: the
// up path concatenates at the lower resolution before upsampling, so L levels use L - 1 skips.
//
// Parameters live in ONE contiguous vector (dse/models/layers/linear_layout.hpp), in forward order:
//   time           W_t1 (4E x E), b_t1, W_t2 (E x 4E), b_t2
//   block          conv1, norm1, conv2, norm2, film, residual (dse/models/conv_unet_block.hpp)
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
// buffer from the heap for large operands, as it does for every dynamic-size product). A workspace
// keeps every activation (dse/models/conv_unet_workspace.hpp).

#include <algorithm>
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
#include "dse/models/conv_unet_architecture.hpp"
#include "dse/models/conv_unet_block.hpp"
#include "dse/models/conv_unet_upsample.hpp"
#include "dse/models/conv_unet_workspace.hpp"
#include "dse/models/denoiser_base.hpp"
#include "dse/models/layers/conv1d.hpp"
#include "dse/models/layers/group_norm.hpp"
#include "dse/models/layers/linear_layout.hpp"
#include "dse/models/layers/mish.hpp"
#include "dse/models/layers/time_embedding.hpp"
#include "dse/models/layers/time_mlp.hpp"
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

  using Workspace = ConvUnetWorkspace<Scalar>;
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
      const Norm n{c, a.groups, gamma, gamma + c};
      norms_.push_back(n);
      return n;
    };
    Source current{Source::kActions, 0};  // the signal the next layer reads, in forward order
    const auto block = [&](Index cin, Index cout, Index length) {
      blocks_.push_back(ResidualBlock::layOut(cin, cout, length, k, a.conditionDim(), current, linear, norm));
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
    const auto signal = [&](Index length, Index c) {
      scratch_.signal_per_sample = std::max(scratch_.signal_per_sample, length * c);
    };
    const auto conv = [&](Index out_length, Index kernel, Index cin) {
      scratch_.columns_per_sample = std::max(scratch_.columns_per_sample, out_length * kernel * cin);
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
      toSignal(cotangent, s0, n, scratch_.gradientSlot(ws, 0, s0));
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
    toSignal(d_eps, 0, samples, scratch_.gradientSlot(ws, 0, 0));
    backward(0, samples, g, ws);
    // m = Mish(g), g = [W_t2 Mish(pre) + b_t2, o], pre = W_t1 emb + b_t1.
    mishBackward<Scalar>(ws.global.topRows(samples), d_condition);
    timeMlpBackward<Scalar>(params_.data(), time1_, time2_, ws.embedding.topRows(samples), ws.time_pre.topRows(samples),
                            ws.time_hidden.topRows(samples), d_condition.leftCols(architecture_.time_embedding),
                            ws.d_time.topRows(samples), g, &mishBackward<Scalar>);
  }

 private:
  using Base::architecture_, Base::params_, Base::weight, Base::bias, Base::gradWeight, Base::gradBias;
  friend Base;
  // A dense layer or convolution (in = k cin); an identity residual is absent (dse/models/layers/linear_layout.hpp).
  using Linear = LinearLayer;
  using Norm = ConvUnetNorm;
  using Source = ConvUnetSource;
  using ResidualBlock = ConvUnetBlock<Scalar>;
  using Upsample = ConvUnetUpsample<Scalar>;
  struct UniformRange {
    Index begin, end, fan_in;
  };

  // Sizes ws for `samples` samples and `condition_rows` rows of time embedding; with `gradients`
  // also the reverse-mode buffers.
  void prepare(Workspace& ws, Index samples, Index condition_rows, bool gradients) const {
    ws.blocks.resize(blocks_.size());
    for (std::size_t i = 0; i < blocks_.size(); ++i) blocks_[i].prepare(ws.blocks[i], samples);
    ws.prepare(architecture_, scratch_, samples, condition_rows, gradients);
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

  // The forward pass of samples s0 .. s0+n, whose signal is in ws.input and condition in
  // ws.condition; leaves every activation in ws and eps as a signal in ws.output.
  void forward(Index s0, Index n, Workspace& ws) const {
    const ConvUnetArchitecture& a = architecture_;
    const Index levels = a.levels;
    std::size_t b = 0;  // the next block
    const auto run = [&] {
      blocks_[b].forward(params_.data(), scratch_, scratch_.sourceRows(ws, blocks_[b].input, s0, n, blocks_[b].length),
                         s0, n, ws, b);
      ++b;
    };
    for (Index l = 0; l < levels; ++l) {
      run();
      run();
      if (l + 1 < levels) {
        const auto level = static_cast<std::size_t>(l);
        const Index length = a.levelLength(l);
        conv1d<Scalar>(scratch_.signalRows(ws.blocks[b - 1].out, s0, n, length), n, length, kDownsample,
                       weight(down_[level]), bias(down_[level]),
                       scratch_.columnsOf(ws.columns, s0, n, length / 2, 3 * a.levelChannels(l)),
                       scratch_.signalRows(ws.downsampled[level], s0, n, length / 2));
      }
    }
    run();
    run();
    for (std::size_t u = 0; u < up_.size(); ++u) {
      const Index l = levels - 1 - static_cast<Index>(u), length = a.levelLength(l), c = a.levelChannels(l);
      auto cat = scratch_.signalRows(ws.concatenated[u], s0, n, length);
      cat.leftCols(c) = scratch_.sourceRows(ws, up_[u].concat_left, s0, n, length);
      cat.rightCols(c) = scratch_.signalRows(ws.blocks[skipBlock(l)].out, s0, n, length);
      run();
      run();
      up_[u].forward(params_.data(), scratch_, s0, n, ws, u);
    }
    DSE_ASSERT(b == blocks_.size());
    // Final layers.
    const Index h = a.horizon;
    auto normed = scratch_.signalRows(ws.final_normed, s0, n, h);
    conv1d<Scalar>(scratch_.sourceRows(ws, final_input_, s0, n, h), n, h, Conv1dGeometry::same(a.kernel_size),
                   weight(final_conv_), bias(final_conv_),
                   scratch_.columnsOf(ws.columns, s0, n, h, a.kernel_size * a.channels), normed);
    groupNorm<Scalar>(normed, h, a.groups, final_norm_.gammaOf(params_.data()), final_norm_.betaOf(params_.data()),
                      normed, scratch_.signalRows(ws.final_pre, s0, n, h), ws.final_rstd.middleRows(s0, n));
    mish<Scalar>(scratch_.signalRows(ws.final_pre, s0, n, h), scratch_.signalRows(ws.final_act, s0, n, h));
    auto out = scratch_.signalRows(ws.output, s0, n, h);
    out.noalias() = scratch_.signalRows(ws.final_act, s0, n, h) * weight(output_).transpose();
    out.rowwise() += bias(output_);
  }

  // skip_l: the output of level l's second block.
  static std::size_t skipBlock(Index level) { return static_cast<std::size_t>(2 * level + 1); }

  // Reverse mode of forward(s0, n) for dL/d eps as a signal in gradient slot 0; returns dL/d a_t as
  // a signal (in a gradient slot). With `grad`, adds every parameter gradient except the time
  // MLP's to it and dL/dm to ws.d_condition.
  Scalar* backward(Index s0, Index n, Scalar* grad, Workspace& ws) const {
    const ConvUnetArchitecture& a = architecture_;
    const Index levels = a.levels, h = a.horizon, c0 = a.channels, k = a.kernel_size;
    // Final layers.
    {
      const auto d_eps = scratch_.gradientSignal(ws, 0, s0, n, h, a.dof);
      auto d_act = scratch_.gradientSignal(ws, 1, s0, n, h, c0);
      if (grad) {
        gradWeight(grad, output_).noalias() += d_eps.transpose() * scratch_.signalRows(ws.final_act, s0, n, h);
        gradBias(grad, output_) += d_eps.colwise().sum();
      }
      d_act.noalias() = d_eps * weight(output_);
      mishBackward<Scalar>(scratch_.signalRows(ws.final_pre, s0, n, h), d_act);
      final_norm_.backward(params_.data(), scratch_.signalRows(ws.final_normed, s0, n, h),
                           ws.final_rstd.middleRows(s0, n), h, grad, d_act);
      const auto geometry = Conv1dGeometry::same(k);
      if (grad)
        conv1dParameterGradient<Scalar>(scratch_.sourceRows(ws, final_input_, s0, n, h), n, h, geometry, d_act,
                                        scratch_.columnsOf(ws.columns, s0, n, h, k * c0), gradWeight(grad, final_conv_),
                                        gradBias(grad, final_conv_));
      auto d_x = scratch_.gradientSignal(ws, 0, s0, n, h, c0);
      d_x.setZero();
      conv1dInputGradient<Scalar>(d_act, n, h, geometry, weight(final_conv_),
                                  scratch_.columnsOf(ws.d_columns, s0, n, h, k * c0), d_x);
    }
    int cur = 0;  // the gradient slot holding dL/d(the current signal)
    std::size_t b = blocks_.size();
    // Block b-1 from slot cur to the other slot.
    const auto run = [&] {
      const ResidualBlock& rb = blocks_[--b];
      rb.backward(params_.data(), scratch_, scratch_.sourceRows(ws, rb.input, s0, n, rb.length),
                  scratch_.gradientSignal(ws, cur, s0, n, rb.length, rb.out_channels),
                  scratch_.gradientSignal(ws, 1 - cur, s0, n, rb.length, rb.in_channels), s0, n, grad, ws, b);
      cur = 1 - cur;
    };
    for (std::size_t u = up_.size(); u-- > 0;) {
      const Index l = levels - 1 - static_cast<Index>(u), length = a.levelLength(l), c = a.levelChannels(l);
      up_[u].backward(params_.data(), scratch_, s0, n, grad, cur, ws);
      cur = 1 - cur;
      run();
      run();
      // Split dL/d[x, skip_l]: the skip's part waits for the down path.
      const auto d_cat = scratch_.gradientSignal(ws, cur, s0, n, length, 2 * c);
      scratch_.signalRows(ws.d_skip[static_cast<std::size_t>(l)], s0, n, length) = d_cat.rightCols(c);
      scratch_.gradientSignal(ws, 1 - cur, s0, n, length, c) = d_cat.leftCols(c);
      cur = 1 - cur;
    }
    run();
    run();
    for (Index l = levels - 1; l >= 0; --l) {
      const Index length = a.levelLength(l), c = a.levelChannels(l);
      if (l + 1 < levels) {
        const Linear& down = down_[static_cast<std::size_t>(l)];
        const auto d_y = scratch_.gradientSignal(ws, cur, s0, n, length / 2, c);
        const auto x = scratch_.signalRows(ws.blocks[skipBlock(l)].out, s0, n, length);
        if (grad)
          conv1dParameterGradient<Scalar>(x, n, length, kDownsample, d_y,
                                          scratch_.columnsOf(ws.columns, s0, n, length / 2, 3 * c),
                                          gradWeight(grad, down), gradBias(grad, down));
        auto d_x = scratch_.gradientSignal(ws, 1 - cur, s0, n, length, c);
        d_x.setZero();
        conv1dInputGradient<Scalar>(d_y, n, length, kDownsample, weight(down),
                                    scratch_.columnsOf(ws.d_columns, s0, n, length / 2, 3 * c), d_x);
        cur = 1 - cur;
      }
      if (l >= 1)
        scratch_.gradientSignal(ws, cur, s0, n, length, c) +=
            scratch_.signalRows(ws.d_skip[static_cast<std::size_t>(l)], s0, n, length);
      run();
      run();
    }
    DSE_ASSERT(b == 0);
    return scratch_.gradientSlot(ws, cur, s0);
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
  ConvUnetScratch scratch_;  // the workspace's per-sample stretches, fixed by the architecture
};

static_assert(DifferentiableScoreModel<ConvUnetDenoiser<float>>);
static_assert(DifferentiableScoreModel<ConvUnetDenoiser<double>>);
static_assert(TrainableModel<ConvUnetDenoiser<float>>);
static_assert(TrainableModel<ConvUnetDenoiser<double>>);

}  // namespace dse
