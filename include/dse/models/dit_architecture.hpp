#pragma once
// The hyper-parameters of a DitDenoiser (dse/models/dit_denoiser.hpp): the trajectory's shape, the
// transformer's width and depth, and the parameter count they give.

#include <algorithm>
#include <array>
#include <cstdint>
#include <ostream>
#include <span>
#include <string_view>
#include <vector>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/models/hyper_parameters.hpp"

namespace dse {

// The hyper-parameters of a DitDenoiser. The defaults (hidden 128, depth 4, 4 heads, MLP ratio 4,
// about 1.25 M parameters at horizon 32 x dof 7) train on two cores in minutes; the data sizes
// have no default.
struct DitArchitecture {
  Index horizon = 0;          // tokens per sample: the trajectory's waypoints
  Index dof = 0;              // entries per token: the robot's joints
  Index observation_dim = 0;  // columns of an observation batch; 0 for an unconditional model
  Index hidden = 128;         // C, the width of a token, even
  Index depth = 4;            // transformer blocks
  Index heads = 4;            // attention heads; divides hidden
  Index mlp_ratio = 4;        // the blocks' MLPs have mlp_ratio * hidden hidden units
  Index time_embedding = 64;  // E, the size of the sinusoidal step embedding, even

  // Bounds that keep every size product inside 64 bits.
  static constexpr Index kMaxSize = Index{1} << 20;
  static constexpr Index kMaxDepth = 1024;
  static constexpr Index kMaxMlpRatio = 64;
  // Field names, in the order of hyperParameters(), for messages and the policy file.
  static constexpr std::array<std::string_view, 8> kFieldNames{"horizon", "dof",   "observation_dim", "hidden",
                                                               "depth",   "heads", "mlp_ratio",       "time_embedding"};
  // The architecture tag of the policy file (dse/persistence/policy_file.hpp) and of printing.
  static constexpr std::string_view kTag = "dit";

  [[nodiscard]] Index actionDim() const { return horizon * dof; }
  [[nodiscard]] Index headDim() const { return hidden / heads; }
  [[nodiscard]] Index mlpWidth() const { return mlp_ratio * hidden; }

  // Throws InvalidArgument naming the first field outside its domain: horizon, dof in
  // [1, kMaxSize], observation_dim in [0, kMaxSize], hidden even in [2, kMaxSize], depth in
  // [1, kMaxDepth], heads in [1, hidden] dividing hidden, mlp_ratio in [1, kMaxMlpRatio],
  // time_embedding even in [2, kMaxSize].
  void validate() const {
    constexpr const char* kWho = "DitArchitecture";
    detail::checkHyperParameterRanges<8>(kWho, kFieldNames, hyperParameters(),
                                         {{{1, kMaxSize},
                                           {1, kMaxSize},
                                           {0, kMaxSize},
                                           {2, kMaxSize},
                                           {1, kMaxDepth},
                                           {1, std::max<Index>(hidden, 1)},
                                           {1, kMaxMlpRatio},
                                           {2, kMaxSize}}});
    detail::checkEvenHyperParameter(kWho, "hidden", hidden);
    if (hidden % heads != 0)
      throw InvalidArgument(formatMessage(kWho, ": heads = ", heads, " does not divide hidden = ", hidden));
    detail::checkEvenHyperParameter(kWho, "time_embedding", time_embedding);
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
    return architectureFromHyperParameters<DitArchitecture>("DitArchitecture", values);
  }

  friend bool operator==(const DitArchitecture&, const DitArchitecture&) = default;
};

}  // namespace dse
