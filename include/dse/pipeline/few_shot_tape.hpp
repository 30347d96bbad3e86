#pragma once
// The noise tapes of a few-shot experiment, one purpose each: every tape's seed is a function of the
// experiment's seed (FewShotOptions::seed), its purpose and a part (a fold, a draw, an oracle), so a
// result is a deterministic function of its inputs and each purpose has tapes of its own (parts
// below 10,000).

#include <cstdint>

namespace dse {

// The purposes of the noise tapes, each seeded apart (fewShotTapeSeed).
enum class FewShotTape : std::uint64_t {
  kVanillaSearch = 1,
  kDseSearch,
  kBoundSearch,
  kRescore,  // the searches' costs again, at the weights found
  kScore,    // every method's scoring rollouts
  kReplay,   // rollouts from the demonstrations' own starts (the MSE)
  kPriorScore,
  kStepScore,    // the fine-tuned policy's step-count search (dse/pipeline/few_shot_members.hpp)
  kMemberCheck,  // DSE's weights against its member alone
  kOracleSearch,
};

// The tape seed of `purpose`, part `part` (a fold of the held-out search), for options.seed `seed`.
[[nodiscard]] inline std::uint64_t fewShotTapeSeed(std::uint64_t seed, FewShotTape purpose, std::uint64_t part = 0) {
  return seed * 1'000'000 + static_cast<std::uint64_t>(purpose) * 10'000 + part;
}

}  // namespace dse
