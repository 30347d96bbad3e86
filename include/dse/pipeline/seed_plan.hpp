#pragma once
// The seeds of the few-shot experiments' generated sets and trainings (tools/few_shot), one
// range per purpose, so that no two sets share a trajectory and no two trainings a stream: for any
// seed in [1, kMaxSeed], skill index in [0, kMaxSkills), prior index in [0, kMaxSkills),
// demonstration count in [1, kMaxDemos] and floor draw in [0, kMaxDraws), the seeds of different
// purposes, or of one purpose with different arguments, differ. The prior library's own sets and
// trainings use [1000, 2000) (library seed 1, dse/pipeline/prior_library.hpp), below every range here.

#include <cstdint>

#include "dse/error.hpp"
#include "dse/pipeline/few_shot_tape.hpp"

namespace dse {

struct FewShotSeedPlan {
  static constexpr std::uint64_t kMaxSeed = 1000, kMaxSkills = 100, kMaxDemos = 1000, kMaxDraws = 100;

  // Generated sets: a seed's demonstrations of a skill (every count takes the first of them), the
  // skill's reference set, its fresh sets (draw 0's starts condition the scoring rollouts; each is
  // a draw of the floor), a seed's oracle set (FewShotExperiment's oracles; every size takes the
  // first of it), and a prior's held-out and fresh sets for its quality gate.
  [[nodiscard]] static std::uint64_t demos(std::uint64_t skill, std::uint64_t seed) {
    return 10'000'000 + check(seed, 1, kMaxSeed, "seed") * kMaxSkills + check(skill, 0, kMaxSkills - 1, "skill");
  }
  [[nodiscard]] static std::uint64_t reference(std::uint64_t skill) {
    return 20'000'000 + check(skill, 0, kMaxSkills - 1, "skill");
  }
  [[nodiscard]] static std::uint64_t fresh(std::uint64_t skill, std::uint64_t draw) {
    return 30'000'000 + check(draw, 0, kMaxDraws - 1, "draw") * kMaxSkills + check(skill, 0, kMaxSkills - 1, "skill");
  }
  [[nodiscard]] static std::uint64_t oracle(std::uint64_t skill, std::uint64_t seed) {
    return 60'000'000 + check(seed, 1, kMaxSeed, "seed") * kMaxSkills + check(skill, 0, kMaxSkills - 1, "skill");
  }
  [[nodiscard]] static std::uint64_t priorReference(std::uint64_t prior) {
    return 40'000'000 + check(prior, 0, kMaxSkills - 1, "prior");
  }
  [[nodiscard]] static std::uint64_t priorFresh(std::uint64_t prior) {
    return 50'000'000 + check(prior, 0, kMaxSkills - 1, "prior");
  }
  // The few-shot trainings of (skill, count, seed), and the experiment's noise tapes
  // (FewShotOptions::seed; the tapes' own seeds are fewShotTapeSeed of it).
  [[nodiscard]] static std::uint64_t training(std::uint64_t skill, std::uint64_t count, std::uint64_t seed) {
    return 100'000'000 + cell(skill, count, seed);
  }
  [[nodiscard]] static std::uint64_t experiment(std::uint64_t skill, std::uint64_t count, std::uint64_t seed) {
    return 300'000'000 + cell(skill, count, seed);
  }

  // Noise tapes drawn outside an experiment's run, from an experiment's seed: a prior's quality-gate
  // rollouts (the score's tape, part the prior's index) and the reference's held-out objective of
  // few_shot --diagnose-objective (the score's tape, part 77: clear of the cell's own parts).
  [[nodiscard]] static std::uint64_t priorGateTape(std::uint64_t experiment_seed, std::uint64_t prior) {
    return fewShotTapeSeed(experiment_seed, FewShotTape::kScore, check(prior, 0, kMaxSkills - 1, "prior"));
  }
  [[nodiscard]] static std::uint64_t objectiveDiagnosisTape(std::uint64_t experiment_seed) {
    return fewShotTapeSeed(experiment_seed, FewShotTape::kScore, 77);
  }

 private:
  static std::uint64_t cell(std::uint64_t skill, std::uint64_t count, std::uint64_t seed) {
    return ((check(seed, 1, kMaxSeed, "seed") - 1) * kMaxSkills + check(skill, 0, kMaxSkills - 1, "skill")) *
               kMaxDemos +
           check(count, 1, kMaxDemos, "demonstration count") - 1;
  }
  static std::uint64_t check(std::uint64_t value, std::uint64_t lo, std::uint64_t hi, const char* what) {
    if (value < lo || value > hi)
      throw InvalidArgument(formatMessage("FewShotSeedPlan: ", what, " ", value, " is outside [", lo, ", ", hi, "]"));
    return value;
  }
};

}  // namespace dse
