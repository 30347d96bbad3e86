#include "dse/testing/kinematic_chain_properties.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>
#include <sstream>
#include <string>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "dse/kinematics/fr3.hpp"
#include "dse/kinematics/kinematic_chain.hpp"
#include "dse/kinematics/serial_chain.hpp"
#include "dse/urdf/urdf_chain.hpp"

#if __has_include(<ceres/jet.h>)
#include <ceres/jet.h>
#define DSE_TEST_HAS_JET 1
#endif

namespace {

using dse::Index;
using ::testing::HasSubstr;

// A planar 2-link arm in the x-y plane (links 0.4 m and 0.3 m, joints about z), written by hand
// against the concepts; Break selects one deliberate bug.
enum class Break { kNone, kLinearSign, kAngularSign, kPoseRounding, kPointJacobian, kNegativeWeight, kLimits };

template <Break kBreak>
struct PlanarArm {
  using Scalar = double;
  using Pose = Eigen::Transform<double, 3, Eigen::Isometry>;
  struct Data {
    Eigen::Vector2d last_q = Eigen::Vector2d::Zero();  // scratch only
  };
  static constexpr double l1 = 0.4, l2 = 0.3;

  Index dof() const { return 2; }
  Index numControlPoints() const { return 2; }
  Eigen::VectorXd controlPointWeights() const {
    return kBreak == Break::kNegativeWeight ? Eigen::Vector2d(1.5, -0.5) : Eigen::Vector2d(0.5, 0.5);
  }
  Eigen::VectorXd lowerLimits() const { return Eigen::Vector2d(-2.5, kBreak == Break::kLimits ? 1.0 : -2.5); }
  Eigen::VectorXd upperLimits() const { return Eigen::Vector2d(2.5, kBreak == Break::kLimits ? -1.0 : 2.5); }
  Data makeData() const { return {}; }

  // Columns: the elbow, the tip.
  void controlPointPositions(Data& data, const Eigen::VectorXd& q,
                             Eigen::Matrix<double, 3, Eigen::Dynamic>& points) const {
    data.last_q = q;
    points.resize(3, 2);
    points.col(0) << l1 * std::cos(q[0]), l1 * std::sin(q[0]), 0.0;
    points.col(1) << l1 * std::cos(q[0]) + l2 * std::cos(q[0] + q[1]), l1 * std::sin(q[0]) + l2 * std::sin(q[0] + q[1]),
        0.0;
  }

  void controlPointJacobians(Data& data, const Eigen::VectorXd& q, Eigen::MatrixXd& J) const {
    data.last_q = q;
    const double s1 = std::sin(q[0]), c1 = std::cos(q[0]), s12 = std::sin(q[0] + q[1]), c12 = std::cos(q[0] + q[1]);
    J.setZero(6, 2);
    J(0, 0) = -l1 * s1;
    J(1, 0) = l1 * c1;
    J(3, 0) = -l1 * s1 - l2 * s12;
    J(3, 1) = -l2 * s12;
    J(4, 0) = l1 * c1 + l2 * c12;
    J(4, 1) = kBreak == Break::kPointJacobian ? -l2 * c12 : l2 * c12;
  }

  Pose tipPose(Data& data, const Eigen::VectorXd& q) const {
    data.last_q = q;
    Pose pose = Pose::Identity();
    pose.linear() = Eigen::AngleAxisd(q[0] + q[1], Eigen::Vector3d::UnitZ()).toRotationMatrix();
    pose.translation() << l1 * std::cos(q[0]) + l2 * std::cos(q[0] + q[1]),
        l1 * std::sin(q[0]) + l2 * std::sin(q[0] + q[1]), 0.0;
    return pose;
  }

