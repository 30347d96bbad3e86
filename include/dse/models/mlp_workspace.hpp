#pragma once
// MlpDenoiser's Workspace and Linearization (dse/models/mlp_denoiser.hpp). The workspace is the
// scratch of one evaluation, owned by the caller (Pinocchio's Data); its contents are unspecified
// between calls, except that trainingBackward reads what the last trainingForward left.

#include <array>
#include <vector>

#include "dse/batch.hpp"
#include "dse/models/layers/packed_weights.hpp"

namespace dse {

template <class Scalar>
struct MlpWorkspace {
  std::vector<Batch<Scalar>> hidden;   // h_1 .. h_depth, rows x width
  std::vector<Batch<Scalar>> sigmoid;  // sigmoid of the pre-activations, for backward
  std::array<Batch<Scalar>, 2> back;   // back-propagated gradients, alternating by layer
  Vector<Scalar> embedding;            // emb(t) of predictNoise / noiseVjp
  Vector<Scalar> first_bias;           // b_0 + W_0[:, emb] emb(t)
  Batch<Scalar> actions;               // trainingForward: copies of its inputs ...
  Batch<Scalar> observations;
  Batch<Scalar> embeddings;             // ... and emb(t_i) row by row
  Batch<Scalar> embedding_table;        // row t = emb(t), grown on demand
  Index training_rows = -1;             // rows of the last trainingForward, -1 if none
  PackedWeights<Scalar> activations_t;  // trainingBackward: a layer's input packed, for the weight gradient
};

// What noiseVjp needs of a forward pass: silu'(z_l) of every hidden layer, rows x width.
template <class Scalar>
struct MlpLinearization {
  std::vector<Batch<Scalar>> slopes;
  Index rows = -1;  // of the recording call, -1 if none
  int t = -1;
};

}  // namespace dse
