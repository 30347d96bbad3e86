// The IK and the demonstration generator take any ManipulatorChain, not only SerialChain: a chain
// type of the user's (here one that forwards to a SerialChain through the concept's functions
// alone, tests/forwarding_chain.hpp) gives the same numbers to the bit.
#include <gtest/gtest.h>

#include <ceres/jet.h>

#include "dse/kinematics/dls_ik.hpp"
#include "dse/kinematics/fr3.hpp"
#include "dse/kinematics/kinematic_chain.hpp"
#include "dse/kinematics/serial_chain.hpp"
#include "dse/motion/demonstration_generator.hpp"
#include "dse/motion/skill_library.hpp"
#include "forwarding_chain.hpp"

namespace {

static_assert(dse::ManipulatorChain<dse::SerialChain<double>>);
static_assert(dse::ManipulatorChain<dse::SerialChain<float>>);
static_assert(dse::ManipulatorChain<dse::SerialChain<ceres::Jet<double, 7>>>);
static_assert(dse::DifferentiableKinematicChain<dse::SerialChain<double>>);

using dse::testing::ForwardingChain;  // exactly the ManipulatorChain members

TEST(GenericChain, IkOnAnyManipulatorChainGivesTheSerialChainsBits) {
  const dse::SerialChain<double> serial = dse::fr3Chain<double>();
  const ForwardingChain other(serial);
  auto serial_data = serial.makeData();
  auto other_data = other.makeData();
  const Eigen::VectorXd home = dse::fr3ReadyPose();
  Eigen::Isometry3d target = serial.tipPose(serial_data, home);
  target.translation() += Eigen::Vector3d(0.05, -0.08, 0.04);
  target.linear() = target.linear() * Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitX()).toRotationMatrix();
  const dse::IkResult<double> a = dse::solveIk(serial, serial_data, target, home);
  const dse::IkResult<double> b = dse::solveIk(other, other_data, target, home);
  ASSERT_TRUE(a.converged);
  EXPECT_TRUE(a.q == b.q);
  EXPECT_EQ(a.iterations, b.iterations);
  EXPECT_LT((other.tipPose(other_data, b.q).translation() - target.translation()).norm(), 1e-4);
  // One step for a moving target, the same way.
  Eigen::VectorXd qa = home, qb = home;
  dse::IkWorkspace<double> wa(serial), wb(other);
  dse::dlsStep(serial, serial_data, target, qa, {}, wa);
  dse::dlsStep(other, other_data, target, qb, {}, wb);
  EXPECT_TRUE(qa == qb);
  EXPECT_FALSE(qa == home);
}

TEST(GenericChain, DemonstrationsOnAnyManipulatorChainGiveTheSerialChainsBits) {
  const dse::SerialChain<double> serial = dse::fr3Chain<double>();
  const ForwardingChain other(serial);
  dse::DemonstrationOptions options;
  options.horizon = 16;
  options.seed = 5;
  const dse::SkillMixture skill = dse::SkillMixture::of(dse::skillByName("CircleX"));
  const dse::TrajectoryDataset a = dse::generateDemonstrations(serial, dse::fr3ReadyPose(), skill, 3, options);
  const dse::TrajectoryDataset b = dse::generateDemonstrations(other, dse::fr3ReadyPose(), skill, 3, options);
  EXPECT_TRUE(a.trajectories() == b.trajectories());
  EXPECT_EQ(a.jointNames(), serial.jointNames());
  EXPECT_TRUE(b.jointNames().empty());  // the forwarding chain names no joints
}

}  // namespace