  Pose tipPoseAndJacobian(Data& data, const Eigen::VectorXd& q, Eigen::Matrix<double, 6, Eigen::Dynamic>& J) const {
    Pose pose = tipPose(data, q);
    if (kBreak == Break::kPoseRounding)  // the same x by the angle-sum formula: off by an ulp or so
      pose.translation().x() =
          l1 * std::cos(q[0]) + l2 * (std::cos(q[0]) * std::cos(q[1]) - std::sin(q[0]) * std::sin(q[1]));
    const double s1 = std::sin(q[0]), c1 = std::cos(q[0]), s12 = std::sin(q[0] + q[1]), c12 = std::cos(q[0] + q[1]);
    J.setZero(6, 2);
    J(0, 0) = -l1 * s1 - l2 * s12;
    J(0, 1) = -l2 * s12;
    J(1, 0) = l1 * c1 + l2 * c12;
    J(1, 1) = kBreak == Break::kLinearSign ? -l2 * c12 : l2 * c12;  // d y / d q1 = l2 cos(q0 + q1)
    J(5, 0) = 1.0;
    J(5, 1) = kBreak == Break::kAngularSign ? -1.0 : 1.0;
    return pose;
  }
};

static_assert(dse::ManipulatorChain<PlanarArm<Break::kNone>>);
static_assert(dse::DifferentiableKinematicChain<PlanarArm<Break::kNone>>);

// The arm seen as a plain KinematicChain (no Jacobians, no tip): only the base checks apply.
struct PositionsOnly {
  using Scalar = double;
  using Data = PlanarArm<Break::kNone>::Data;
  PlanarArm<Break::kNone> arm;
  Index dof() const { return arm.dof(); }
  Index numControlPoints() const { return arm.numControlPoints(); }
  Eigen::VectorXd controlPointWeights() const { return arm.controlPointWeights(); }
  Eigen::VectorXd lowerLimits() const {
    return Eigen::Vector2d(-std::numeric_limits<double>::infinity(), -1.0);
  }  // unlimited joint 0
  Eigen::VectorXd upperLimits() const { return Eigen::Vector2d(std::numeric_limits<double>::infinity(), 1.0); }
  Data makeData() const { return {}; }
  void controlPointPositions(Data& data, const Eigen::VectorXd& q,
                             Eigen::Matrix<double, 3, Eigen::Dynamic>& points) const {
    arm.controlPointPositions(data, q, points);
  }
};
static_assert(dse::KinematicChain<PositionsOnly> && !dse::DifferentiableKinematicChain<PositionsOnly> &&
              !dse::ManipulatorChain<PositionsOnly>);

// Positions that depend on the Data's history: not deterministic.
struct Stateful : PositionsOnly {
  struct Data {
    int calls = 0;
  };
  Data makeData() const { return {}; }
  void controlPointPositions(Data& data, const Eigen::VectorXd& q,
                             Eigen::Matrix<double, 3, Eigen::Dynamic>& points) const {
    PlanarArm<Break::kNone>::Data inner;
    arm.controlPointPositions(inner, q, points);
    points(2, 1) = 1e-9 * data.calls++;
  }
};
static_assert(dse::KinematicChain<Stateful>);

std::string message(const ::testing::AssertionResult& r) { return r.message(); }

// The number printed right after `marker` in text (NaN if the marker is missing).
double numberAfter(const std::string& text, const std::string& marker) {
  const auto at = text.find(marker);
  if (at == std::string::npos) return std::numeric_limits<double>::quiet_NaN();
  return std::stod(text.substr(at + marker.size()));
}

std::string number(double x) {
  std::ostringstream out;
  out.precision(17);
  out << x;
  return out.str();
}

TEST(KinematicChainProperties, Fr3Holds) {
  const auto chain = dse::fr3Chain<double>();
  ASSERT_EQ(chain.dof(), 7);
  EXPECT_TRUE(dse::testing::kinematicChainPropertiesHold(chain));
  EXPECT_TRUE(dse::testing::kinematicChainPropertiesHold(chain, {.configurations = 32, .seed = 11}));
  EXPECT_TRUE(dse::testing::kinematicChainPropertiesHold(dse::fr3Chain<float>()));
  EXPECT_TRUE(dse::testing::kinematicChainPropertiesHold(dse::fr3Chain<float>(), {.configurations = 32, .seed = 5}));
}

TEST(KinematicChainProperties, UrdfFr3Holds) {
  const auto chain = dse::loadUrdfChain(dse::fr3UrdfPath());
  ASSERT_EQ(chain.dof(), 7);
  EXPECT_TRUE(dse::testing::kinematicChainPropertiesHold(chain, {.configurations = 16}));
  EXPECT_TRUE(dse::testing::kinematicChainPropertiesHold(dse::loadUrdfChain<float>(dse::fr3UrdfPath())));
}

#ifdef DSE_TEST_HAS_JET
TEST(KinematicChainProperties, JetFr3Holds) {
  EXPECT_TRUE(dse::testing::kinematicChainPropertiesHold(dse::fr3Chain<double>().cast<ceres::Jet<double, 7>>()));
}
#endif

TEST(KinematicChainProperties, ConfigurationsStayWithinTheLimits) {
  const auto chain = dse::fr3Chain<double>();
  const auto qs = dse::testing::randomChainConfigurations(chain, 200, 3, 1e-3);
  ASSERT_EQ(qs.size(), 200u);
  for (const auto& q : qs)
    for (Index i = 0; i < 7; ++i) {
      EXPECT_GE(q[i], chain.lowerLimits()[i] + 1e-3);
      EXPECT_LE(q[i], chain.upperLimits()[i] - 1e-3);
    }
  // Unlimited joints: within [-pi, pi].
  for (const auto& q : dse::testing::randomChainConfigurations(PositionsOnly{}, 200, 3)) {
    EXPECT_LE(std::abs(q[0]), std::numbers::pi);
    EXPECT_LE(std::abs(q[1]), 1.0);
  }
  // The same seed, the same configurations.
  EXPECT_EQ(dse::testing::randomChainConfigurations(chain, 4, 9)[3],
            dse::testing::randomChainConfigurations(chain, 4, 9)[3]);
}

TEST(KinematicChainProperties, HandWrittenArmHolds) {
  EXPECT_TRUE(dse::testing::kinematicChainPropertiesHold(PlanarArm<Break::kNone>{}));
  EXPECT_TRUE(dse::testing::kinematicChainPropertiesHold(PlanarArm<Break::kNone>{}, {.configurations = 64, .seed = 1}));
  EXPECT_TRUE(dse::testing::kinematicChainPropertiesHold(PositionsOnly{}));
}

TEST(KinematicChainProperties, WrongSignTipJacobianFails) {
  const PlanarArm<Break::kLinearSign> arm;
  const auto r = dse::testing::kinematicChainPropertiesHold(arm);
  EXPECT_FALSE(r);
  // The first configuration the suite draws, and the entry the bug flips: J(1, 1) = -l2 cos(q0 + q1).
  const auto q =
      dse::testing::randomChainConfigurations(arm, 8, 0, std::cbrt(std::numeric_limits<double>::epsilon()))[0];
  EXPECT_THAT(message(r), HasSubstr("tipJacobianMatchesCentralDifferences at q = [" + number(q[0]) + ", " +
                                    number(q[1]) + "]: linear row 1, joint 1: J is " +
                                    number(-0.3 * std::cos(q[0] + q[1])) + ", central difference "))
      << message(r);
  // The central difference has the other sign.
  EXPECT_NEAR(numberAfter(message(r), ", central difference "), 0.3 * std::cos(q[0] + q[1]), 1e-9) << message(r);
}

TEST(KinematicChainProperties, WrongSignAngularJacobianFails) {
  const auto r = dse::testing::kinematicChainPropertiesHold(PlanarArm<Break::kAngularSign>{});
  EXPECT_FALSE(r);
  EXPECT_THAT(message(r), HasSubstr(": angular row 5, joint 1: J is -1, central difference ")) << message(r);
  EXPECT_NEAR(numberAfter(message(r), "central difference "), 1.0, 1e-9) << message(r);
}

TEST(KinematicChainProperties, TipPoseRoundedDifferentlyFails) {
  const auto r = dse::testing::kinematicChainPropertiesHold(PlanarArm<Break::kPoseRounding>{});
  EXPECT_FALSE(r);
  EXPECT_THAT(message(r), HasSubstr("tipPoseAndJacobianMatchTipPose at q = [")) << message(r);
  EXPECT_THAT(message(r), HasSubstr("the pose of tipPoseAndJacobian differs from tipPose, entry (0, 3) is "))
      << message(r);
  EXPECT_THAT(message(r), HasSubstr("(tolerance 0)")) << message(r);
}

TEST(KinematicChainProperties, WrongControlPointJacobianFails) {
  const auto r = dse::testing::kinematicChainPropertiesHold(PlanarArm<Break::kPointJacobian>{});
  EXPECT_FALSE(r);
  EXPECT_THAT(message(r), HasSubstr("controlPointJacobiansMatchCentralDifferences at q = [")) << message(r);
  EXPECT_THAT(message(r), HasSubstr("]: J against central differences, entry (4, 1) is ")) << message(r);
  // Without the Jacobian checks the same arm passes.
  EXPECT_TRUE(
      dse::testing::kinematicChainPropertiesHold(PlanarArm<Break::kPointJacobian>{}, {.check_jacobians = false}));
}

TEST(KinematicChainProperties, BadStructureFails) {
  const auto weight = dse::testing::kinematicChainPropertiesHold(PlanarArm<Break::kNegativeWeight>{});
  EXPECT_FALSE(weight);
  EXPECT_THAT(message(weight), HasSubstr("kinematicChainStructureIsValid: weight 1 is -0.5, expected finite and >= 0"))
      << message(weight);
  const auto limits = dse::testing::kinematicChainPropertiesHold(PlanarArm<Break::kLimits>{});
  EXPECT_FALSE(limits);
  EXPECT_THAT(message(limits), HasSubstr("kinematicChainStructureIsValid: joint 1: lower limit 1 is not <= upper "
                                         "limit -1"))
      << message(limits);
}

TEST(KinematicChainProperties, StatefulPositionsFail) {
  const auto r = dse::testing::kinematicChainPropertiesHold(Stateful{});
  EXPECT_FALSE(r);
  EXPECT_THAT(message(r), HasSubstr("controlPointPositionsAreDeterministic at q = [")) << message(r);
  EXPECT_THAT(message(r), HasSubstr(", the same Data again: entry (2, 1) is 1.0000000000000001e-09, expected 0"))
      << message(r);
}

TEST(KinematicChainProperties, ThrowingChainFailsInsteadOfCrashing) {
  // A SerialChain refuses a Data of another chain; the property reports it.
  struct WrongData {
    using Scalar = double;
    using Data = dse::SerialChain<double>::Data;
    dse::SerialChain<double> chain = dse::fr3Chain<double>();
    Index dof() const { return chain.dof(); }
    Index numControlPoints() const { return chain.numControlPoints(); }
    const Eigen::VectorXd& controlPointWeights() const { return chain.controlPointWeights(); }
    const Eigen::VectorXd& lowerLimits() const { return chain.lowerLimits(); }
    const Eigen::VectorXd& upperLimits() const { return chain.upperLimits(); }
    Data makeData() const { return Data{}; }  // empty: forwardKinematics throws DimensionMismatch
    void controlPointPositions(Data& data, const Eigen::VectorXd& q,
                               Eigen::Matrix<double, 3, Eigen::Dynamic>& p) const {
      chain.controlPointPositions(data, q, p);
    }
  };
  const auto r = dse::testing::kinematicChainPropertiesHold(WrongData{});
  EXPECT_FALSE(r);
  EXPECT_THAT(message(r), HasSubstr("controlPointPositionsAreDeterministic: threw SerialChain::")) << message(r);
}

// The hand-written arm with the batched calls of BatchedDifferentiableKinematicChain, each broken on
// request: kFirstRowOnly gives every row row 0's points, kElbowDropped leaves the elbow's cotangent
// out of the VJP.
enum class BatchBreak { kNone, kFirstRowOnly, kElbowDropped };

template <BatchBreak kBreak>
struct BatchedArm : PlanarArm<Break::kNone> {
  void controlPointPositions(Data& data, const Eigen::VectorXd& q,
                             Eigen::Matrix<double, 3, Eigen::Dynamic>& points) const {
    PlanarArm<Break::kNone>::controlPointPositions(data, q, points);
  }
  void controlPointPositions(const dse::Batch<double>& q, dse::Batch<double>& points) const {
    Data data;
    Eigen::Matrix<double, 3, Eigen::Dynamic> one(3, 2);
    for (Index c = 0; c < q.rows(); ++c) {
      PlanarArm<Break::kNone>::controlPointPositions(
          data, q.row(kBreak == BatchBreak::kFirstRowOnly ? 0 : c).transpose(), one);
      points.row(c) = one.reshaped().transpose();
    }
  }
  void controlPointVjp(const dse::Batch<double>& q, const dse::Batch<double>& cotangent,
                       dse::Batch<double>& grad) const {
    Data data;
    Eigen::MatrixXd J;
    for (Index c = 0; c < q.rows(); ++c) {
      controlPointJacobians(data, q.row(c).transpose(), J);
      Eigen::VectorXd g = cotangent.row(c).transpose();
      if (kBreak == BatchBreak::kElbowDropped) g.head<3>().setZero();
      grad.row(c) = (J.transpose() * g).transpose();
    }
  }
};
static_assert(dse::BatchedDifferentiableKinematicChain<BatchedArm<BatchBreak::kNone>>);

TEST(KinematicChainProperties, BatchedPathsHoldForSerialChainsAndTheHandWrittenArm) {
  static_assert(dse::BatchedDifferentiableKinematicChain<dse::SerialChain<double>>);
  static_assert(dse::BatchedDifferentiableKinematicChain<dse::SerialChain<float>>);
  // Fr3Holds and UrdfFr3Holds run both batched checks on SerialChains; here 33 rows (4 full lanes
  // of 8 and one more) at the tolerance tests/kinematics/batched_control_points_test.cpp holds.
  const auto chain = dse::fr3Chain<double>();
  EXPECT_TRUE(dse::testing::batchedPositionsMatchOneConfiguration(
      chain, dse::testing::randomChainConfigurations(chain, 33, 4), 1e-15));
  EXPECT_TRUE(dse::testing::kinematicChainPropertiesHold(BatchedArm<BatchBreak::kNone>{}));
  EXPECT_TRUE(dse::testing::kinematicChainPropertiesHold(BatchedArm<BatchBreak::kNone>{}, {.configurations = 33}));
}

TEST(KinematicChainProperties, BrokenBatchedPathsFail) {
  const auto first = dse::testing::kinematicChainPropertiesHold(BatchedArm<BatchBreak::kFirstRowOnly>{});
  EXPECT_FALSE(first);
  EXPECT_THAT(message(first), HasSubstr("batchedPositionsMatchOneConfiguration at row 1 of 8")) << message(first);
  const auto elbow = dse::testing::kinematicChainPropertiesHold(BatchedArm<BatchBreak::kElbowDropped>{});
  EXPECT_FALSE(elbow);
  EXPECT_THAT(message(elbow), HasSubstr("controlPointVjpMatchesJacobianTranspose at row 0 of 8")) << message(elbow);
  // One configuration: row 0 is the only row, and the fault cannot show.
  EXPECT_TRUE(dse::testing::batchedPositionsMatchOneConfiguration(
      BatchedArm<BatchBreak::kFirstRowOnly>{},
      dse::testing::randomChainConfigurations(BatchedArm<BatchBreak::kNone>{}, 1, 1), 0.0));
}

}  // namespace
