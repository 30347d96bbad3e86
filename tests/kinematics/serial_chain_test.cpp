#include "dse/kinematics/serial_chain.hpp"

#include <ceres/jet.h>
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <vector>

#include "dse/kinematics/fr3.hpp"
#include "dse/thread_pool.hpp"
#include "kinematics/chain_samples.hpp"

namespace dse {
namespace {

using Jet = ceres::Jet<double, 7>;
constexpr double kPi = std::numbers::pi;

static_assert(KinematicChain<SerialChain<float>>);
static_assert(KinematicChain<SerialChain<double>>);
static_assert(KinematicChain<SerialChain<Jet>>);
static_assert(DifferentiableKinematicChain<SerialChain<float>>);
static_assert(DifferentiableKinematicChain<SerialChain<double>>);

Eigen::Vector3d origin(const SerialChain<double>& chain, const SerialChain<double>::Data& data, const char* link) {
  return chain.linkPose(data, chain.frameIndex(link)).translation();
}

TEST(Fr3Kinematics, ZeroPoseMatchesPublishedGeometry) {
  const auto chain = fr3Chain();
  auto data = chain.makeData();
  chain.forwardKinematics(data, Eigen::VectorXd::Zero(7));
  const struct {
    const char* link;
    Eigen::Vector3d p;
  } expected[] = {{"fr3_link1", {0, 0, 0.333}},      {"fr3_link2", {0, 0, 0.333}},    {"fr3_link3", {0, 0, 0.649}},
                  {"fr3_link4", {0.0825, 0, 0.649}}, {"fr3_link5", {0, 0, 1.033}},    {"fr3_link6", {0, 0, 1.033}},
                  {"fr3_link7", {0.088, 0, 1.033}},  {"fr3_link8", {0.088, 0, 0.926}}};
  for (const auto& e : expected) EXPECT_LT((origin(chain, data, e.link) - e.p).norm(), 1e-12) << e.link;
  const Eigen::Matrix3d flange = chain.linkPose(data, 7).linear();
  EXPECT_LT(testing::maxAbs(flange - Eigen::Vector3d(1, -1, -1).asDiagonal().toDenseMatrix()), 1e-12);
}

TEST(Fr3Kinematics, ReadyPoseMatchesPublishedGeometry) {
  const auto chain = fr3Chain();
  auto data = chain.makeData();
  const auto tip = chain.tipPose(data, fr3ReadyPose());
  EXPECT_LT((tip.translation() - Eigen::Vector3d(0.3069, 0, 0.5903)).norm(), 1e-4);
  Eigen::Matrix3d r;
  r << 0.7071, -0.7071, 0, -0.7071, -0.7071, 0, 0, 0, -1;
  EXPECT_LT(testing::maxAbs(tip.linear() - r), 1e-4);
  const struct {
    const char* link;
    Eigen::Vector3d p;
  } expected[] = {{"fr3_link1", {0, 0, 0.333}},        {"fr3_link2", {0, 0, 0.333}},
                  {"fr3_link3", {-0.2234, 0, 0.5564}}, {"fr3_link4", {-0.1651, 0, 0.6148}},
                  {"fr3_link5", {0.2189, 0, 0.6973}},  {"fr3_link6", {0.2189, 0, 0.6973}},
                  {"fr3_link7", {0.3069, 0, 0.6973}}};
  for (const auto& e : expected) EXPECT_LT((origin(chain, data, e.link) - e.p).norm(), 1e-4) << e.link;
}

TEST(Fr3Kinematics, ConstantsAreFrankasPublishedOnes) {
  const auto chain = fr3Chain();
  ASSERT_EQ(chain.dof(), 7);
  EXPECT_EQ(chain.baseLink(), "fr3_link0");
  EXPECT_EQ(chain.jointNames().front(), "fr3_joint1");
  EXPECT_EQ(chain.jointNames().back(), "fr3_joint7");
  EXPECT_EQ(chain.linkNames(), (std::vector<std::string>{"fr3_link1", "fr3_link2", "fr3_link3", "fr3_link4",
                                                         "fr3_link5", "fr3_link6", "fr3_link7", "fr3_link8"}));
  Eigen::VectorXd lower(7), upper(7), velocity(7);
  lower << -2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159;
  upper << 2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159;
  velocity << 2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26;
  EXPECT_EQ(chain.lowerLimits(), lower);
  EXPECT_EQ(chain.upperLimits(), upper);
  EXPECT_EQ(chain.velocityLimits(), velocity);
  for (Index i = 0; i < 7; ++i) {
    EXPECT_EQ(chain.jointType(i), JointType::kRevolute);
    EXPECT_EQ(chain.jointAxis(i), Eigen::Vector3d::UnitZ());
  }
  // joint 3: xyz (0, -0.316, 0), rpy (pi/2, 0, 0); the flange 0.107 m along link7's z.
  const Eigen::Isometry3d j3 = chain.parentFromJoint(2);
  EXPECT_LT((j3.translation() - Eigen::Vector3d(0, -0.316, 0)).norm(), 1e-15);
  EXPECT_LT((j3.linear() - Eigen::AngleAxisd(kPi / 2, Eigen::Vector3d::UnitX()).toRotationMatrix()).norm(), 1e-15);
  EXPECT_LT(
      testing::maxAbs(chain.parentFromTip().matrix() - Eigen::Isometry3d(Eigen::Translation3d(0, 0, 0.107)).matrix()),
      1e-15);
  const auto ready = fr3ReadyPose();
  EXPECT_TRUE((ready.array() >= lower.array()).all() && (ready.array() <= upper.array()).all());
  EXPECT_DOUBLE_EQ(ready[3], -3 * kPi / 4);
}

TEST(SerialChain, RightAngleOriginsAreStoredExactly) {
  // rpy (-pi/2, 0, 0) in double has cos = 6e-17; the chain keeps the exact signed permutation.
  Eigen::Matrix3d rx_minus_half_pi;
  rx_minus_half_pi << 1, 0, 0, 0, 0, 1, 0, -1, 0;
  EXPECT_EQ(fr3Chain().parentFromJoint(1).linear(), rx_minus_half_pi);
  // 1.5708 is not pi/2: kept as given.
  const JointSpec almost{
      "j", JointType::kRevolute, "l", originFromXyzRpy({0, 0, 0}, {1.5708, 0, 0}), Eigen::Vector3d::UnitZ(), -1, 1, 1};
  const auto chain = SerialChain<double>::fromJoints("base", {almost});
  EXPECT_EQ(chain.parentFromJoint(0).linear(), almost.parent_from_joint.linear());
  EXPECT_NE(chain.parentFromJoint(0).linear()(1, 1), 0.0);
}

// link1 (on joint 1's axis) never moves and is left out; link2 and link6 coincide with link1 and link5.
TEST(ControlPoints, Fr3DefaultIsTheFiveDistinctMovingOrigins) {
  const auto chain = fr3Chain();
  ASSERT_EQ(chain.numControlPoints(), 5);
  EXPECT_EQ(chain.controlPointFrames(), (std::vector<Index>{2, 3, 4, 6, 7}));
  std::vector<std::string> names;
  for (const Index f : chain.controlPointFrames()) names.push_back(chain.linkNames()[std::size_t(f)]);
  EXPECT_EQ(names, (std::vector<std::string>{"fr3_link3", "fr3_link4", "fr3_link5", "fr3_link7", "fr3_link8"}));
  EXPECT_EQ(chain.controlPointWeights(), Eigen::VectorXd::Constant(5, 1.0 / 5));
  EXPECT_EQ(chain.controlPointOffsets(), Eigen::Matrix3Xd::Zero(3, 5));

  auto data = chain.makeData();
  Eigen::Matrix3Xd points(3, 5);
  chain.controlPointPositions(data, fr3ReadyPose(), points);
  EXPECT_LT((points.col(0) - Eigen::Vector3d(-0.2234, 0, 0.5564)).norm(), 1e-4);
  EXPECT_LT((points.col(4) - Eigen::Vector3d(0.3069, 0, 0.5903)).norm(), 1e-4);
  for (Index m = 0; m < 5; ++m) EXPECT_EQ(points.col(m), data.frame_position.col(chain.controlPointFrames()[m]));
}

TEST(ControlPoints, OriginsThatAlwaysCoincideAreCountedOnce) {
  // Planar two-link arm without a tool: the tip is link2 itself, so only two distinct origins, and
  // link1's lies on the shoulder axis and never moves: one control point.
  JointSpec shoulder{"shoulder",
                     JointType::kRevolute,
                     "link1",
                     originFromXyzRpy({0, 0, 0.1}, {0, 0, 0}),
                     Eigen::Vector3d::UnitZ(),
                     -2.0,
                     2.0,
                     1.0};
  JointSpec elbow{"elbow", JointType::kContinuous, "link2", originFromXyzRpy({0.5, 0, 0}, {0, 0, 0}),
                  Eigen::Vector3d::UnitZ()};
  const auto planar = SerialChain<double>::fromJoints("base", {shoulder, elbow});
  EXPECT_EQ(planar.linkNames(), (std::vector<std::string>{"link1", "link2", "link2"}));
  EXPECT_EQ(planar.controlPointFrames(), (std::vector<Index>{1}));
  EXPECT_TRUE(std::isinf(planar.lowerLimits()[1]) && planar.lowerLimits()[1] < 0);

  // A second joint at the origin of the first: the two coincident origins never move and are dropped.
  JointSpec wrist{
      "wrist", JointType::kRevolute, "link2", Eigen::Isometry3d::Identity(), Eigen::Vector3d::UnitY(), -1.0, 1.0, 1.0};
  JointSpec tool{"tool_joint", JointType::kFixed, "tool", originFromXyzRpy({0, 0, 0.2}, {0, 0, 0})};
  const auto spherical = SerialChain<double>::fromJoints("base", {shoulder, wrist, tool});
  EXPECT_EQ(spherical.controlPointFrames(), (std::vector<Index>{2}));
  // A chain none of whose origins moves keeps the distinct ones rather than none.
  const auto pivot = SerialChain<double>::fromJoints("base", {shoulder});
  EXPECT_EQ(pivot.controlPointFrames(), (std::vector<Index>{0}));
}

TEST(ControlPoints, CustomPointsAndWeights) {
  const auto fr3 = fr3Chain();
  // The Franka hand's TCP, 0.1034 m beyond the flange, stressed twice as much as two other points.
  const auto chain = fr3.withControlPoints({{std::string("fr3_link8"), {0, 0, 0.1034}, 2.0},
                                            {Index{3}, {0.1, 0, 0}, 1.0},
                                            {std::string("fr3_link6"), Eigen::Vector3d::Zero(), 1.0}});
  ASSERT_EQ(chain.numControlPoints(), 3);
  EXPECT_EQ(chain.controlPointFrames(), (std::vector<Index>{7, 3, 5}));
  EXPECT_EQ(chain.controlPointWeights(), Eigen::Vector3d(0.5, 0.25, 0.25));
  auto data = chain.makeData();
  Eigen::Matrix3Xd points(3, 3);
  chain.controlPointPositions(data, fr3ReadyPose(), points);
  EXPECT_LT((points.col(0) - Eigen::Vector3d(0.3069, 0, 0.4869)).norm(), 1e-4);
  EXPECT_LT((points.col(1) - chain.linkPose(data, 3) * Eigen::Vector3d(0.1, 0, 0)).norm(), 1e-15);
  EXPECT_LT((points.col(2) - Eigen::Vector3d(0.2189, 0, 0.6973)).norm(), 1e-4);

  // Re-weighting keeps the points; the weights are normalised.
  const auto reweighted = fr3.withControlPointWeights((Eigen::VectorXd(5) << 1, 1, 1, 1, 4).finished());
  EXPECT_EQ(reweighted.controlPointFrames(), fr3.controlPointFrames());
  EXPECT_DOUBLE_EQ(reweighted.controlPointWeights()[4], 0.5);
  EXPECT_DOUBLE_EQ(reweighted.controlPointWeights()[0], 0.125);
  EXPECT_EQ(fr3.controlPointWeights(), Eigen::VectorXd::Constant(5, 1.0 / 5)) << "the original is unchanged";
}

TEST(ControlPoints, InvalidPointsAndWeightsAreRejected) {
  const auto fr3 = fr3Chain();
  const Eigen::Vector3d zero = Eigen::Vector3d::Zero();
  EXPECT_THROW((void)fr3.withControlPoints({}), InvalidArgument);
  EXPECT_THROW((void)fr3.withControlPoints({{std::string("fr3_link8"), zero, -1.0}}), InvalidArgument);
  EXPECT_THROW((void)fr3.withControlPoints({{std::string("fr3_link8"), zero, 0.0}, {Index{2}, zero, 0.0}}),
               InvalidArgument);
  EXPECT_THROW((void)fr3.withControlPoints({{std::string("fr3_link8"), zero, std::nan("")}}), InvalidArgument);
  EXPECT_THROW((void)fr3.withControlPoints({{std::string("fr3_link8"), zero, INFINITY}}), InvalidArgument);
  EXPECT_THROW((void)fr3.withControlPoints({{std::string("fr3_hand"), zero, 1.0}}), InvalidArgument);
  EXPECT_THROW((void)fr3.withControlPoints({{std::string("fr3_link0"), zero, 1.0}}), InvalidArgument);
  EXPECT_THROW((void)fr3.withControlPoints({{Index{8}, zero, 1.0}}), InvalidArgument);
  EXPECT_THROW((void)fr3.withControlPoints({{Index{-1}, zero, 1.0}}), InvalidArgument);
  EXPECT_THROW((void)fr3.withControlPoints({{Index{1}, Eigen::Vector3d(0, NAN, 0), 1.0}}), InvalidArgument);
  EXPECT_THROW((void)fr3.withControlPointWeights(Eigen::VectorXd::Ones(6)), DimensionMismatch);
  EXPECT_THROW((void)fr3.withControlPointWeights(Eigen::VectorXd::Zero(6)), InvalidArgument);
  try {
    (void)fr3.withControlPoints({{std::string("fr3_link8"), zero, 1.0}, {Index{2}, zero, -0.5}});
    FAIL() << "expected InvalidArgument";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("control point weights[1] = -0.5 is not a finite number >= 0"),
              std::string::npos)
        << e.what();
  }
}

TEST(SerialChainBuilder, RejectsInvalidJointSpecs) {
  const JointSpec good{
      "j", JointType::kRevolute, "l", Eigen::Isometry3d::Identity(), Eigen::Vector3d::UnitZ(), -1.0, 1.0, 1.0};
  EXPECT_NO_THROW((void)SerialChain<double>::fromJoints("base", {good}));
  const auto expectInvalid = [&](JointSpec spec, const char* what) {
    EXPECT_THROW((void)SerialChain<double>::fromJoints("base", {spec}), InvalidArgument) << what;
  };
  JointSpec s = good;
  s.axis.setZero();
  expectInvalid(s, "zero axis");
  s = good, s.axis = Eigen::Vector3d(NAN, 0, 1);
  expectInvalid(s, "NaN axis");
  s = good, s.lower = 1.0;
  expectInvalid(s, "lower == upper");
  s = good, s.lower = NAN;
  expectInvalid(s, "NaN lower");
  s = good, s.velocity = 0.0;
  expectInvalid(s, "zero velocity");
  s = good, s.parent_from_joint.linear() *= 2.0;
  expectInvalid(s, "non-rigid origin");
  s = good, s.parent_from_joint.translation().x() = INFINITY;
  expectInvalid(s, "infinite origin");
  s = good, s.child_link = "base";
  expectInvalid(s, "link repeats the base");
  s = good, s.name.clear();
  expectInvalid(s, "unnamed joint");
  s = good, s.type = JointType::kFixed;
  expectInvalid(s, "no movable joint");
  EXPECT_THROW((void)SerialChain<double>::fromJoints("", {good}), InvalidArgument);
  JointSpec second = good;
  second.child_link = "l2";
  EXPECT_THROW((void)SerialChain<double>::fromJoints("base", {good, second}), InvalidArgument) << "joint name twice";
}

TEST(SerialChain, ArgumentsOfTheWrongSizeOrValueAreRejected) {
  const auto chain = fr3Chain();
  auto data = chain.makeData();
  EXPECT_THROW(chain.forwardKinematics(data, Eigen::VectorXd::Zero(6)), DimensionMismatch);
  Eigen::VectorXd q = fr3ReadyPose();
  q[2] = NAN;
  EXPECT_THROW(chain.forwardKinematics(data, q), InvalidArgument);
  q[2] = INFINITY;
  EXPECT_THROW(chain.forwardKinematics(data, q), InvalidArgument);
  const auto planar = SerialChain<double>::fromJoints(
      "base", {{"j", JointType::kRevolute, "l", Eigen::Isometry3d::Identity(), Eigen::Vector3d::UnitZ(), -1, 1, 1}});
  auto other = planar.makeData();
  EXPECT_THROW(chain.forwardKinematics(other, fr3ReadyPose()), DimensionMismatch);
  Eigen::Matrix3Xd points(3, 6);
  EXPECT_THROW(chain.controlPointPositions(data, fr3ReadyPose(), points), DimensionMismatch);
  Eigen::MatrixXd J(6, 6);
  EXPECT_THROW(chain.tipJacobian(data, fr3ReadyPose(), J), DimensionMismatch);
  Eigen::MatrixXd Jp(17, 7);
  EXPECT_THROW(chain.controlPointJacobians(data, fr3ReadyPose(), Jp), DimensionMismatch);
  EXPECT_THROW((void)chain.linkPose(data, 8), InvalidArgument);
  EXPECT_THROW((void)chain.linkPose(data, -1), InvalidArgument);
  EXPECT_THROW((void)chain.frameIndex("fr3_link0"), InvalidArgument);
  EXPECT_THROW((void)chain.parentFromJoint(7), InvalidArgument);
}

TEST(SerialChainScalars, FloatDoubleAndJetAgree) {
  const auto chain = fr3Chain<double>();
  const auto chain_f = fr3Chain<float>();
  const auto chain_j = chain.cast<Jet>();
  auto data = chain.makeData();
  auto data_f = chain_f.makeData();
  auto data_j = chain_j.makeData();
  Rng rng(11);
  double worst_float = 0.0, worst_jet = 0.0;
  for (int trial = 0; trial < 100; ++trial) {
    const Eigen::VectorXd q = testing::randomConfiguration(chain, rng);
    Eigen::Matrix3Xd points(3, 5);
    Eigen::Matrix3Xf points_f(3, 5);
    Eigen::Matrix<Jet, 3, Eigen::Dynamic> points_j(3, 5);
    Eigen::Matrix<Jet, Eigen::Dynamic, 1> q_j(7);
    for (Index i = 0; i < 7; ++i) q_j[i] = Jet(q[i], int(i));
    chain.controlPointPositions(data, q, points);
    chain_f.controlPointPositions(data_f, q.cast<float>(), points_f);
    chain_j.controlPointPositions(data_j, q_j, points_j);
    for (Index m = 0; m < 5; ++m)
      for (Index r = 0; r < 3; ++r) {
        worst_float = std::max(worst_float, std::abs(double(points_f(r, m)) - points(r, m)));
        worst_jet = std::max(worst_jet, std::abs(points_j(r, m).a - points(r, m)));
      }
  }
  EXPECT_LT(worst_float, 2e-6);
  EXPECT_LT(worst_jet, 1e-15);
  ::testing::Test::RecordProperty("worst_float_m", formatMessage(worst_float));
  ::testing::Test::RecordProperty("worst_jet_m", formatMessage(worst_jet));
  EXPECT_EQ(chain_f.controlPointFrames(), chain.controlPointFrames());
  EXPECT_FLOAT_EQ(chain_f.upperLimits()[5], 4.5169f);
}

TEST(SerialChain, OneChainServesSeveralThreadsWithOwnData) {
  const auto chain = fr3Chain();
  constexpr Index kConfigurations = 256;
  Rng rng(5);
  std::vector<Eigen::VectorXd> qs;
  for (Index k = 0; k < kConfigurations; ++k) qs.push_back(testing::randomConfiguration(chain, rng));
  std::vector<Eigen::Matrix3Xd> serial(kConfigurations, Eigen::Matrix3Xd(3, 5));
  auto data = chain.makeData();
  for (Index k = 0; k < kConfigurations; ++k)
    chain.controlPointPositions(data, qs[std::size_t(k)], serial[std::size_t(k)]);

  ThreadPool pool(2);
  std::vector<SerialChain<double>::Data> per_worker(2, chain.makeData());
  std::vector<Eigen::Matrix3Xd> parallel(kConfigurations, Eigen::Matrix3Xd(3, 5));
  pool.parallelFor(kConfigurations, [&](Index k, int worker) {
    chain.controlPointPositions(per_worker[std::size_t(worker)], qs[std::size_t(k)], parallel[std::size_t(k)]);
  });
  for (Index k = 0; k < kConfigurations; ++k) EXPECT_EQ(parallel[std::size_t(k)], serial[std::size_t(k)]);
}

}  // namespace
}  // namespace dse
