#pragma once
// The hyper-parameters of a ConvUnetDenoiser (dse/models/conv_unet_denoiser.hpp): the
// trajectory's shape, the U-Net's channels, levels and kernel, and the parameter count they give.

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

// The hyper-parameters of a ConvUnetDenoiser. The defaults (64 channels, 2 levels, kernel 5, 8
// groups) are a small Diffusion Policy U-Net (its size: docs/performance.md, "Temporal 1-D conv U-Net"); the
// data sizes have no default.
struct ConvUnetArchitecture {
  Index horizon = 0;          // H, positions of the signal: the trajectory's waypoints
  Index dof = 0;              // channels of the signal: the robot's joints
  Index observation_dim = 0;  // columns of an observation batch; 0 for an unconditional model
  Index channels = 64;        // C_0; level l has C_0 2^l channels
  Index levels = 2;           // L resolutions H, H / 2, ..., H / 2^(L-1); H divisible by 2^(L-1)
  Index kernel_size = 5;      // k, odd: the blocks' convolutions keep the length
  Index groups = 8;           // GroupNorm groups; divides channels
  Index time_embedding = 64;  // E, the size of the sinusoidal step embedding and time feature, even

  // Bounds that keep every size product inside 64 bits.
  static constexpr Index kMaxSize = Index{1} << 20;
  static constexpr Index kMaxLevels = 16;
  static constexpr Index kMaxKernel = 255;
  // Field names, in the order of hyperParameters(), for messages and the policy file.
  static constexpr std::array<std::string_view, 8> kFieldNames{
      "horizon", "dof", "observation_dim", "channels", "levels", "kernel_size", "groups", "time_embedding"};
  // The architecture tag of the policy file (dse/persistence/policy_file.hpp) and of printing.
  static constexpr std::string_view kTag = "conv_unet1d";

  [[nodiscard]] Index actionDim() const { return horizon * dof; }
  [[nodiscard]] Index conditionDim() const { return time_embedding + observation_dim; }
  [[nodiscard]] Index timeHidden() const { return 4 * time_embedding; }
  [[nodiscard]] Index levelChannels(Index level) const { return channels << level; }
  [[nodiscard]] Index levelLength(Index level) const { return horizon >> level; }

  // Throws InvalidArgument naming the first field outside its domain: horizon, dof in [1,
  // kMaxSize], observation_dim in [0, kMaxSize], channels in [1, kMaxSize], levels in [1,
  // kMaxLevels] with channels 2^(levels-1) <= kMaxSize and horizon divisible by 2^(levels-1),
  // kernel_size odd in [1, kMaxKernel], groups in [1, channels] dividing channels, time_embedding
  // even in [2, kMaxSize].
  void validate() const {
    constexpr const char* kWho = "ConvUnetArchitecture";
    detail::checkHyperParameterRanges<8>(kWho, kFieldNames, hyperParameters(),
                                         {{{1, kMaxSize},
                                           {1, kMaxSize},
                                           {0, kMaxSize},
                                           {1, kMaxSize},
                                           {1, kMaxLevels},
                                           {1, kMaxKernel},
                                           {1, std::max<Index>(channels, 1)},
                                           {2, kMaxSize}}});
    const Index factor = Index{1} << (levels - 1);
    if (channels > kMaxSize / factor)
      throw InvalidArgument(formatMessage(kWho, ": channels = ", channels, " at levels = ", levels, " gives ", channels,
                                          " * 2^", levels - 1, " channels, above ", kMaxSize));
    if (horizon % factor != 0)
      throw InvalidArgument(formatMessage(
          kWho, ": horizon = ", horizon, " is not divisible by 2^(levels - 1) = ", factor, " (levels = ", levels, ")"));
    if (kernel_size % 2 == 0)
      throw InvalidArgument(formatMessage(kWho, ": kernel_size = ", kernel_size, " is not odd"));
    if (channels % groups != 0)
      throw InvalidArgument(formatMessage(kWho, ": groups = ", groups, " does not divide channels = ", channels));
    detail::checkEvenHyperParameter(kWho, "time_embedding", time_embedding);
  }

  // P = time MLP + the blocks, Down and Up layers of every level + the final layers, as laid out
  // in the header comment. Validates first.
  [[nodiscard]] Index numParameters() const {
    validate();
    const Index k = kernel_size, e = time_embedding, g = conditionDim();
    const auto block = [&](Index cin, Index cout) {
      return cout * (k * cin + 1) + 2 * cout + cout * (k * cout + 1) + 2 * cout + 2 * cout * (g + 1) +
             (cin != cout ? cout * (cin + 1) : 0);
    };
    Index total = 4 * e * (e + 1) + e * (4 * e + 1);
    for (Index l = 0; l < levels; ++l) {
      const Index c = levelChannels(l);
      total += block(l == 0 ? dof : levelChannels(l - 1), c) + block(c, c);
      if (l + 1 < levels) total += c * (3 * c + 1);
    }
    total += 2 * block(levelChannels(levels - 1), levelChannels(levels - 1));
    for (Index l = levels - 1; l >= 1; --l) {
      const Index c = levelChannels(l - 1);
      total += block(2 * levelChannels(l), c) + block(c, c) + 4 * c * c + c;
    }
    return total + channels * (k * channels + 1) + 2 * channels + dof * (channels + 1);
  }

  [[nodiscard]] std::vector<std::int64_t> hyperParameters() const {
    return {horizon, dof, observation_dim, channels, levels, kernel_size, groups, time_embedding};
  }

  // The inverse of hyperParameters(); InvalidArgument for a wrong count or an invalid value.
  static ConvUnetArchitecture fromHyperParameters(std::span<const std::int64_t> values) {
    return architectureFromHyperParameters<ConvUnetArchitecture>("ConvUnetArchitecture", values);
  }

  friend bool operator==(const ConvUnetArchitecture&, const ConvUnetArchitecture&) = default;
};

}  // namespace dse
