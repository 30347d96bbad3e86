// The analytic Jacobians against central differences and against forward-mode autodiff (ceres::Jet)
// through the same chain.

#include <ceres/jet.h>
#include <gtest/gtest.h>

#include "dse/kinematics/fr3.hpp"
#include "dse/urdf/urdf_chain.hpp"
#include "kinematics/chain_samples.hpp"

namespace dse {
namespace {

using Jet = ceres::Jet<double, 8>;  // up to 8 joints

Eigen::Vector3d rotationVector(const Eigen::Matrix3d& r) {
  const Eigen::AngleAxisd aa(r);
  return aa.angle() * aa.axis();
}

// Central differences: linear rows from the tip origin, angular rows from log(R(q+h) R(q-h)^T)/2h.
Eigen::MatrixXd centralDifferenceTipJacobian(const SerialChain<double>& chain, const Eigen::VectorXd& q, double h) {
  auto data = chain.makeData();
  Eigen::MatrixXd J(6, chain.dof());
  for (Index i = 0; i < chain.dof(); ++i) {
    Eigen::VectorXd plus = q, minus = q;
    plus[i] += h, minus[i] -= h;
    const Eigen::Isometry3d a = chain.tipPose(data, plus), b = chain.tipPose(data, minus);
    J.block<3, 1>(0, i) = (a.translation() - b.translation()) / (2 * h);
    J.block<3, 1>(3, i) = rotationVector(a.linear() * b.linear().transpose()) / (2 * h);
  }
  return J;
}

Eigen::MatrixXd centralDifferencePointJacobians(const SerialChain<double>& chain, const Eigen::VectorXd& q, double h) {
  auto data = chain.makeData();
  const Index m = chain.numControlPoints();
  Eigen::Matrix3Xd a(3, m), b(3, m);
  Eigen::MatrixXd J(3 * m, chain.dof());
  for (Index i = 0; i < chain.dof(); ++i) {
    Eigen::VectorXd plus = q, minus = q;
    plus[i] += h, minus[i] -= h;
    chain.controlPointPositions(data, plus, a);
    chain.controlPointPositions(data, minus, b);
    J.col(i) = Eigen::Map<const Eigen::VectorXd>(Eigen::Matrix3Xd((a - b) / (2 * h)).data(), 3 * m);
  }
  return J;
}

Eigen::Matrix<Jet, Eigen::Dynamic, 1> seeded(const Eigen::VectorXd& q) {
  Eigen::Matrix<Jet, Eigen::Dynamic, 1> q_jet(q.size());
  for (Index i = 0; i < q.size(); ++i) q_jet[i] = Jet(q[i], int(i));
  return q_jet;
}

// Autodiff: d p / d q_i from the Jet parts; angular column i = vee(dR/dq_i R^T).
Eigen::MatrixXd autodiffTipJacobian(const SerialChain<Jet>& chain, const Eigen::VectorXd& q) {
  auto data = chain.makeData();
  const auto pose = chain.tipPose(data, seeded(q));
  Eigen::MatrixXd J(6, chain.dof());
  Eigen::Matrix3d r;
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) r(a, b) = pose.linear()(a, b).a;
  for (Index i = 0; i < chain.dof(); ++i) {
    Eigen::Matrix3d dr;
    for (int a = 0; a < 3; ++a) {
      J(a, i) = pose.translation()[a].v[i];
      for (int b = 0; b < 3; ++b) dr(a, b) = pose.linear()(a, b).v[i];
    }
    const Eigen::Matrix3d w = dr * r.transpose();
    J.block<3, 1>(3, i) = Eigen::Vector3d(w(2, 1), w(0, 2), w(1, 0));
  }
  return J;
}

Eigen::MatrixXd autodiffPointJacobians(const SerialChain<Jet>& chain, const Eigen::VectorXd& q) {
  auto data = chain.makeData();
  Eigen::Matrix<Jet, 3, Eigen::Dynamic> points(3, chain.numControlPoints());
  chain.controlPointPositions(data, seeded(q), points);
  Eigen::MatrixXd J(3 * chain.numControlPoints(), chain.dof());
  for (Index m = 0; m < chain.numControlPoints(); ++m)
    for (int a = 0; a < 3; ++a)
      for (Index i = 0; i < chain.dof(); ++i) J(3 * m + a, i) = points(a, m).v[i];
  return J;
}

struct Deviation {
  double finite_difference = 0.0;
  double autodiff = 0.0;
};

Deviation checkJacobians(const SerialChain<double>& chain, int trials, std::uint64_t seed) {
  const auto chain_jet = chain.cast<Jet>();
  auto data = chain.makeData();
  Eigen::MatrixXd J_tip(6, chain.dof()), J_points(3 * chain.numControlPoints(), chain.dof());
  Rng rng(seed);
  Deviation worst;
  for (int trial = 0; trial < trials; ++trial) {
    const Eigen::VectorXd q = testing::randomConfiguration(chain, rng);
    chain.tipJacobian(data, q, J_tip);
    chain.controlPointJacobians(data, q, J_points);
    worst.finite_difference =
        std::max({worst.finite_difference, testing::maxAbs(J_tip - centralDifferenceTipJacobian(chain, q, 1e-6)),
                  testing::maxAbs(J_points - centralDifferencePointJacobians(chain, q, 1e-6))});
    worst.autodiff = std::max({worst.autodiff, testing::maxAbs(J_tip - autodiffTipJacobian(chain_jet, q)),
                               testing::maxAbs(J_points - autodiffPointJacobians(chain_jet, q))});
  }
  ::testing::Test::RecordProperty("worst_finite_difference", formatMessage(worst.finite_difference));
  ::testing::Test::RecordProperty("worst_autodiff", formatMessage(worst.autodiff));
  return worst;
}

TEST(Jacobians, Fr3AgreeWithFiniteDifferencesAndAutodiff) {
  const Deviation d = checkJacobians(fr3Chain(), 100, 21);
  EXPECT_LT(d.finite_difference, 1e-7);
  EXPECT_LT(d.autodiff, 1e-13);
}

TEST(Jacobians, Fr3WithOffsetControlPointsAgree) {
  const auto chain = fr3Chain().withControlPoints({{std::string("fr3_link8"), {0, 0, 0.1034}, 2.0},
                                                   {std::string("fr3_link4"), {0.05, -0.1, 0.02}, 1.0},
                                                   {Index{0}, {0.1, 0.1, 0.0}, 1.0}});
  const Deviation d = checkJacobians(chain, 100, 22);
  EXPECT_LT(d.finite_difference, 1e-7);
  EXPECT_LT(d.autodiff, 1e-13);
}

TEST(Jacobians, MixedArmWithPrismaticAndGeneralAxesAgree) {
  const auto chain = testing::mixedArm().withControlPoints({{std::string("tool"), {0.02, 0.0, 0.05}, 1.0},
                                                            {std::string("l3b"), {0.0, 0.03, 0.0}, 1.0},
                                                            {std::string("l2"), Eigen::Vector3d::Zero(), 1.0},
                                                            {Index{4}, {0.1, 0.0, 0.0}, 1.0}});
  const Deviation d = checkJacobians(chain, 100, 23);
  EXPECT_LT(d.finite_difference, 1e-7);
  EXPECT_LT(d.autodiff, 1e-13);
}

TEST(Jacobians, ColumnsOfJointsBeyondAPointAreZero) {
  const auto chain = fr3Chain();
  auto data = chain.makeData();
  Eigen::MatrixXd J(15, 7);
  chain.controlPointJacobians(data, fr3ReadyPose(), J);
  // fr3_link1's origin, on joint 1's axis, never moves and is not a default control point.
  EXPECT_EQ(chain.controlPointFrames().front(), 2);
  // Point 1 (fr3_link4) is moved by joints 1-3: joint 4 turns about it, joints 5-7 come after it.
  EXPECT_EQ(J.block(3, 3, 3, 4), Eigen::MatrixXd::Zero(3, 4));
  EXPECT_GT(J.block(3, 0, 3, 3).cwiseAbs().colwise().maxCoeff().minCoeff(), 1e-3);
  // The flange (point 4) lies on joint 7's axis; joints 1-6 move it.
  EXPECT_LT(testing::maxAbs(J.block(12, 6, 3, 1)), 1e-15);
  EXPECT_GT(J.block(12, 0, 3, 6).cwiseAbs().colwise().maxCoeff().minCoeff(), 1e-3);
}

}  // namespace
}  // namespace dse
