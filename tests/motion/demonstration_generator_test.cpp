#include "dse/motion/demonstration_generator.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>
#include <string>

#include "dse/kinematics/fr3.hpp"
#include "dse/memory_budget.hpp"
#include "dse/motion/skill_library.hpp"
#include "dse/motion/skill_mixture.hpp"

namespace {

using dse::Axis;

TEST(SkillLibrary, BaseSkillsStartAtTheStartPoseAndHaveTheirShape) {
  const auto skills = dse::baseSkills();
  ASSERT_EQ(skills.size(), 9u);
  const char* names[] = {"LineX", "LineY", "LineZ", "CircleX", "CircleY", "CircleZ", "OscX", "OscY", "OscZ"};
  for (std::size_t i = 0; i < 9; ++i) {
    EXPECT_EQ(skills[i].name, names[i]);
    const dse::PoseOffset zero = skills[i](0.0);
    EXPECT_EQ(zero.position.norm(), 0.0) << names[i];
    EXPECT_NEAR(zero.rotation.norm(), 0.0, 1e-15) << names[i];
  }
  // Lines end 15 cm along their axis.
  EXPECT_TRUE(skills[1](1.0).position.isApprox(Eigen::Vector3d(0, 0.15, 0)));
  // A circle about X stays in the YZ plane at 5 cm from its centre (0, -r, 0) and closes.
  for (double s : {0.1, 0.25, 0.6, 0.9}) {
    const Eigen::Vector3d p = skills[3](s).position;
    EXPECT_EQ(p.x(), 0.0);
    EXPECT_NEAR((p - Eigen::Vector3d(0, -0.05, 0)).norm(), 0.05, 1e-15);
  }
  EXPECT_NEAR(skills[3](1.0).position.norm(), 0.0, 1e-15);
  // Oscillation about Z: fixed position, rotation about Z reaching the amplitude at s = 1/8.
  EXPECT_EQ(skills[8](0.125).position.norm(), 0.0);
  EXPECT_TRUE(skills[8](0.125).rotation.isApprox(Eigen::Vector3d(0, 0, 0.35)));
}

TEST(SkillLibrary, NovelSkillsAreSumsOfTheirParts) {
  const dse::Skill spiral = dse::spiralXSkill(), line = dse::lineSkill(Axis::kX), circle = dse::circleSkill(Axis::kX);
  for (double s : {0.0, 0.3, 0.77, 1.0})
    EXPECT_TRUE(spiral(s).position.isApprox(line(s).position + circle(s).position) || s == 0.0);
  const dse::PoseOffset step_end = dse::stepSkill()(1.0);
  EXPECT_TRUE(step_end.position.isApprox(Eigen::Vector3d(0.15, 0, 0.08)));
  EXPECT_NEAR(dse::stepSkill()(0.3).position.z(), 0.0, 1e-15);  // flat before the middle third
  EXPECT_EQ(dse::skillByName("Spring").name, "Spring");
  EXPECT_THROW(dse::skillByName("Cartwheel"), dse::InvalidArgument);
}

TEST(SkillMixture, DrawsComponentsWithTheirProbabilities) {
  dse::SkillMixture mix = dse::linePlusXOrPlusY();
  mix.probabilities = {0.25, 0.75};
  dse::Rng rng(9);
  int second = 0;
  const int n = 20000;
  for (int i = 0; i < n; ++i) second += static_cast<int>(mix.draw(rng));
  EXPECT_NEAR(second / double(n), 0.75, 4 * std::sqrt(0.75 * 0.25 / n));
  mix.probabilities = {-1.0, 2.0};
  EXPECT_THROW(mix.validate(), dse::InvalidArgument);
}

// Every skill, tracked on the FR3 from random starts: >= 95% of the attempts succeed, and every
// accepted trajectory, pushed through FK independently of the generator, follows the commanded
// path within 2 mm and 0.02 rad at every waypoint, inside the joint limits.
TEST(DemonstrationGenerator, TracksEverySkillOnTheFr3) {
  const auto chain = dse::fr3Chain<double>();
  auto data = chain.makeData();
  const Eigen::VectorXd home = dse::fr3ReadyPose();
  std::vector<dse::SkillMixture> skills;
  for (auto& s : dse::baseSkills()) skills.push_back(dse::SkillMixture::of(s));
  for (auto make : {dse::spiralXSkill, dse::stepSkill, dse::oscXLineXZSkill, dse::sMotionSkill, dse::springSkill})
    skills.push_back(dse::SkillMixture::of(make()));
  skills.push_back(dse::linePlusXOrPlusY());
  skills.push_back(dse::linePlusXOrMinusY());

  dse::DemonstrationOptions options;
  options.seed = 11;
  const dse::Index count = 20, H = options.horizon, n = chain.dof();
  for (const auto& skill : skills) {
    dse::DemonstrationReport report;
    const dse::TrajectoryDataset demos = dse::generateDemonstrations(chain, home, skill, count, options, &report);
    ASSERT_EQ(demos.count(), count);
    EXPECT_EQ(demos.horizon(), H);
    EXPECT_EQ(demos.skill(), skill.name);
    EXPECT_GE(double(report.accepted) / double(report.attempts), 0.95) << skill.name << ": " << report.summary();
    EXPECT_EQ(report.attempts, report.accepted + report.failed_start + report.failed_tracking);
    double worst_position = 0, worst_orientation = 0;
    for (dse::Index i = 0; i < count; ++i) {
      const auto& component = skill.components[report.components[i]];
      for (dse::Index k = 0; k < H; ++k) {
        const Eigen::VectorXd q = demos.trajectories().row(i).segment(k * n, n).transpose();
        ASSERT_TRUE((q.array() >= chain.lowerLimits().array()).all() &&
                    (q.array() <= chain.upperLimits().array()).all());
        const Eigen::Isometry3d reached = chain.tipPose(data, q);
        const Eigen::Isometry3d wanted = dse::commandedPose(report.start_poses[i], component(double(k) / (H - 1)));
        worst_position = std::max(worst_position, (reached.translation() - wanted.translation()).norm());
        worst_orientation =
            std::max(worst_orientation, Eigen::AngleAxisd(reached.linear() * wanted.linear().transpose()).angle());
      }
    }
    EXPECT_LE(worst_position, 2e-3) << skill.name;
    EXPECT_LE(worst_orientation, 0.02) << skill.name;
    EXPECT_NEAR(worst_position, report.max_position_error, 1e-12) << skill.name;
  }
}

TEST(DemonstrationGenerator, MixturesProduceBothModes) {
  const auto chain = dse::fr3Chain<double>();
  dse::DemonstrationReport report;
  dse::DemonstrationOptions options;
  options.seed = 5;
  auto demos = dse::generateDemonstrations(chain, dse::fr3ReadyPose(), dse::linePlusXOrMinusY(), 40, options, &report);
  const auto ones = std::count(report.components.begin(), report.components.end(), 1u);
  EXPECT_GT(ones, 8);
  EXPECT_LT(ones, 32);
}

TEST(DemonstrationGenerator, SameSeedSameDataAnyThreadCount) {
  const auto chain = dse::fr3Chain<double>();
  dse::DemonstrationOptions options;
  options.seed = 3;
  options.joint_noise = 2e-3;
  options.timing_jitter = 0.2;
  dse::ThreadPool one(1), two(2), three(3);
  const auto skill = dse::SkillMixture::of(dse::sMotionSkill());
  const auto a = dse::generateDemonstrations(chain, dse::fr3ReadyPose(), skill, 12, options, nullptr, &one);
  const auto b = dse::generateDemonstrations(chain, dse::fr3ReadyPose(), skill, 12, options, nullptr, &two);
  const auto c = dse::generateDemonstrations(chain, dse::fr3ReadyPose(), skill, 12, options, nullptr, &three);
  EXPECT_TRUE(a.trajectories() == b.trajectories());
  EXPECT_TRUE(a.trajectories() == c.trajectories());
  options.seed = 4;
  const auto d = dse::generateDemonstrations(chain, dse::fr3ReadyPose(), skill, 12, options, nullptr, &two);
  EXPECT_FALSE(a.trajectories() == d.trajectories());
}

TEST(DemonstrationGenerator, MeasurementNoiseHasItsStandardDeviationAndKeepsLimits) {
  const auto chain = dse::fr3Chain<double>();
  dse::DemonstrationOptions clean, noisy;
  clean.seed = noisy.seed = 21;
  noisy.joint_noise = 0.01;
  const auto skill = dse::SkillMixture::of(dse::lineSkill(Axis::kY));
  const auto a = dse::generateDemonstrations(chain, dse::fr3ReadyPose(), skill, 10, clean);
  const auto b = dse::generateDemonstrations(chain, dse::fr3ReadyPose(), skill, 10, noisy);
  const Eigen::ArrayXXd diff = (b.trajectories() - a.trajectories()).array();
  const double std = std::sqrt(diff.square().mean());
  EXPECT_NEAR(std, 0.01, 0.01 * 4 / std::sqrt(2.0 * diff.size()) + 5e-4);
  for (dse::Index i = 0; i < b.count(); ++i)
    for (dse::Index c = 0; c < b.trajectories().cols(); ++c) {
      EXPECT_GE(b.trajectories()(i, c), chain.lowerLimits()[c % 7]);
      EXPECT_LE(b.trajectories()(i, c), chain.upperLimits()[c % 7]);
    }
}

TEST(DemonstrationGenerator, RejectsBadOptionsAndReportsFailure) {
  const auto chain = dse::fr3Chain<double>();
  const auto skill = dse::SkillMixture::of(dse::lineSkill(Axis::kX));
  dse::DemonstrationOptions o;
  o.horizon = 0;
  EXPECT_THROW(dse::generateDemonstrations(chain, dse::fr3ReadyPose(), skill, 3, o), dse::InvalidArgument);
  EXPECT_THROW(dse::generateDemonstrations(chain, dse::fr3ReadyPose(), skill, 0), dse::InvalidArgument);
  EXPECT_THROW(dse::generateDemonstrations(chain, Eigen::VectorXd::Zero(6), skill, 3), dse::DimensionMismatch);
  // A 3 m line leaves the workspace: every attempt loses tracking, and that is an error, not a short dataset.
  const auto far = dse::SkillMixture::of(dse::makeSkill("Far", dse::Line{Eigen::Vector3d(3.0, 0, 0)}));
  dse::DemonstrationOptions few;
  few.max_attempts = 6;
  dse::DemonstrationReport report;
  EXPECT_THROW(dse::generateDemonstrations(chain, dse::fr3ReadyPose(), far, 3, few, &report), dse::NumericalError);
  EXPECT_EQ(report.accepted, 0);
  EXPECT_EQ(report.attempts, 6);
  EXPECT_EQ(report.failed_tracking + report.failed_start, 6);
}

// A count no machine can hold is refused, naming it, before anything is allocated (it was
// std::bad_alloc); so is a horizon whose rows overflow.
TEST(DemonstrationGenerator, RejectsACountTooLargeToStore) {
  const auto chain = dse::fr3Chain<double>();
  const auto skill = dse::SkillMixture::of(dse::lineSkill(Axis::kX));
  try {
    (void)dse::generateDemonstrations(chain, dse::fr3ReadyPose(), skill, dse::Index{1000000000000});
    ADD_FAILURE() << "no error";
  } catch (const dse::InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("count = 1000000000000 of 1792 bytes each"), std::string::npos) << e.what();
  }
  dse::DemonstrationOptions o;
  o.horizon = std::numeric_limits<dse::Index>::max() / 4;
  EXPECT_THROW((void)dse::generateDemonstrations(chain, dse::fr3ReadyPose(), skill, 2, o), dse::InvalidArgument);
}

TEST(MemoryBudget, NamesTheRequestThatExceedsTheMachine) {
  EXPECT_NO_THROW(dse::checkMemoryBudget("f", "n", 1000, 8));
  EXPECT_THROW(dse::checkMemoryBudget("f", "n", std::numeric_limits<dse::Index>::max(), 16), dse::InvalidArgument);
  ASSERT_GT(dse::physicalMemoryBytes(), 0u);  // Linux says
  const auto over = static_cast<dse::Index>(dse::physicalMemoryBytes() / 8 + 1);
  EXPECT_NO_THROW(dse::checkMemoryBudget("f", "n", over - 1, 8));
  EXPECT_THROW(dse::checkMemoryBudget("f", "n", over, 8), dse::InvalidArgument);
}

}  // namespace
