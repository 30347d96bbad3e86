#include "dse/kinematics/batched_control_points.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <numbers>
#include <string>
#include <vector>

#include "dse/kinematics/fr3.hpp"
#include "dse/mmd/fk_features.hpp"
#include "forwarding_chain.hpp"
#include "kinematics/chain_samples.hpp"

namespace {

using dse::Batch;
using dse::Index;
using dse::Rng;
using dse::SerialChain;
using dse::testing::maxAbs;
using dse::testing::mixedArm;
using dse::testing::randomConfiguration;

static_assert(dse::BatchedKinematicChain<SerialChain<double>>);
static_assert(dse::BatchedKinematicChain<SerialChain<float>>);
static_assert(dse::BatchedDifferentiableKinematicChain<SerialChain<double>>);
static_assert(!dse::BatchedDifferentiableKinematicChain<dse::testing::DifferentiableForwardingChain>);

// Against libm, double: within one ulp of 1 in absolute terms, and relative for tiny arguments;
// exact at 0; correct (through the fallback) for huge, infinite and NaN arguments.
TEST(LaneSinCos, AgreesWithLibmToAnUlp) {
  constexpr int L = 8;
  Rng rng(11);
  double worst = 0.0;
  const double ranges[] = {1e-8, 0.1, std::numbers::pi / 4, 4.0, 50.0, 1e3, 1e5, dse::kLaneSinCosMaxArgument};
  for (double range : ranges)
    for (int trial = 0; trial < 4000; ++trial) {
      double x[L], s[L], c[L];
      for (double& v : x) v = rng.uniform(-range, range);
      dse::laneSinCos(x, s, c, L);
      for (int l = 0; l < L; ++l) {
        worst = std::max({worst, std::abs(s[l] - std::sin(x[l])), std::abs(c[l] - std::cos(x[l]))});
        if (range < 1e-7) {
          ASSERT_LE(std::abs(s[l] - std::sin(x[l])), 2e-16 * std::abs(x[l])) << x[l];
        }
      }
    }
  EXPECT_LE(worst, std::numeric_limits<double>::epsilon()) << "worst absolute error";
  // The quadrant boundaries and exact multiples of pi/2 (as doubles).
  double x[L] = {0.0,
                 -0.0,
                 std::numbers::pi / 4,
                 -std::numbers::pi / 4,
                 std::numbers::pi / 2,
                 std::numbers::pi,
                 -3 * std::numbers::pi / 2,
                 2 * std::numbers::pi};
  double s[L], c[L];
  dse::laneSinCos(x, s, c, L);
  EXPECT_EQ(s[0], 0.0);
  EXPECT_EQ(c[0], 1.0);
  for (int l = 0; l < L; ++l) {
    EXPECT_NEAR(s[l], std::sin(x[l]), 2.3e-16) << x[l];
    EXPECT_NEAR(c[l], std::cos(x[l]), 2.3e-16) << x[l];
  }
  // Past 2^20 rad, inf and NaN: the whole call takes libm's values.
  double big[L] = {1e7, -3e9, 1.0, 2.0, std::numeric_limits<double>::infinity(), std::nan(""), 1e300, 0.5};
  dse::laneSinCos(big, s, c, L);
  for (int l = 0; l < L; ++l) {
    if (std::isfinite(big[l])) {
      EXPECT_EQ(s[l], std::sin(big[l])) << big[l];
      EXPECT_EQ(c[l], std::cos(big[l])) << big[l];
    } else {
      EXPECT_TRUE(std::isnan(s[l]) && std::isnan(c[l])) << big[l];
    }
  }
}

TEST(LaneSinCos, FloatLanesAreDoubleResultsRounded) {
  constexpr int L = 8;
  Rng rng(12);
  for (int trial = 0; trial < 2000; ++trial) {
    float x[L], s[L], c[L];
    for (float& v : x) v = static_cast<float>(rng.uniform(-20.0, 20.0));
    dse::laneSinCos(x, s, c, L);
    for (int l = 0; l < L; ++l) {
      ASSERT_NEAR(s[l], std::sin(static_cast<double>(x[l])), 6e-8) << x[l];
      ASSERT_NEAR(c[l], std::cos(static_cast<double>(x[l])), 6e-8) << x[l];
    }
  }
}

// Row c of the batched call against the one-configuration call.
template <class Scalar>
double worstDifference(const SerialChain<Scalar>& chain, const Batch<Scalar>& q) {
  Batch<Scalar> batched(q.rows(), 3 * chain.numControlPoints());
  chain.controlPointPositions(q, batched);
  auto data = chain.makeData();
  Eigen::Matrix<Scalar, 3, Eigen::Dynamic> points(3, chain.numControlPoints());
  double worst = 0.0;
  for (Index c = 0; c < q.rows(); ++c) {
    chain.controlPointPositions(data, q.row(c).transpose(), points);
    for (Index m = 0; m < chain.numControlPoints(); ++m)
      for (int a = 0; a < 3; ++a)
        worst = std::max(worst, std::abs(static_cast<double>(batched(c, 3 * m + a) - points(a, m))));
  }
  return worst;
}

template <class Scalar>
Batch<Scalar> randomConfigurations(const SerialChain<Scalar>& chain, Index count, std::uint64_t seed,
                                   double wrap = 0.0) {
  Rng rng(seed);
  Batch<Scalar> q(count, chain.dof());
  for (Index c = 0; c < count; ++c) {
    Eigen::VectorXd qc = randomConfiguration(chain, rng);
    // Angles far outside a turn (diverged samples reach |q| ~ 1e3 rad): same pose, harder reduction.
    for (Index i = 0; i < chain.dof(); ++i)
      if (wrap > 0.0 && chain.jointType(i) != dse::JointType::kPrismatic)
        qc[i] += 2 * std::numbers::pi * std::round(rng.uniform(-wrap, wrap));
    q.row(c) = qc.cast<Scalar>().transpose();
  }
  return q;
}

TEST(BatchedControlPoints, Fr3AgreesWithTheOneConfigurationPath) {
  const auto fr3 = dse::fr3Chain<double>();
  for (Index count : {1, 7, 8, 9, 50, 1003}) {
    EXPECT_LE(worstDifference(fr3, randomConfigurations(fr3, count, 20 + count)), 1e-15) << count;
    EXPECT_LE(worstDifference(fr3, randomConfigurations(fr3, count, 40 + count, 200.0)), 2e-15) << count;
  }
  // The TCP and points off the frame origins.
  const auto tcp = fr3.withControlPoints(
      {{std::string("fr3_link8"), {0, 0, 0.1034}, 2.0}, {Index{3}, {0.1, 0, 0}, 1.0}, {Index{0}, {0, 0.2, 0}, 1.0}});
  EXPECT_LE(worstDifference(tcp, randomConfigurations(tcp, 77, 5)), 1e-15);
}

// The mixed arm takes every branch: general and signed coordinate axes, prismatic joints along both,
// general constant rotations, a fixed tool at the tip.
TEST(BatchedControlPoints, EveryJointKindAgreesWithTheOneConfigurationPath) {
  const auto arm = mixedArm();
  const auto offsets = arm.withControlPoints({{std::string("tool"), {0.01, -0.02, 0.05}, 1.0},
                                              {Index{2}, {0.1, 0.2, -0.3}, 1.0},
                                              {std::string("l2"), {0, 0, 0.1}, 1.0}});
  for (const auto& chain : {arm, offsets})
    for (Index count : {1, 5, 8, 33}) EXPECT_LE(worstDifference(chain, randomConfigurations(chain, count, 3)), 1e-15);
  const auto arm_float = arm.cast<float>();
  EXPECT_LE(worstDifference(arm_float, randomConfigurations(arm_float, 40, 4)), 2e-6);
}

// A row's result does not depend on its lane or on the other rows: any split of a batch gives the
// same bits.
TEST(BatchedControlPoints, ARowsResultDoesNotDependOnItsLane) {
  const auto fr3 = dse::fr3Chain<double>();
  const Batch<double> q = randomConfigurations(fr3, 29, 9);
  Batch<double> all(29, 15);
  fr3.controlPointPositions(q, all);
  for (Index start : {1, 3, 7, 13}) {
    Batch<double> part(29 - start, 15);
    fr3.controlPointPositions(q.bottomRows(29 - start), part);
    ASSERT_EQ(std::memcmp(part.data(), all.row(start).data(), sizeof(double) * part.size()), 0) << start;
  }
}

TEST(BatchedControlPoints, BadArgumentsAreTypedErrors) {
  const auto fr3 = dse::fr3Chain<double>();
  Batch<double> q = Batch<double>::Zero(4, 7), points(4, 15), wrong_points(4, 14);
  EXPECT_THROW(fr3.controlPointPositions(Batch<double>::Zero(4, 6), points), dse::DimensionMismatch);
  EXPECT_THROW(fr3.controlPointPositions(q, wrong_points), dse::DimensionMismatch);
  q(2, 3) = std::nan("");
  try {
    fr3.controlPointPositions(q, points);
    FAIL() << "a NaN joint was accepted";
  } catch (const dse::InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("q(2, 3) (fr3_joint4)"), std::string::npos) << e.what();
  }
  Batch<double> none(0, 15);
  EXPECT_NO_THROW(fr3.controlPointPositions(Batch<double>(0, 7), none));
}

