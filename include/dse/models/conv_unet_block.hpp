#pragma once
// ConvUnetBlock: one conditional residual block of the ConvUnetDenoiser
// (dse/models/conv_unet_denoiser.hpp, Diffusion Policy's ConditionalResidualBlock1D), its place in
// the parameter vector, and its forward and reverse passes over the signals of a range of samples;
// and ConvUnetNorm, the place of a GroupNorm's affine parameters, which the blocks and the final
// layers share. With m = Mish(g) the sample's condition, on a signal x of cin channels:
//   [s f] = W_film m + b_film                                 2 cout entries, per sample
//   h     = s * Mish(GN(Conv_k(x))) + f                       FiLM, broadcast over positions
//   out   = Mish(GN(Conv_k(h))) + R(x)                        R = Conv_1 if cin != cout, else identity
// Parameters, in DP's order: conv1 W (cout x k cin), b; norm1 gamma, beta; conv2 W (cout x k cout),
// b; norm2 gamma, beta; film W (2 cout x (E + obs)), b; residual W (cout x cin), b if cin != cout.
// The signals, the condition and the scratch are the ConvUnetWorkspace's
// (dse/models/conv_unet_workspace.hpp); the activations the reverse pass reads are one of its Blocks.

#include <cstddef>
#include <type_traits>

#include "dse/batch.hpp"
#include "dse/models/conv_unet_workspace.hpp"
#include "dse/models/layers/conv1d.hpp"
#include "dse/models/layers/group_norm.hpp"
#include "dse/models/layers/linear_layout.hpp"
#include "dse/models/layers/mish.hpp"

namespace dse {

// A GroupNorm of `channels` channels in `groups` groups: gamma at `gamma`, beta at `beta` in the
// parameter vector.
struct ConvUnetNorm {
  Index channels = 0, groups = 0, gamma = -1, beta = -1;

  // The views of gamma and beta in `params` (the parameters or a gradient of the same layout).
  template <class Scalar>
  BiasMap<Scalar> gammaOf(const Scalar* params) const {
    return BiasMap<Scalar>(params + gamma, channels);
  }
  template <class Scalar>
  BiasMap<Scalar> betaOf(const Scalar* params) const {
    return BiasMap<Scalar>(params + beta, channels);
  }
  template <class Scalar>
  MutableBiasMap<Scalar> gammaOf(Scalar* params) const {
    return MutableBiasMap<Scalar>(params + gamma, channels);
  }
  template <class Scalar>
  MutableBiasMap<Scalar> betaOf(Scalar* params) const {
    return MutableBiasMap<Scalar>(params + beta, channels);
  }

  // d = dL/dy on entry, dL/d(the normalised conv output) on return; with `grad` adds dL/dgamma,
  // dL/dbeta.
  template <class Scalar>
  void backward(const Scalar* params, std::type_identity_t<ConstBatchRef<Scalar>> xhat,
                std::type_identity_t<ConstBatchRef<Scalar>> rstd, Index length, Scalar* grad,
                std::type_identity_t<BatchRef<Scalar>> d) const {
    if (grad) groupNormAffineGradient<Scalar>(xhat, d, gammaOf(grad), betaOf(grad));
    groupNormBackward<Scalar>(xhat, rstd, length, groups, gammaOf(params), d);
  }
};

template <class Scalar>
struct ConvUnetBlock {
  Index in_channels, out_channels, length, kernel_size;
  ConvUnetSource input;  // where its input signal lives
  LinearLayer conv1;     // a convolution: in = k cin
  ConvUnetNorm norm1;
  LinearLayer conv2;
  ConvUnetNorm norm2;
  LinearLayer film;
  LinearLayer residual;  // absent for an identity residual

