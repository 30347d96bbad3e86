#pragma once
// The weight matrices of an MLP (dse/models/mlp_denoiser.hpp) packed for its products
// (packed_weights.hpp): the first layer by input block (actions, time embedding, observations),
// then layers 1 .. depth; and transposed for the reverse passes, back[l] = W_l^T for l >= 1 and
// first_actions_back = W_0[:, actions]^T (the noise VJP's: a training step needs no gradient in
// the inputs).

#include <vector>

#include "dse/batch.hpp"
#include "dse/models/layers/packed_weights.hpp"

namespace dse {

template <class Scalar, class Stored = Scalar>
struct PackedMlpLayers {
  PackedWeights<Scalar, Stored> first_actions, first_embedding, first_observations, first_actions_back;
  std::vector<PackedWeights<Scalar, Stored>> forward, back;  // index l in [1, depth]; entry 0 unused

  void resize(Index depth) {
    forward.resize(static_cast<std::size_t>(depth + 1));
    back.resize(static_cast<std::size_t>(depth + 1));
  }

  // Packs layer l of weight(l) (out x in), whose first layer's inputs are `actions` entries, then
  // `embedding`, then the observations; first_actions_back only `with_input_back`.
  template <class WeightOf>
  void packLayer(Index l, Index actions, Index embedding, bool with_input_back, const WeightOf& weight) {
    if (l == 0) {
      const auto w0 = weight(0);
      first_actions.pack(w0.leftCols(actions));
      first_embedding.pack(w0.middleCols(actions, embedding));
      first_observations.pack(w0.rightCols(w0.cols() - actions - embedding));
      if (with_input_back) first_actions_back.pack(w0.leftCols(actions).transpose());
    } else {
      forward[static_cast<std::size_t>(l)].pack(weight(l));
      back[static_cast<std::size_t>(l)].pack(weight(l).transpose());
    }
  }
};

}  // namespace dse