// A chain with only the one-configuration member (dse::testing::ForwardingChain): computeFkFeatures
// takes the waypoint loop for it and the batched call for SerialChain, and the two feature sets
// agree to rounding.
TEST(BatchedControlPoints, FkFeaturesOfBothPathsAgree) {
  const auto fr3 = dse::fr3Chain<double>();
  const dse::testing::ForwardingChain plain(fr3);
  constexpr Index kHorizon = 32;
  Batch<double> trajectories(12, kHorizon * 7);
  const Batch<double> q = randomConfigurations(fr3, 12 * kHorizon, 17, 50.0);
  for (Index i = 0; i < 12; ++i)
    for (Index k = 0; k < kHorizon; ++k) trajectories.row(i).segment(k * 7, 7) = q.row(i * kHorizon + k);
  const dse::FkFeatures batched = dse::computeFkFeatures(fr3, trajectories, kHorizon);
  const dse::FkFeatures looped = dse::computeFkFeatures(plain, trajectories, kHorizon);
  ASSERT_EQ(batched.positions.cols(), looped.positions.cols());
  EXPECT_LE(maxAbs(batched.positions - looped.positions), 2e-15);
  EXPECT_GT(maxAbs(batched.positions), 0.5) << "the features are not trivial";
}

// The batched VJP against J^T g from the one-configuration Jacobians, row by row.
template <class Scalar>
double worstVjpDifference(const SerialChain<Scalar>& chain, const Batch<Scalar>& q, std::uint64_t seed) {
  const Index m3 = 3 * chain.numControlPoints(), n = chain.dof();
  Rng rng(seed);
  Batch<Scalar> g(q.rows(), m3), batched(q.rows(), n);
  for (Index i = 0; i < g.size(); ++i) g.data()[i] = static_cast<Scalar>(rng.normal());
  chain.controlPointVjp(q, g, batched);
  auto data = chain.makeData();
  Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic> jacobian(m3, n);
  double worst = 0.0;
  for (Index c = 0; c < q.rows(); ++c) {
    chain.controlPointJacobians(data, q.row(c).transpose(), jacobian);
    const Eigen::Matrix<Scalar, Eigen::Dynamic, 1> expected = jacobian.transpose() * g.row(c).transpose();
    for (Index j = 0; j < n; ++j) worst = std::max(worst, std::abs(static_cast<double>(batched(c, j) - expected[j])));
  }
  return worst;
}