  // The block of cin -> cout channels on signals of `length` positions read from `input`, its
  // layers in the parameter vector's order: `linear(in, out, fan_in)` and `norm(channels)` hand out
  // the next places.
  template <class LayLinear, class LayNorm>
  static ConvUnetBlock layOut(Index cin, Index cout, Index length, Index k, Index condition_dim, ConvUnetSource input,
                              LayLinear&& linear, LayNorm&& norm) {
    ConvUnetBlock b{cin, cout, length, k, input, {}, {}, {}, {}, {}, {}};
    b.conv1 = linear(k * cin, cout, k * cin);
    b.norm1 = norm(cout);
    b.conv2 = linear(k * cout, cout, k * cout);
    b.norm2 = norm(cout);
    b.film = linear(condition_dim, 2 * cout, condition_dim);
    if (cin != cout) b.residual = linear(cin, cout, cin);
    return b;
  }

  // Sizes its activations `w` (one of the workspace's Blocks) for `samples` samples.
  void prepare(typename ConvUnetWorkspace<Scalar>::Block& w, Index samples) const {
    const Index rows = samples * length, c = out_channels;
    growBatch(w.film, samples, 2 * c);
    for (Batch<Scalar>* m : {&w.normed1, &w.pre1, &w.act1, &w.modulated, &w.normed2, &w.pre2, &w.out})
      growBatch(*m, rows, c);
    growBatch(w.rstd1, samples, norm1.groups);
    growBatch(w.rstd2, samples, norm2.groups);
  }

  // The block on the signal x of samples s0 .. s0+n; leaves its activations in ws.blocks[slot].
  void forward(const Scalar* params, const ConvUnetScratch& scratch, ConstBatchRef<Scalar> x, Index s0, Index n,
               ConvUnetWorkspace<Scalar>& ws, std::size_t slot) const {
    const ConvUnetBlock& rb = *this;
    auto& w = ws.blocks[slot];
    const Index c = rb.out_channels, k = rb.kernel_size;
    const auto geometry = Conv1dGeometry::same(k);
    auto film = w.film.middleRows(s0, n);
    film.noalias() = ws.condition.middleRows(s0, n) * weightOf(params, rb.film).transpose();
    film.rowwise() += biasOf(params, rb.film);
    // Conv -> GN -> Mish, then FiLM.
    auto normed1 = scratch.signalRows(w.normed1, s0, n, length);
    conv1d<Scalar>(x, n, length, geometry, weightOf(params, rb.conv1), biasOf(params, rb.conv1),
                   scratch.columnsOf(ws.columns, s0, n, length, k * rb.in_channels), normed1);
    groupNorm<Scalar>(normed1, length, rb.norm1.groups, rb.norm1.gammaOf(params), rb.norm1.betaOf(params), normed1,
                      scratch.signalRows(w.pre1, s0, n, length), w.rstd1.middleRows(s0, n));
    mish<Scalar>(scratch.signalRows(w.pre1, s0, n, length), scratch.signalRows(w.act1, s0, n, length));
    for (Index j = 0; j < n; ++j)
      scratch.signalRows(w.modulated, s0 + j, 1, length).array() =
          (scratch.signalRows(w.act1, s0 + j, 1, length).array().rowwise() * film.row(j).head(c).array()).rowwise() +
          film.row(j).tail(c).array();
    // Conv -> GN -> Mish, then the residual.
    auto normed2 = scratch.signalRows(w.normed2, s0, n, length);
    conv1d<Scalar>(scratch.signalRows(w.modulated, s0, n, length), n, length, geometry, weightOf(params, rb.conv2),
                   biasOf(params, rb.conv2), scratch.columnsOf(ws.columns, s0, n, length, k * c), normed2);
    groupNorm<Scalar>(normed2, length, rb.norm2.groups, rb.norm2.gammaOf(params), rb.norm2.betaOf(params), normed2,
                      scratch.signalRows(w.pre2, s0, n, length), w.rstd2.middleRows(s0, n));
    auto out = scratch.signalRows(w.out, s0, n, length);
    mish<Scalar>(scratch.signalRows(w.pre2, s0, n, length), out);
    if (!rb.residual.present()) {
      out += x;
    } else {
      out.noalias() += x * weightOf(params, rb.residual).transpose();
      out.rowwise() += biasOf(params, rb.residual);
    }
  }

