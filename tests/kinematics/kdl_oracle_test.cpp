// dse's forward kinematics and tip Jacobian against orocos KDL, an independent implementation,
// both reading the same URDF.

#include <gtest/gtest.h>
#include <kdl/chain.hpp>
#include <kdl/chainfksolverpos_recursive.hpp>
#include <kdl/chainjnttojacsolver.hpp>
#include <kdl/tree.hpp>
#include <kdl_parser/kdl_parser.hpp>

#include <string>

#include "dse/kinematics/fr3.hpp"
#include "dse/urdf/urdf_chain.hpp"
#include "kinematics/chain_samples.hpp"

namespace dse {
namespace {

struct KdlOracle {
  KDL::Chain chain;
  std::vector<int> segment_of_frame;  // KDL segment count whose end is dse frame f

  KdlOracle(const KDL::Tree& tree, const SerialChain<double>& dse_chain) {
    if (!tree.getChain(dse_chain.baseLink(), dse_chain.linkNames().back(), chain))
      throw std::runtime_error("KDL: no chain");
    for (const auto& link : dse_chain.linkNames())
      for (unsigned s = 0; s < chain.getNrOfSegments(); ++s)
        if (chain.getSegment(s).getName() == link) {
          segment_of_frame.push_back(int(s) + 1);
          break;
        }
  }
};

KDL::Tree treeFromFile(const std::string& path) {
  KDL::Tree tree;
  if (!kdl_parser::treeFromFile(path, tree)) throw std::runtime_error("kdl_parser failed on " + path);
  return tree;
}

KDL::Tree treeFromString(const std::string& xml) {
  KDL::Tree tree;
  if (!kdl_parser::treeFromString(xml, tree)) throw std::runtime_error("kdl_parser failed");
  return tree;
}

// Largest deviation of every frame (rotation entries and origin, metres) over `trials` random q.
double worstFrameDeviation(const SerialChain<double>& chain, const KdlOracle& oracle, int trials, std::uint64_t seed) {
  KDL::ChainFkSolverPos_recursive fk(oracle.chain);
  KDL::JntArray q_kdl(unsigned(chain.dof()));
  auto data = chain.makeData();
  Rng rng(seed);
  double worst = 0.0;
  for (int trial = 0; trial < trials; ++trial) {
    const Eigen::VectorXd q = testing::randomConfiguration(chain, rng);
    for (Index i = 0; i < chain.dof(); ++i) q_kdl(unsigned(i)) = q[i];
    chain.forwardKinematics(data, q);
    for (Index f = 0; f < chain.numFrames(); ++f) {
      KDL::Frame frame;
      if (fk.JntToCart(q_kdl, frame, oracle.segment_of_frame[std::size_t(f)]) < 0) throw std::runtime_error("KDL FK");
      const auto pose = chain.linkPose(data, f);
      for (int r = 0; r < 3; ++r) {
        worst = std::max(worst, std::abs(pose.translation()[r] - frame.p(r)));
        for (int c = 0; c < 3; ++c) worst = std::max(worst, std::abs(pose.linear()(r, c) - frame.M(r, c)));
      }
    }
  }
  return worst;
}

double worstJacobianDeviation(const SerialChain<double>& chain, const KdlOracle& oracle, int trials,
                              std::uint64_t seed) {
  KDL::ChainJntToJacSolver solver(oracle.chain);
  KDL::JntArray q_kdl(unsigned(chain.dof()));
  KDL::Jacobian J_kdl(unsigned(chain.dof()));
  auto data = chain.makeData();
  Eigen::MatrixXd J(6, chain.dof());
  Rng rng(seed);
  double worst = 0.0;
  for (int trial = 0; trial < trials; ++trial) {
    const Eigen::VectorXd q = testing::randomConfiguration(chain, rng);
    for (Index i = 0; i < chain.dof(); ++i) q_kdl(unsigned(i)) = q[i];
    if (solver.JntToJac(q_kdl, J_kdl) < 0) throw std::runtime_error("KDL Jacobian");
    chain.tipJacobian(data, q, J);
    worst = std::max(worst, testing::maxAbs(J - J_kdl.data));
  }
  return worst;
}

TEST(KdlOracle, Fr3EveryFrameAgreesOnAThousandConfigurations) {
  const auto path = fr3UrdfPath();
  const auto chain = loadUrdfChain(path);
  const KdlOracle oracle(treeFromFile(path.string()), chain);
  ASSERT_EQ(oracle.chain.getNrOfJoints(), 7u);
  ASSERT_EQ(oracle.chain.getNrOfSegments(), 8u);
  ASSERT_EQ(oracle.segment_of_frame, (std::vector<int>{1, 2, 3, 4, 5, 6, 7, 8}));
  const double parsed = worstFrameDeviation(chain, oracle, 1000, 1);
  const double coded = worstFrameDeviation(fr3Chain(), oracle, 1000, 2);  // the in-code chain too
  EXPECT_LT(parsed, 1e-12);
  EXPECT_LT(coded, 1e-12);
  ::testing::Test::RecordProperty("worst_deviation_urdf", formatMessage(parsed));
  ::testing::Test::RecordProperty("worst_deviation_in_code", formatMessage(coded));
}

TEST(KdlOracle, MixedArmEveryFrameAgrees) {
  const auto chain = testing::mixedArm();
  const KdlOracle oracle(treeFromString(testing::kMixedArmUrdf), chain);
  ASSERT_EQ(chain.dof(), 6);
  ASSERT_EQ(oracle.chain.getNrOfJoints(), 6u);
  ASSERT_EQ(oracle.segment_of_frame.size(), 7u);
  const double worst = worstFrameDeviation(chain, oracle, 1000, 3);
  EXPECT_LT(worst, 1e-12);
  ::testing::Test::RecordProperty("worst_deviation", formatMessage(worst));
}

TEST(KdlOracle, TipJacobianAgrees) {
  const auto path = fr3UrdfPath();
  const auto fr3 = loadUrdfChain(path);
  const double fr3_worst = worstJacobianDeviation(fr3, KdlOracle(treeFromFile(path.string()), fr3), 200, 4);
  const auto mixed = testing::mixedArm();
  const double mixed_worst =
      worstJacobianDeviation(mixed, KdlOracle(treeFromString(testing::kMixedArmUrdf), mixed), 200, 5);
  EXPECT_LT(fr3_worst, 1e-12);
  EXPECT_LT(mixed_worst, 1e-12);
  ::testing::Test::RecordProperty("worst_deviation_fr3", formatMessage(fr3_worst));
  ::testing::Test::RecordProperty("worst_deviation_mixed", formatMessage(mixed_worst));
}

TEST(KdlOracle, PointsOnFixedLinksAgree) {
  // A control point named by a link that hangs off a movable one through a fixed joint (l3b).
  const auto chain = testing::mixedArm().withControlPoints({{std::string("l3b"), {0.01, -0.02, 0.03}, 1.0}});
  const KdlOracle oracle(treeFromString(testing::kMixedArmUrdf), chain);
  int l3b_segment = -1;
  for (unsigned s = 0; s < oracle.chain.getNrOfSegments(); ++s)
    if (oracle.chain.getSegment(s).getName() == "l3b") l3b_segment = int(s) + 1;
  ASSERT_GT(l3b_segment, 0);
  KDL::ChainFkSolverPos_recursive fk(oracle.chain);
  KDL::JntArray q_kdl(6);
  auto data = chain.makeData();
  Eigen::Matrix3Xd points(3, 1);
  Rng rng(6);
  double worst = 0.0;
  for (int trial = 0; trial < 100; ++trial) {
    const Eigen::VectorXd q = testing::randomConfiguration(chain, rng);
    for (Index i = 0; i < 6; ++i) q_kdl(unsigned(i)) = q[i];
    KDL::Frame frame;
    ASSERT_GE(fk.JntToCart(q_kdl, frame, l3b_segment), 0);
    const KDL::Vector expected = frame * KDL::Vector(0.01, -0.02, 0.03);
    chain.controlPointPositions(data, q, points);
    for (int r = 0; r < 3; ++r) worst = std::max(worst, std::abs(points(r, 0) - expected(r)));
  }
  EXPECT_LT(worst, 1e-12);
}

}  // namespace
}  // namespace dse
