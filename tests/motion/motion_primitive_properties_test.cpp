// dse/testing/motion_primitive_properties.hpp on dse's primitives (every named skill, sums of
// primitives, the smooth motion family), and each check failing on a primitive broken on purpose.
#include "dse/testing/motion_primitive_properties.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <string>

#include "dse/motion/motion_family.hpp"
#include "dse/motion/skill_library.hpp"

namespace {

using dse::PoseOffset;
using ::testing::HasSubstr;

// 10 cm along X, broken on request.
struct BrokenLine {
  enum class Fault {
    kNone,
    kStartsOffset,  // p(0) is 1 mm along X
    kJumps,         // a 2 cm step in Z at s = 0.5
    kNanAtTheEnd,   // p(1) is NaN
    kDrifts,        // each call moves 1e-12 further
  };
  Fault fault = Fault::kNone;
  mutable double drift = 0.0;

  PoseOffset operator()(double s) const {
    PoseOffset o;
    o.position.x() = 0.1 * s + (fault == Fault::kStartsOffset ? 0.001 : 0.0);
    if (fault == Fault::kJumps && s >= 0.5) o.position.z() = 0.02;
    if (fault == Fault::kNanAtTheEnd && s == 1.0) o.rotation.y() = std::numeric_limits<double>::quiet_NaN();
    if (fault == Fault::kDrifts) o.position.y() = drift += 1e-12;
    return o;
  }
};
static_assert(dse::MotionPrimitive<BrokenLine>);

// A circle whose copy forgets its radius (a user-written copy constructor that misses a member and
// falls back to 4 cm).
struct ForgetfulCircle {
  double radius = 0.05;
  ForgetfulCircle() = default;
  ForgetfulCircle(const ForgetfulCircle&) : radius(0.04) {}
  PoseOffset operator()(double s) const {
    const double phase = 2.0 * std::acos(-1.0) * s;
    return {Eigen::Vector3d(0.0, radius * std::sin(phase), radius * (std::cos(phase) - 1.0)), Eigen::Vector3d::Zero()};
  }
};
static_assert(dse::MotionPrimitive<ForgetfulCircle>);

TEST(MotionPrimitiveProperties, HoldForEveryNamedSkill) {
  std::vector<dse::Skill> skills = dse::baseSkills();
  for (auto make : {dse::spiralXSkill, dse::stepSkill, dse::oscXLineXZSkill, dse::sMotionSkill, dse::springSkill,
                    dse::helixZSkill, dse::loopLineYSkill, dse::coilZSkill, dse::lineBackSkill, dse::wideCircleYSkill})
    skills.push_back(make());
  for (dse::Skill& skill : dse::libraryExtensionSkills()) skills.push_back(std::move(skill));
  EXPECT_EQ(skills.size(), 9u + 10u + 41u);
  for (const dse::Skill& skill : skills) EXPECT_TRUE(dse::testing::motionPrimitivePropertiesHold(skill)) << skill.name;
}

TEST(MotionPrimitiveProperties, HoldForSumsAndTheSmoothFamily) {
  EXPECT_TRUE(dse::testing::motionPrimitivePropertiesHold(dse::Line::along(dse::Axis::kY) + dse::Circle{dse::Axis::kZ} +
                                                          dse::Oscillation{dse::Axis::kX}));
  EXPECT_TRUE(dse::testing::motionPrimitivePropertiesHold(dse::StepMotion{}, {.grid_points = 31, .refinement = 64}));
  for (const dse::Skill& skill : dse::smoothMotionFamily(20, 7).components)
    EXPECT_TRUE(dse::testing::motionPrimitivePropertiesHold(skill)) << skill.name;
  EXPECT_TRUE(dse::testing::motionPrimitivePropertiesHold(BrokenLine{}));
}

TEST(MotionPrimitiveProperties, FailOnBrokenPrimitives) {
  const auto check = [](const auto& p, const char* expected) {
    const auto r = dse::testing::motionPrimitivePropertiesHold(p);
    EXPECT_FALSE(r) << expected;
    EXPECT_THAT(std::string(r.message()), HasSubstr(expected));
  };
  check(BrokenLine{BrokenLine::Fault::kStartsOffset}, "p(0).position[0] is 0.001");
  check(BrokenLine{BrokenLine::Fault::kJumps}, "on 3201 points (at s = 0.49968");
  check(BrokenLine{BrokenLine::Fault::kNanAtTheEnd}, "motionPrimitiveIsFinite: p(1) is not finite");
  check(BrokenLine{BrokenLine::Fault::kDrifts}, "motionPrimitiveIsDeterministic: p(0) is");
  check(ForgetfulCircle{}, "a copy's");
  // A jump found on a coarse grid too: 2 points, refined to 17.
  const auto r = dse::testing::motionPrimitiveIsContinuous(BrokenLine{BrokenLine::Fault::kJumps}, 2, 16, 2.0);
  EXPECT_FALSE(r);
}

}  // namespace