  // Reverse mode of forward(..., slot) for d_out = dL/d(its output): d_in = dL/dx (overwritten);
  // with `grad` adds the block's parameter gradients and dL/dm to ws.d_condition. Uses gradient
  // slots 2 and 3.
  void backward(const Scalar* params, const ConvUnetScratch& scratch, ConstBatchRef<Scalar> x,
                ConstBatchRef<Scalar> d_out, BatchRef<Scalar> d_in, Index s0, Index n, Scalar* grad,
                ConvUnetWorkspace<Scalar>& ws, std::size_t slot) const {
    const ConvUnetBlock& rb = *this;
    auto& w = ws.blocks[slot];
    const Index c = rb.out_channels, cin = rb.in_channels, k = rb.kernel_size;
    const auto geometry = Conv1dGeometry::same(k);
    const auto film = w.film.middleRows(s0, n);
    // Through Mish(GN(conv2(.))) to dL/d modulated.
    auto d1 = scratch.gradientSignal(ws, 2, s0, n, length, c);
    d1 = d_out;
    mishBackward<Scalar>(scratch.signalRows(w.pre2, s0, n, length), d1);
    rb.norm2.backward(params, scratch.signalRows(w.normed2, s0, n, length), w.rstd2.middleRows(s0, n), length, grad,
                      d1);
    const auto modulated = scratch.signalRows(w.modulated, s0, n, length);
    if (grad)
      conv1dParameterGradient<Scalar>(modulated, n, length, geometry, d1,
                                      scratch.columnsOf(ws.columns, s0, n, length, k * c), weightOf(grad, rb.conv2),
                                      biasOf(grad, rb.conv2));
    auto d2 = scratch.gradientSignal(ws, 3, s0, n, length, c);
    d2.setZero();
    conv1dInputGradient<Scalar>(d1, n, length, geometry, weightOf(params, rb.conv2),
                                scratch.columnsOf(ws.d_columns, s0, n, length, k * c), d2);
    // FiLM: modulated = s act1 + f per sample.
    if (grad) {
      auto d_film = ws.d_film.middleRows(s0, n).leftCols(2 * c);
      for (Index j = 0; j < n; ++j) {
        const auto dj = d2.middleRows(j * length, length);
        d_film.row(j).head(c) =
            (dj.array() * scratch.signalRows(w.act1, s0 + j, 1, length).array()).matrix().colwise().sum();
        d_film.row(j).tail(c) = dj.colwise().sum();
      }
      weightOf(grad, rb.film).noalias() += d_film.transpose() * ws.condition.middleRows(s0, n);
      biasOf(grad, rb.film) += d_film.colwise().sum();
      ws.d_condition.middleRows(s0, n).noalias() += d_film * weightOf(params, rb.film);
    }
    for (Index j = 0; j < n; ++j) d2.middleRows(j * length, length).array().rowwise() *= film.row(j).head(c).array();
    // Through Mish(GN(conv1(x))) to dL/dx.
    mishBackward<Scalar>(scratch.signalRows(w.pre1, s0, n, length), d2);
    rb.norm1.backward(params, scratch.signalRows(w.normed1, s0, n, length), w.rstd1.middleRows(s0, n), length, grad,
                      d2);
    if (grad)
      conv1dParameterGradient<Scalar>(x, n, length, geometry, d2, scratch.columnsOf(ws.columns, s0, n, length, k * cin),
                                      weightOf(grad, rb.conv1), biasOf(grad, rb.conv1));
    d_in.setZero();
    conv1dInputGradient<Scalar>(d2, n, length, geometry, weightOf(params, rb.conv1),
                                scratch.columnsOf(ws.d_columns, s0, n, length, k * cin), d_in);
    // The residual.
    if (!rb.residual.present()) {
      d_in += d_out;
    } else {
      d_in.noalias() += d_out * weightOf(params, rb.residual);
      if (grad) {
        weightOf(grad, rb.residual).noalias() += d_out.transpose() * x;
        biasOf(grad, rb.residual) += d_out.colwise().sum();
      }
    }
  }
};

}  // namespace dse
