#pragma once
// A multimodal skill set: each demonstration follows one component, drawn with given probabilities
// (paper §IV-C: "Line +X or +Y", "Line +X or -Y").

#include <cmath>
#include <numeric>
#include <string>
#include <utility>
#include <vector>

#include "dse/error.hpp"
#include "dse/motion/skill_library.hpp"
#include "dse/rng.hpp"
#include "dse/weights.hpp"

namespace dse {

struct SkillMixture {
  std::string name;
  std::vector<Skill> components;
  std::vector<double> probabilities;  // same length, >= 0, positive sum (normalised on use)

  // A single skill is the mixture of one component.
  static SkillMixture of(Skill skill) {
    std::string name = skill.name;
    return {std::move(name), {std::move(skill)}, {1.0}};
  }

  void validate() const {
    if (components.empty() || components.size() != probabilities.size())
      throw InvalidArgument(formatMessage("SkillMixture '", name, "': ", components.size(), " components but ",
                                          probabilities.size(), " probabilities"));
    (void)checkNonNegativeWeights(formatMessage("SkillMixture '", name, "'"), "probabilities", probabilities);
  }

  // The index of the component a new demonstration follows.
  std::size_t draw(Rng& rng) const {
    const double total = std::accumulate(probabilities.begin(), probabilities.end(), 0.0);
    double u = rng.uniform() * total;
    for (std::size_t i = 0; i + 1 < probabilities.size(); ++i) {
      if (u < probabilities[i]) return i;
      u -= probabilities[i];
    }
    return probabilities.size() - 1;
  }
};

// "Line +X or +Y" and "Line +X or -Y", each mode with probability 1/2.
inline SkillMixture linePlusXOrPlusY() {
  return {"Line+X/+Y",
          {makeSkill("Line+X", Line::along(Axis::kX)), makeSkill("Line+Y", Line::along(Axis::kY))},
          {0.5, 0.5}};
}
inline SkillMixture linePlusXOrMinusY() {
  return {"Line+X/-Y",
          {makeSkill("Line+X", Line::along(Axis::kX)), makeSkill("Line-Y", Line{-0.15 * Eigen::Vector3d::UnitY()})},
          {0.5, 0.5}};
}

// A skill set by name: the two mixtures above, or one skill of skillByName (skill_library.hpp).
// InvalidArgument naming the known names otherwise.
inline SkillMixture mixtureByName(const std::string& name) {
  if (name == "Line+X/+Y") return linePlusXOrPlusY();
  if (name == "Line+X/-Y") return linePlusXOrMinusY();
  try {
    return SkillMixture::of(skillByName(name));
  } catch (const InvalidArgument& e) {
    throw InvalidArgument(formatMessage("mixtureByName: unknown skill set '", name,
                                        "' (Line+X/+Y, Line+X/-Y, or a skill: ", e.what(), ")"));
  }
}

}  // namespace dse