TEST(BatchedControlPointVjp, Fr3AgreesWithTheJacobians) {
  const auto fr3 = dse::fr3Chain<double>();
  for (Index count : {1, 7, 8, 9, 50}) {
    EXPECT_LE(worstVjpDifference(fr3, randomConfigurations(fr3, count, 60 + count), 1), 1e-14) << count;
    EXPECT_LE(worstVjpDifference(fr3, randomConfigurations(fr3, count, 80 + count, 200.0), 2), 1e-13) << count;
  }
  const auto tcp = fr3.withControlPoints(
      {{std::string("fr3_link8"), {0, 0, 0.1034}, 2.0}, {Index{3}, {0.1, 0, 0}, 1.0}, {Index{0}, {0, 0.2, 0}, 1.0}});
  EXPECT_LE(worstVjpDifference(tcp, randomConfigurations(tcp, 77, 5), 3), 1e-14);
}

// General and signed axes, prismatic joints along both, constant rotations, a fixed tool.
TEST(BatchedControlPointVjp, EveryJointKindAgreesWithTheJacobians) {
  const auto arm = mixedArm();
  const auto offsets = arm.withControlPoints({{std::string("tool"), {0.01, -0.02, 0.05}, 1.0},
                                              {Index{2}, {0.1, 0.2, -0.3}, 1.0},
                                              {std::string("l2"), {0, 0, 0.1}, 1.0}});
  for (const auto& chain : {arm, offsets})
    for (Index count : {1, 5, 8, 33})
      EXPECT_LE(worstVjpDifference(chain, randomConfigurations(chain, count, 3), 4), 1e-14) << count;
  const auto arm_float = arm.cast<float>();
  EXPECT_LE(worstVjpDifference(arm_float, randomConfigurations(arm_float, 40, 4), 5), 2e-5);
}

