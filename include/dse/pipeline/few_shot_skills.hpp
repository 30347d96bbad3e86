#pragma once
// The novel skills of the paper's few-shot experiments (Tables II and III: SpiralX, Step and
// OscX+LineXZ simulated, SMotion and Spring hand-guided-like), their trajectories as the few-shot
// runs generate them, and how a run picks its cells from them. A skill's index in the run's list
// sets its seeds (FewShotSeedPlan), so the cells a selection keeps keep their seeds.

#include <algorithm>
#include <cstdint>
#include <filesystem>
#include <ostream>
#include <string>
#include <vector>

#include "dse/batch.hpp"
#include "dse/data/trajectory_dataset.hpp"
#include "dse/error.hpp"
#include "dse/kinematics/fr3.hpp"
#include "dse/motion/demonstration_generator.hpp"
#include "dse/motion/skill_library.hpp"
#include "dse/motion/skill_mixture.hpp"
#include "dse/persistence/trajectory_dataset_file.hpp"
#include "dse/pipeline/prior_library.hpp"
#include "dse/pipeline/seed_plan.hpp"

namespace dse {

struct FewShotSkill {
  std::string name;
  std::vector<std::string> priors;
  std::vector<Index> demo_counts;  // empty: a cell not kept (its index still sets the others' seeds)
  bool noisy = false;              // hand-guided-like demonstrations (paper Table III)
};

[[nodiscard]] inline std::vector<FewShotSkill> paperFewShotSkills() {
  const std::vector<std::string> base = PriorLibrary::baseNames();
  return {{"SpiralX", {"Line+X/+Y", "CircleX"}, {5, 15, 40}, false},
          {"Step", base, {5, 15, 40}, false},
          {"OscX+LineXZ", base, {5, 15, 40}, false},
          {"SMotion", base, {5, 15}, true},
          {"Spring", base, {5, 15}, true}};
}

[[nodiscard]] inline DemonstrationOptions fewShotDemoOptions(bool noisy, std::uint64_t seed) {
  DemonstrationOptions o;
  o.horizon = 32;
  o.seed = seed;
  if (noisy) {
    o.joint_noise = 0.002;   // rad
    o.timing_jitter = 0.15;  // relative
  }
  return o;
}

// `count` trajectories of `skill` from the FR3's ready pose, drawn with `seed`.
template <class Chain>
[[nodiscard]] TrajectoryDataset fewShotSet(const Chain& chain, const FewShotSkill& skill, Index count,
                                           std::uint64_t seed) {
  return generateDemonstrations(chain, fr3ReadyPose(), mixtureByName(skill.name), count,
                                fewShotDemoOptions(skill.noisy, seed));
}

// A skill's sets for dse-fewshot, as .npy into `dir`: seed 1's demos at the skill's largest count,
// its reference and its first fresh set (the run's skill 0's).
template <class Chain>
void writeFewShotSets(const Chain& chain, const FewShotSkill& s, const std::filesystem::path& dir, std::ostream& log) {
  const std::size_t si = 0;
  const Index most = *std::max_element(s.demo_counts.begin(), s.demo_counts.end());
  std::filesystem::create_directories(dir);
  saveTrajectoryDataset(fewShotSet(chain, s, most, FewShotSeedPlan::demos(si, 1)), dir / "demos.npy");
  saveTrajectoryDataset(fewShotSet(chain, s, 50, FewShotSeedPlan::reference(si)), dir / "reference.npy");
  saveTrajectoryDataset(fewShotSet(chain, s, 50, FewShotSeedPlan::fresh(si, 0)), dir / "fresh.npy");
  log << "wrote " << most << " demos, 50 reference and 50 fresh trajectories of " << s.name << " to " << dir.string()
      << "\n";
}

// A run's choice of cells: --full's (every paper skill and count) or --study's (every paper skill
// at 2, 3 and 5 demos), kept to `skill` and `demo_counts` where given; else `skill` alone at
// `demo_counts` (a paper skill's priors, or any skill of the library composed from the base skills).
struct FewShotSelection {
  bool full = false, study = false;
  std::string skill = "SpiralX";
  std::vector<Index> demo_counts{5};
  bool skill_given = false, demos_given = false;
};

// InvalidArgument for an unknown skill or a selection that keeps no cell.
[[nodiscard]] inline std::vector<FewShotSkill> selectFewShotSkills(const FewShotSelection& selection) {
  const std::string& skill = selection.skill;
  const std::vector<Index>& demo_counts = selection.demo_counts;
  std::vector<FewShotSkill> skills;
  if (selection.full || selection.study) {
    skills = paperFewShotSkills();
    for (FewShotSkill& s : skills) {
      if (selection.study) s.demo_counts = {2, 3, 5};
      if (selection.demos_given) {
        std::erase_if(s.demo_counts, [&](Index n) {
          return std::find(demo_counts.begin(), demo_counts.end(), n) == demo_counts.end();
        });
      }
    }
    if (selection.skill_given) {
      if (std::none_of(skills.begin(), skills.end(), [&](const FewShotSkill& s) { return s.name == skill; }))
        throw InvalidArgument(formatMessage("few_shot: --skill ", skill, " is not a paper skill"));
      for (FewShotSkill& s : skills)
        if (s.name != skill) s.demo_counts.clear();
    }
    if (std::all_of(skills.begin(), skills.end(), [](const FewShotSkill& s) { return s.demo_counts.empty(); }))
      throw InvalidArgument("few_shot: --skill and --demos keep no cell of the run");
  } else {
    for (const FewShotSkill& s : paperFewShotSkills())
      if (s.name == skill) skills.push_back({s.name, s.priors, demo_counts, s.noisy});
    if (skills.empty()) {
      (void)skillByName(skill);  // InvalidArgument naming the known skills
      skills.push_back({skill, PriorLibrary::baseNames(), demo_counts, false});
    }
  }
  return skills;
}

}  // namespace dse
