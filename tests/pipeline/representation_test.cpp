// The shared representation and what users teach: the basis' standardisation, fitted on the
// priors and a broad family of smooth motions with each scale at least the family's, holds a skill
// of twice the cycles of any prior (CoilZ, a four-turn coil; the priors' circles turn once, their
// oscillations twice) inside the sampler's clip, and a demo beyond the clip gets a warning naming
// it instead of silent truncation (docs/reproduction.md).

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <sstream>
#include <string>

#include "dse/kinematics/fr3.hpp"
#include "dse/motion/demonstration_generator.hpp"
#include "dse/motion/motion_family.hpp"
#include "dse/motion/skill_library.hpp"
#include "dse/pipeline/policy_training.hpp"
#include "dse/pipeline/prior_library.hpp"
#include "scratch_directory.hpp"
#include "tiny_pipeline.hpp"

namespace {

// Turns of the flange about the skill's axis (the unwrapped angle of the offset's projection on the
// plane normal to `axis`, from the circle's centre), over s in [0, 1].
double turnsOf(const dse::Skill& skill, const Eigen::Vector3d& axis, const Eigen::Vector3d& centre) {
  double total = 0.0, previous = 0.0;
  const Eigen::Vector3d u = axis.unitOrthogonal(), v = axis.cross(u);
  for (int k = 0; k <= 4000; ++k) {
    const Eigen::Vector3d p = skill.offset(k / 4000.0).position - centre;
    const double angle = std::atan2(p.dot(v), p.dot(u));
    if (k > 0) {
      double d = angle - previous;
      while (d > std::numbers::pi) d -= 2 * std::numbers::pi;
      while (d < -std::numbers::pi) d += 2 * std::numbers::pi;
      total += d;
    }
    previous = angle;
  }
  return std::abs(total) / (2 * std::numbers::pi);
}

TEST(Representation, CoilZHasTwiceTheCyclesOfAnyPrior) {
  const Eigen::Vector3d z = Eigen::Vector3d::UnitZ();
  // A circle about Z starts on its x axis: CoilZ's (radius 3 cm) is centred 3 cm from the start,
  // the prior CircleZ's (5 cm) 5 cm.
  EXPECT_NEAR(turnsOf(dse::coilZSkill(), z, -0.03 * Eigen::Vector3d::UnitX()), 4.0, 1e-3);
  EXPECT_NEAR(turnsOf(dse::circleSkill(dse::Axis::kZ), z, -0.05 * Eigen::Vector3d::UnitX()), 1.0, 1e-3);
}

TEST(Representation, TheFamilyStandardisationWidensWhatCoilZNeedsAndTheClipWarns) {
  dse::test::ScratchDirectory scratch;
  const auto chain = dse::fr3Chain<double>();
  dse::PriorLibraryOptions alone = dse::testing::tinyLibrary(scratch.path() / "cache");
  dse::PriorLibraryOptions family = alone;
  family.standardization_family = 100;
  const dse::PriorLibrary priors_only(chain, dse::fr3ReadyPose(), alone);
  const dse::PriorLibrary with_family(chain, dse::fr3ReadyPose(), family);
  EXPECT_EQ(priors_only.normalizer(), with_family.normalizer());  // the family only widens the basis' scales

  dse::DemonstrationOptions d = alone.demonstrations;
  d.seed = 77;
  const auto demos = [&](const char* skill) {
    return dse::generateDemonstrations(chain, dse::fr3ReadyPose(), dse::mixtureByName(skill), 15, d);
  };
  const dse::TrajectoryDataset coil = demos("CoilZ");
  const double clip = 4.0;
  const dse::CoefficientRange narrow = dse::coefficientRange(coil, priors_only.normalizer(), priors_only.basis(), clip);
  const dse::CoefficientRange wide = dse::coefficientRange(coil, with_family.normalizer(), with_family.basis(), clip);
  std::cout << "CoilZ coefficients: largest |z| " << narrow.largest << " (" << narrow.beyond << " of " << narrow.total
            << " beyond +-4) on the priors alone, " << wide.largest << " (" << wide.beyond
            << ") with the motion family\n";
  EXPECT_GT(narrow.beyond, 0);
  EXPECT_EQ(wide.beyond, 0);  // each scale at least the family's: the coil lies inside the clip
  EXPECT_LT(wide.largest, 0.5 * narrow.largest);
  // The priors' own data stay inside the clip either way.
  for (const char* name : {"LineX", "CircleY", "OscZ"})
    EXPECT_EQ(dse::coefficientRange(with_family.data(name), with_family.normalizer(), with_family.basis(), clip).beyond,
              0)
        << name;

  // The warning names what it warns of (the coil on the priors' standardisation); nothing is
  // printed when everything fits (SpiralX, one turn).
  std::ostringstream log;
  EXPECT_TRUE(dse::warnOfCoefficientsBeyondTheClip(log, coil, priors_only.normalizer(), priors_only.basis(), clip,
                                                   "coil_demos.npy"));
  EXPECT_NE(log.str().find("warning: coil_demos.npy: " + std::to_string(narrow.beyond) + " of 1260 basis coefficients"),
            std::string::npos)
      << log.str();
  EXPECT_NE(log.str().find("beyond the clip +-4"), std::string::npos) << log.str();
  std::ostringstream quiet;
  EXPECT_FALSE(dse::warnOfCoefficientsBeyondTheClip(quiet, demos("SpiralX"), with_family.normalizer(),
                                                    with_family.basis(), clip, "spiral_demos.npy"));
  EXPECT_TRUE(quiet.str().empty()) << quiet.str();
}

TEST(Representation, TheMotionFamilyIsSeededAndChecksItsOptions) {
  const dse::SkillMixture a = dse::smoothMotionFamily(5, 3), b = dse::smoothMotionFamily(5, 3),
                          c = dse::smoothMotionFamily(5, 4);
  ASSERT_EQ(a.components.size(), 5u);
  for (const double s : {0.0, 0.3, 1.0})
    EXPECT_EQ(a.components[2].offset(s).position, b.components[2].offset(s).position);
  for (const auto& member : a.components)  // every member starts where the robot is
    EXPECT_LE(member.offset(0.0).position.norm(), 1e-12) << member.name;
  EXPECT_NE(a.components[2].offset(0.5).position, c.components[2].offset(0.5).position);
  EXPECT_THROW((void)dse::smoothMotionFamily(0, 1), dse::InvalidArgument);
  dse::MotionFamilyOptions bad;
  bad.min_radius = 0.1;
  bad.max_radius = 0.05;
  EXPECT_THROW((void)dse::smoothMotionFamily(3, 1, bad), dse::InvalidArgument);
}

}  // namespace
