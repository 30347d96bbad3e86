#pragma once
// The policy the crash-safety tests write and check: seeded, of a chosen width so a save can be
// made large (width 512: about 1.3 MB) or small.

#include <cstdint>

#include "dse/data/normalizer.hpp"
#include "dse/diffusion/noise_schedule.hpp"
#include "dse/models/diffusion_policy.hpp"
#include "dse/models/mlp_denoiser.hpp"
#include "dse/rng.hpp"

namespace dse::test {

using CrashSafetyModel = MlpDenoiser<float>;

inline DiffusionPolicy<CrashSafetyModel> crashSafetyPolicy(std::uint64_t seed, Index width) {
  Rng rng(seed);
  return {CrashSafetyModel(MlpArchitecture{4 * 3, 3, width, 2, 8}, rng), BetaSchedule::cosine(20),
          Normalizer::identity(3), 4, 3};
}

}  // namespace dse::test
