#pragma once
// ConvUnetUpsample: the up stage of the ConvUnetDenoiser (dse/models/conv_unet_denoiser.hpp),
// PyTorch's ConvTranspose1d(C, C, 4, stride 2, padding 1) from H_l to 2 H_l positions, its place in
// the parameter vector, and its forward and reverse passes over the signals of a range of samples.
// It is written as its two phases, so that both are products with one kernel-3 im2col of x: with
// w (C_in, C_out, 4) the transposed conv's weight,
//   Up(x)[2m]     = U_e [x[m-1], x[m]]   + b,   U_e[o] = [w[:, o, 3], w[:, o, 1]]
//   Up(x)[2m + 1] = U_o [x[m],   x[m+1]] + b,   U_o[o] = [w[:, o, 2], w[:, o, 0]]
// Parameters: [U_e; U_o] (2C x 2C), then b (C). The signals and the scratch are the
// ConvUnetWorkspace's (dse/models/conv_unet_workspace.hpp).

#include <cstddef>

#include "dse/batch.hpp"
#include "dse/models/conv_unet_workspace.hpp"
#include "dse/models/layers/conv1d.hpp"
#include "dse/models/layers/linear_layout.hpp"

namespace dse {

template <class Scalar>
struct ConvUnetUpsample {
  using SignalMap = ConvUnetScratch::SignalMap<Scalar>;

  // [U_e; U_o] (2C x 2C) at `weight`, b (C) at `bias`; `length` is its input's.
  Index channels, length, weight, bias;
  ConvUnetSource input, concat_left;  // its input; the up path's signal its stage concatenates with skip_l

  // Up stage u on samples s0 .. s0+n: its input (C channels at length H_l) to ws.upsampled[u] (2 H_l),
  // both phases from one kernel-3 im2col; the output signal viewed as (n H_l) x 2C holds the even
  // positions in its left half and the odd ones in its right half.
  void forward(const Scalar* params, const ConvUnetScratch& scratch, Index s0, Index n, ConvUnetWorkspace<Scalar>& ws,
               std::size_t u) const {
    const ConvUnetUpsample& up = *this;
    const Index c = up.channels;
    auto cols = scratch.columnsOf(ws.columns, s0, n, length, 3 * c);
    im2col<Scalar>(scratch.sourceRows(ws, up.input, s0, n, length), n, length, Conv1dGeometry::same(3), cols);
    const WeightMap<Scalar> w(params + up.weight, 2 * c, 2 * c);
    const BiasMap<Scalar> b(params + up.bias, c);
    SignalMap out(ws.upsampled[u].data() + s0 * 2 * length * c, n * length, 2 * c);
    out.leftCols(c).noalias() = cols.leftCols(2 * c) * w.topRows(c).transpose();
    out.rightCols(c).noalias() = cols.rightCols(2 * c) * w.bottomRows(c).transpose();
    out.leftCols(c).rowwise() += b;
    out.rightCols(c).rowwise() += b;
  }

  // Reverse mode of forward from gradient slot `from` to the other slot; with `grad` adds the
  // stage's parameter gradients.
  void backward(const Scalar* params, const ConvUnetScratch& scratch, Index s0, Index n, Scalar* grad, int from,
                ConvUnetWorkspace<Scalar>& ws) const {
    const ConvUnetUpsample& up = *this;
    const Index c = up.channels;
    const SignalMap d_out(scratch.gradientSlot(ws, from, s0), n * length, 2 * c);  // even | odd positions
    const auto d_even = d_out.leftCols(c);
    const auto d_odd = d_out.rightCols(c);
    const WeightMap<Scalar> w(params + up.weight, 2 * c, 2 * c);
    const auto geometry = Conv1dGeometry::same(3);
    const auto x = scratch.sourceRows(ws, up.input, s0, n, length);
    if (grad) {
      auto cols = scratch.columnsOf(ws.columns, s0, n, length, 3 * c);
      im2col<Scalar>(x, n, length, geometry, cols);
      MutableWeightMap<Scalar> gw(grad + up.weight, 2 * c, 2 * c);
      gw.topRows(c).noalias() += d_even.transpose() * cols.leftCols(2 * c);
      gw.bottomRows(c).noalias() += d_odd.transpose() * cols.rightCols(2 * c);
      MutableBiasMap<Scalar> gb(grad + up.bias, c);
      gb += d_even.colwise().sum() + d_odd.colwise().sum();
    }
    auto d_cols = scratch.columnsOf(ws.d_columns, s0, n, length, 3 * c);
    d_cols.leftCols(2 * c).noalias() = d_even * w.topRows(c);
    d_cols.rightCols(c).setZero();
    d_cols.rightCols(2 * c).noalias() += d_odd * w.bottomRows(c);
    auto d_x = scratch.gradientSignal(ws, 1 - from, s0, n, length, c);
    d_x.setZero();
    col2imAdd<Scalar>(d_cols, n, length, geometry, d_x);
  }
};

}  // namespace dse
