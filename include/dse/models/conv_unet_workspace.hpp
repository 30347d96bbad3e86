#pragma once
// ConvUnetDenoiser's Workspace (dse/models/conv_unet_denoiser.hpp) and the views of the signals in
// it: the scratch of one evaluation, owned by the caller (Pinocchio's Data). Contents are
// unspecified between calls, except that trainingBackward reads what the last trainingForward left.
// Signals have one row per (sample, position); per-sample quantities one row per sample. Every call
// keeps all activations, seven signals of a block's output size per block, because the reverse
// mode reads them.

#include <array>
#include <cstddef>
#include <vector>

#include <Eigen/Core>

#include "dse/assert.hpp"
#include "dse/batch.hpp"
#include "dse/models/conv_unet_architecture.hpp"

namespace dse {

// Where a layer's input signal lives in the workspace: a_t, a block's output, a Down, concat or
// Up output (index: of the block, level or up stage).
struct ConvUnetSource {
  enum Kind { kActions, kBlock, kDownsampled, kConcatenated, kUpsampled } kind = kActions;
  std::size_t index = 0;
};

template <class Scalar>
struct ConvUnetWorkspace;

// The views of samples s0 .. s0+n in a workspace's signals and flat scratch. The flat scratch
// (columns, d_columns, gradients) gives every sample a fixed stretch, the largest im2col and the
// largest signal of the network, so that chunks of samples never overlap.
struct ConvUnetScratch {
  Index signal_per_sample = 0;   // stretch of a gradient slot per sample
  Index columns_per_sample = 0;  // stretch of the im2col scratch per sample

  template <class Scalar>
  using SignalMap = Eigen::Map<Batch<Scalar>>;

  // Samples s0 .. s0+n of a signal buffer with `length` rows per sample.
  template <class Scalar>
  static auto signalRows(Batch<Scalar>& m, Index s0, Index n, Index length) {
    return m.middleRows(s0 * length, n * length);
  }

  // The buffer holding a source signal.
  template <class Scalar>
  static Batch<Scalar>& buffer(ConvUnetWorkspace<Scalar>& ws, const ConvUnetSource& source) {
    switch (source.kind) {
      case ConvUnetSource::kBlock:
        return ws.blocks[source.index].out;
      case ConvUnetSource::kDownsampled:
        return ws.downsampled[source.index];
      case ConvUnetSource::kConcatenated:
        return ws.concatenated[source.index];
      case ConvUnetSource::kUpsampled:
        return ws.upsampled[source.index];
      case ConvUnetSource::kActions:
        break;
    }
    return ws.input;
  }
  // Samples s0 .. s0+n of a source signal of `length` positions.
  template <class Scalar>
  static auto sourceRows(ConvUnetWorkspace<Scalar>& ws, const ConvUnetSource& source, Index s0, Index n, Index length) {
    return signalRows(buffer(ws, source), s0, n, length);
  }

  // Samples s0 .. s0+n of gradient slot `slot` as an (n length) x channels signal.
  template <class Scalar>
  SignalMap<Scalar> gradientSignal(ConvUnetWorkspace<Scalar>& ws, int slot, Index s0, Index n, Index length,
                                   Index channels) const {
    DSE_ASSERT(length * channels <= signal_per_sample);
    return SignalMap<Scalar>(gradientSlot(ws, slot, s0), n * length, channels);
  }
  template <class Scalar>
  Scalar* gradientSlot(ConvUnetWorkspace<Scalar>& ws, int slot, Index s0) const {
    return ws.gradients[static_cast<std::size_t>(slot)].data() + s0 * signal_per_sample;
  }
  // Samples s0 .. s0+n of an im2col scratch as an (n out_length) x width matrix.
  template <class Scalar>
  SignalMap<Scalar> columnsOf(Vector<Scalar>& scratch, Index s0, Index n, Index out_length, Index width) const {
    DSE_ASSERT(out_length * width <= columns_per_sample);
    return SignalMap<Scalar>(scratch.data() + s0 * columns_per_sample, n * out_length, width);
  }
};

template <class Scalar>
struct ConvUnetWorkspace {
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

  // Sizes every buffer but the blocks' (ConvUnetBlock::prepare) for `samples` samples and
  // `condition_rows` rows of time embedding; with `with_gradients` also the reverse-mode buffers.
  void prepare(const ConvUnetArchitecture& a, const ConvUnetScratch& scratch, Index samples, Index condition_rows,
               bool with_gradients) {
    const Index levels = a.levels, groups = a.groups, e = a.time_embedding;
    const auto stages = static_cast<std::size_t>(levels - 1);
    downsampled.resize(stages);
    concatenated.resize(stages);
    upsampled.resize(stages);
    for (Index l = 0; l + 1 < levels; ++l)
      growBatch(downsampled[static_cast<std::size_t>(l)], samples * a.levelLength(l + 1), a.levelChannels(l));
    for (std::size_t u = 0; u < stages; ++u) {
      const Index l = levels - 1 - static_cast<Index>(u);
      growBatch(concatenated[u], samples * a.levelLength(l), 2 * a.levelChannels(l));
      growBatch(upsampled[u], samples * a.levelLength(l - 1), a.levelChannels(l - 1));
    }
    const Index signal_rows = samples * a.horizon;
    growBatch(input, signal_rows, a.dof);
    for (Batch<Scalar>* m : {&final_normed, &final_pre, &final_act}) growBatch(*m, signal_rows, a.channels);
    growBatch(final_rstd, samples, groups);
    growBatch(output, signal_rows, a.dof);
    growBatch(embedding, condition_rows, e);
    growBatch(time_pre, condition_rows, a.timeHidden());
    growBatch(time_hidden, condition_rows, a.timeHidden());
    growBatch(time_feature, condition_rows, e);
    growBatch(global, samples, a.conditionDim());
    growBatch(condition, samples, a.conditionDim());
    growVector(columns, samples * scratch.columns_per_sample);
    if (with_gradients) {
      growVector(d_columns, samples * scratch.columns_per_sample);
      for (Vector<Scalar>& v : gradients) growVector(v, samples * scratch.signal_per_sample);
      d_skip.resize(static_cast<std::size_t>(levels));
      for (Index l = 1; l < levels; ++l)
        growBatch(d_skip[static_cast<std::size_t>(l)], samples * a.levelLength(l), a.levelChannels(l));
      growBatch(d_film, samples, 2 * a.levelChannels(levels - 1));
      growBatch(d_condition, samples, a.conditionDim());
      growBatch(d_time, samples, a.timeHidden());
    }
  }
};

}  // namespace dse
