#pragma once
// The hyper-parameters of an MlpDenoiser (dse/models/mlp_denoiser.hpp): the data sizes, the
// width and depth of the hidden layers, and the layer sizes and parameter count they give.

#include <algorithm>
#include <array>
#include <cstdint>
#include <span>
#include <string_view>
#include <vector>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/models/hyper_parameters.hpp"

namespace dse {

// The hyper-parameters of an MlpDenoiser. Defaults are the reference ones except the two data
// sizes, which have none.
struct MlpArchitecture {
  Index action_dim = 0;       // columns of an action batch: horizon * dof (reference 32 * 7)
  Index observation_dim = 0;  // columns of an observation batch; 0 for an unconditional model
  Index width = 256;          // hidden units per layer
  Index depth = 3;            // hidden layers; the network has depth + 1 linear layers
  Index time_embedding = 64;  // size of the sinusoidal step embedding, even

  // Bounds that keep every size product inside 64 bits.
  static constexpr Index kMaxSize = Index{1} << 24;
  static constexpr Index kMaxDepth = 1024;
  // Field names, in the order of hyperParameters(), for messages and the policy file.
  static constexpr std::array<std::string_view, 5> kFieldNames{"action_dim", "observation_dim", "width", "depth",
                                                               "time_embedding"};
  // The architecture tag of the policy file (dse/persistence/policy_file.hpp) and of printing.
  static constexpr std::string_view kTag = "mlp";

  [[nodiscard]] Index actionDim() const { return action_dim; }
  [[nodiscard]] Index inputDim() const { return action_dim + time_embedding + observation_dim; }
  [[nodiscard]] Index numLayers() const { return depth + 1; }
  [[nodiscard]] Index layerInputs(Index layer) const { return layer == 0 ? inputDim() : width; }
  [[nodiscard]] Index layerOutputs(Index layer) const { return layer == depth ? action_dim : width; }

  // Throws InvalidArgument naming the first field outside its domain: action_dim, width in
  // [1, kMaxSize], observation_dim in [0, kMaxSize], depth in [1, kMaxDepth], time_embedding even in
  // [2, kMaxSize].
  void validate() const {
    detail::checkHyperParameterRanges<5>(
        "MlpArchitecture", kFieldNames, hyperParameters(),
        {{{1, kMaxSize}, {0, kMaxSize}, {1, kMaxSize}, {1, kMaxDepth}, {2, kMaxSize}}});
    detail::checkEvenHyperParameter("MlpArchitecture", "time_embedding", time_embedding);
  }

  // P = sum over layers of out * (in + 1). Validates first.
  [[nodiscard]] Index numParameters() const {
    validate();
    Index total = 0;
    for (Index l = 0; l < numLayers(); ++l) total += layerOutputs(l) * (layerInputs(l) + 1);
    return total;
  }

  [[nodiscard]] std::vector<std::int64_t> hyperParameters() const {
    return {action_dim, observation_dim, width, depth, time_embedding};
  }

  // The inverse of hyperParameters(); InvalidArgument for a wrong count or an invalid value.
  static MlpArchitecture fromHyperParameters(std::span<const std::int64_t> values) {
    return architectureFromHyperParameters<MlpArchitecture>("MlpArchitecture", values);
  }

  friend bool operator==(const MlpArchitecture&, const MlpArchitecture&) = default;
};

}  // namespace dse
