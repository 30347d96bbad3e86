#pragma once
// The adaptive layer norm of DiT's blocks (Peebles & Xie 2023, adaLN-Zero): per sample b, a
// modulation row holds shifts, scales and gates of C entries each, broadcast over the sample's
// `horizon` tokens (consecutive rows of a tokens x C batch):
//
//   modulate:  u_b = LN(x)_b (1 + sc_b) + sh_b          addGated:  x_b += g_b * branch_b
//
// and their reverse modes. Samples s0 .. s0+n are processed; offsets into the modulation row
// (`shift`, `gate`) are in entries. Thread-safe: const functions of their arguments.

#include "dse/batch.hpp"

namespace dse {

struct AdaLnModulation {
  Index horizon = 0;  // tokens per sample
  Index hidden = 0;   // C, entries per token

  // out_b = normed_b (1 + mod_b[shift + C .. shift + 2C)) + mod_b[shift .. shift + C) per sample b.
  template <class Scalar>
  void modulate(const Batch<Scalar>& normed, const Batch<Scalar>& modulation, Index shift, Index s0, Index n,
                Batch<Scalar>& out) const {
    const Index h = horizon, c = hidden;
    for (Index b = s0; b < s0 + n; ++b) {
      const auto sh = modulation.row(b).segment(shift, c).array();
      const auto sc = modulation.row(b).segment(shift + c, c).array() + Scalar(1);
      out.middleRows(b * h, h).array() = (normed.middleRows(b * h, h).array().rowwise() * sc).rowwise() + sh;
    }
  }

  // x_b += gate_b * branch_b per sample b, gate_b = mod_b[gate .. gate + C).
  template <class Scalar>
  void addGated(const Batch<Scalar>& branch, const Batch<Scalar>& modulation, Index gate, Index s0, Index n,
                Batch<Scalar>& x) const {
    const Index h = horizon, c = hidden;
    for (Index b = s0; b < s0 + n; ++b)
      x.middleRows(b * h, h).array() +=
          branch.middleRows(b * h, h).array().rowwise() * modulation.row(b).segment(gate, c).array();
  }

  // Reverse mode of the modulation u_b = n_b (1 + sc_b) + sh_b for samples s0 .. s0+n: with `grad`
  // writes d sh_b, d sc_b into d_mod; then du <- du (1 + sc_b), the gradient of n.
  template <class Scalar>
  void modulateBackward(const Batch<Scalar>& normed, const Batch<Scalar>& modulation, Index shift, Index s0, Index n,
                        bool grad, Batch<Scalar>& d_mod, Index d_shift, Batch<Scalar>& du) const {
    const Index h = horizon, c = hidden;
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
  template <class Scalar>
  void gatedBackward(const Batch<Scalar>& branch, const Batch<Scalar>& modulation, Index gate, Index s0, Index n,
                     bool grad, const Batch<Scalar>& dx, Batch<Scalar>& d_mod, Batch<Scalar>& d_branch) const {
    const Index h = horizon, c = hidden;
    for (Index b = s0; b < s0 + n; ++b) {
      const auto dxb = dx.middleRows(b * h, h);
      if (grad)
        d_mod.row(b).segment(gate, c) = (dxb.array() * branch.middleRows(b * h, h).array()).matrix().colwise().sum();
      d_branch.middleRows(b * h, h).array() = dxb.array().rowwise() * modulation.row(b).segment(gate, c).array();
    }
  }
};

}  // namespace dse