TEST(BatchedControlPointVjp, ARowsResultDoesNotDependOnItsLane) {
  const auto fr3 = dse::fr3Chain<double>();
  const Batch<double> q = randomConfigurations(fr3, 29, 9);
  Batch<double> g(29, 15), all(29, 7);
  Rng rng(6);
  for (Index i = 0; i < g.size(); ++i) g.data()[i] = rng.normal();
  fr3.controlPointVjp(q, g, all);
  for (Index start : {1, 3, 7, 13}) {
    Batch<double> part(29 - start, 7);
    fr3.controlPointVjp(q.bottomRows(29 - start), g.bottomRows(29 - start), part);
    ASSERT_EQ(std::memcmp(part.data(), all.row(start).data(), sizeof(double) * part.size()), 0) << start;
  }
}

TEST(BatchedControlPointVjp, BadArgumentsAreTypedErrors) {
  const auto fr3 = dse::fr3Chain<double>();
  Batch<double> q = Batch<double>::Zero(4, 7), g = Batch<double>::Zero(4, 15), grad(4, 7), short_grad(3, 7);
  EXPECT_THROW(fr3.controlPointVjp(Batch<double>::Zero(4, 6), g, grad), dse::DimensionMismatch);
  EXPECT_THROW(fr3.controlPointVjp(q, Batch<double>::Zero(4, 14), grad), dse::DimensionMismatch);
  EXPECT_THROW(fr3.controlPointVjp(q, g, short_grad), dse::DimensionMismatch);
  q(1, 5) = std::numeric_limits<double>::infinity();
  try {
    fr3.controlPointVjp(q, g, grad);
    FAIL() << "an infinite joint was accepted";
  } catch (const dse::InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("q(1, 5) (fr3_joint6)"), std::string::npos) << e.what();
  }
}

// pullBackFkGradient takes the batched VJP for the SerialChain and the Jacobians for a chain
// without it; the two gradients agree to rounding.
TEST(BatchedControlPointVjp, FkGradientOfBothPathsAgree) {
  const auto fr3 = dse::fr3Chain<double>();
  const dse::testing::DifferentiableForwardingChain plain(fr3);
  constexpr Index kHorizon = 32;
  Batch<double> trajectories(12, kHorizon * 7), g(12, 5 * kHorizon * 3);
  const Batch<double> q = randomConfigurations(fr3, 12 * kHorizon, 18, 50.0);
  for (Index i = 0; i < 12; ++i)
    for (Index k = 0; k < kHorizon; ++k) trajectories.row(i).segment(k * 7, 7) = q.row(i * kHorizon + k);
  Rng rng(7);
  for (Index i = 0; i < g.size(); ++i) g.data()[i] = rng.normal();
  Batch<double> batched, looped;
  dse::FkFeatureWorkspace<SerialChain<double>> ws_batched(fr3);
  dse::FkFeatureWorkspace<dse::testing::DifferentiableForwardingChain> ws_looped(plain);
  dse::pullBackFkGradient(fr3, trajectories, kHorizon, g, batched, ws_batched);
  dse::pullBackFkGradient(plain, trajectories, kHorizon, g, looped, ws_looped);
  ASSERT_EQ(batched.cols(), looped.cols());
  EXPECT_LE(maxAbs(batched - looped), 1e-13);
  EXPECT_GT(maxAbs(batched), 0.1) << "the gradient is not trivial";
}

}  // namespace
