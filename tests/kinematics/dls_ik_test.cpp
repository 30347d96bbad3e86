#include "dse/kinematics/dls_ik.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <complex>
#include <numbers>

#include "dse/kinematics/fr3.hpp"
#include "kinematics/chain_samples.hpp"

namespace dse {
namespace {

bool withinLimits(const SerialChain<double>& chain, const Eigen::VectorXd& q) {
  return (q.array() >= chain.lowerLimits().array()).all() && (q.array() <= chain.upperLimits().array()).all();
}

// A reachable target: the flange pose at a random configuration within +-0.5 rad of the ready pose.
Eigen::Isometry3d targetNearReady(const SerialChain<double>& chain, SerialChain<double>::Data& data, Rng& rng) {
  Eigen::VectorXd q = fr3ReadyPose();
  for (Index i = 0; i < 7; ++i)
    q[i] = std::clamp(q[i] + rng.uniform(-0.5, 0.5), chain.lowerLimits()[i], chain.upperLimits()[i]);
  return chain.tipPose(data, q);
}

double orientationError(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return Eigen::AngleAxisd(a * b.transpose()).angle();
}

void expectConvergesNearReady(IkMode mode) {
  const auto chain = fr3Chain();
  auto data = chain.makeData();
  IkWorkspace<double> workspace(chain);
  IkOptions options;
  options.mode = mode;
  Rng rng(mode == IkMode::kPose ? 41 : 42);
  int worst_iterations = 0;
  double worst_position = 0.0, worst_orientation = 0.0;
  for (int trial = 0; trial < 200; ++trial) {
    const Eigen::Isometry3d target = targetNearReady(chain, data, rng);
    const IkResult<double> result = solveIk(chain, data, target, fr3ReadyPose(), options, workspace);
    ASSERT_TRUE(result.converged) << "trial " << trial << ": " << result.position_error << " m, "
                                  << result.orientation_error << " rad after " << result.iterations;
    // Independently of the solver's own report: FK of its answer.
    const Eigen::Isometry3d reached = chain.tipPose(data, result.q);
    worst_position = std::max(worst_position, (reached.translation() - target.translation()).norm());
    worst_orientation = std::max(worst_orientation, orientationError(reached.linear(), target.linear()));
    worst_iterations = std::max(worst_iterations, result.iterations);

    // The same iteration by hand through dlsStep: every iterate within the limits, same answer.
    Eigen::VectorXd q = fr3ReadyPose();
    for (int k = 0; k < result.iterations; ++k) {
      (void)dlsStep(chain, data, target, q, options, workspace);
      ASSERT_TRUE(withinLimits(chain, q)) << "trial " << trial << ", iterate " << k << ": " << q.transpose();
    }
    EXPECT_EQ(q, result.q);
  }
  EXPECT_LT(worst_position, 1e-3);
  if (mode == IkMode::kPose) {
    EXPECT_LT(worst_orientation, 0.01);
  }
  EXPECT_LE(worst_iterations, 50);
  ::testing::Test::RecordProperty("worst_iterations", worst_iterations);
  ::testing::Test::RecordProperty("worst_position_m", formatMessage(worst_position));
  ::testing::Test::RecordProperty("worst_orientation_rad", formatMessage(worst_orientation));
}

TEST(DlsIk, PoseTargetsNearReadyConvergeWithinLimits) { expectConvergesNearReady(IkMode::kPose); }

TEST(DlsIk, PositionTargetsNearReadyConvergeWithinLimits) { expectConvergesNearReady(IkMode::kPosition); }

TEST(DlsIk, UnreachableTargetStopsAtTheLimitsAndSaysSo) {
  const auto chain = fr3Chain();
  auto data = chain.makeData();
  Eigen::Isometry3d far = chain.tipPose(data, fr3ReadyPose());
  far.translation() = Eigen::Vector3d(1.5, 0.0, 0.5);  // beyond the FR3's reach (0.855 m)
  IkOptions options;
  options.max_iterations = 300;
  IkWorkspace<double> workspace(chain);
  Eigen::VectorXd q = fr3ReadyPose();
  for (int k = 0; k < options.max_iterations; ++k) {
    (void)dlsStep(chain, data, far, q, options, workspace);
    ASSERT_TRUE(withinLimits(chain, q)) << "iterate " << k << ": " << q.transpose();
  }
  const IkResult<double> result = solveIk(chain, data, far, fr3ReadyPose(), options);
  EXPECT_FALSE(result.converged);
  EXPECT_EQ(result.iterations, 300);
  EXPECT_TRUE(withinLimits(chain, result.q));
  EXPECT_GT(result.position_error, 0.5);
  EXPECT_LT(result.position_error, 0.8) << "it still reaches towards the target";
  ::testing::Test::RecordProperty("final_position_error_m", formatMessage(result.position_error));
}

TEST(DlsIk, TargetBeyondALimitStopsExactlyAtIt) {
  // A planar arm (links 0.5 m and 0.4 m) whose elbow cannot straighten, q2 in [0.5, 2]: the target
  // at full stretch is out of reach, and the closest it can get is the elbow at 0.5 rad, pointed at
  // the target, |0.5 + 0.4 e^(0.5 i)| = 0.87243 m from the shoulder.
  const JointSpec shoulder{
      "shoulder", JointType::kRevolute, "upper", Eigen::Isometry3d::Identity(), Eigen::Vector3d::UnitZ(), -3.0, 3.0,
      1.0};
  const JointSpec elbow{"elbow",
                        JointType::kRevolute,
                        "fore",
                        originFromXyzRpy({0.5, 0, 0}, {0, 0, 0}),
                        Eigen::Vector3d::UnitZ(),
                        0.5,
                        2.0,
                        1.0};
  const JointSpec tool{"tool_joint", JointType::kFixed, "tool", originFromXyzRpy({0.4, 0, 0}, {0, 0, 0})};
  const auto chain = SerialChain<double>::fromJoints("base", {shoulder, elbow, tool});
  auto data = chain.makeData();
  IkWorkspace<double> workspace(chain);
  IkOptions options;
  options.mode = IkMode::kPosition;
  Eigen::Isometry3d target = Eigen::Isometry3d::Identity();
  target.translation() = Eigen::Vector3d(0.9, 0, 0);
  Eigen::VectorXd q(2);
  q << 0.0, 1.5;
  int at_limit = 0;
  for (int k = 0; k < 100; ++k) {
    (void)dlsStep(chain, data, target, q, options, workspace);
    ASSERT_TRUE(withinLimits(chain, q)) << "iterate " << k << ": " << q.transpose();
    at_limit += q[1] == 0.5;
  }
  EXPECT_EQ(q[1], 0.5);
  EXPECT_GT(at_limit, 50) << "iterates with the elbow held at its limit";
  const IkResult<double> result = solveIk(chain, data, target, Eigen::Vector2d(0.0, 1.5), options);
  EXPECT_FALSE(result.converged);
  EXPECT_EQ(result.q[1], 0.5);
  const double closest = 0.9 - std::abs(std::complex<double>(0.5) + 0.4 * std::polar(1.0, 0.5));
  EXPECT_NEAR(result.position_error, closest, 1e-6);
}

TEST(DlsIk, StartOutsideTheLimitsIsClampedFirst) {
  const auto chain = fr3Chain();
  auto data = chain.makeData();
  Eigen::VectorXd goal = fr3ReadyPose();
  goal[3] = -0.4;
  const Eigen::Isometry3d target = chain.tipPose(data, goal);
  Eigen::VectorXd start = fr3ReadyPose();
  start[3] = 0.5;  // joint 4 must stay in [-3.0421, -0.1518]
  IkOptions one_step;
  one_step.max_iterations = 1;
  const IkResult<double> first = solveIk(chain, data, target, start, one_step);
  EXPECT_LE(first.q[3], -0.1518);
  EXPECT_GE(first.q[3], -0.1518 - one_step.max_step);
  const IkResult<double> result = solveIk(chain, data, target, start);
  EXPECT_TRUE(result.converged);
  EXPECT_TRUE(withinLimits(chain, result.q));
}

TEST(DlsIk, NullSpacePullMovesTowardsMidRangeWithoutDisturbingTheTask) {
  const auto chain = fr3Chain();
  auto data = chain.makeData();
  const Eigen::Matrix<double, 7, 1> mid = 0.5 * (chain.lowerLimits() + chain.upperLimits());
  Rng rng(43);
  IkOptions with_pull, without_pull;
  with_pull.mode = without_pull.mode = IkMode::kPosition;
  without_pull.null_space_gain = 0.0;
  double closer = 0.0;
  for (int trial = 0; trial < 20; ++trial) {
    const Eigen::Isometry3d target = targetNearReady(chain, data, rng);
    const auto a = solveIk(chain, data, target, fr3ReadyPose(), with_pull);
    const auto b = solveIk(chain, data, target, fr3ReadyPose(), without_pull);
    ASSERT_TRUE(a.converged && b.converged);
    const Eigen::Matrix<double, 7, 1> qa = a.q, qb = b.q;
    closer += (qb - mid).norm() - (qa - mid).norm();
  }
  EXPECT_GT(closer / 20, 0.05) << "mean gain in distance to mid-range, rad";
  ::testing::Test::RecordProperty("mean_gain_towards_mid_range_rad", formatMessage(closer / 20));
}

TEST(DlsIk, DlsStepTracksAMovingTarget) {
  // The flange follows a 5 cm circle in 2 s at the ready orientation, one step per 1 ms tick.
  const auto chain = fr3Chain();
  auto data = chain.makeData();
  IkWorkspace<double> workspace(chain);
  const Eigen::Isometry3d start = chain.tipPose(data, fr3ReadyPose());
  Eigen::VectorXd q = fr3ReadyPose();
  double worst = 0.0;
  constexpr int kTicks = 2000;
  for (int tick = 0; tick <= kTicks; ++tick) {
    const double phase = 2 * std::numbers::pi * tick / kTicks;
    Eigen::Isometry3d target = start;
    target.translation() += 0.05 * Eigen::Vector3d(std::cos(phase) - 1.0, std::sin(phase), 0.0);
    const IkError<double> error = dlsStep(chain, data, target, q, {}, workspace);
    if (tick > 0) worst = std::max(worst, error.position);  // lag behind the target before the step
    ASSERT_TRUE(withinLimits(chain, q));
  }
  // The target moves 0.157 mm per tick; a full-gain step leaves a lag of about one tick's motion.
  EXPECT_LT(worst, 2e-4);
  ::testing::Test::RecordProperty("worst_lag_m", formatMessage(worst));
  EXPECT_GT(worst, 1e-5) << "the error is measured before the step, so it cannot be zero";
}

TEST(DlsIk, FloatChainConvergesToo) {
  const auto chain = fr3Chain<float>();
  auto data = chain.makeData();
  const Eigen::VectorXf target_q = (fr3ReadyPose() + Eigen::VectorXd::Constant(7, 0.2)).cast<float>();
  const auto target = chain.tipPose(data, target_q);
  const IkResult<float> result = solveIk(chain, data, target, Eigen::VectorXf(fr3ReadyPose().cast<float>()));
  EXPECT_TRUE(result.converged);
  EXPECT_LT(result.position_error, 1e-4f);
}

TEST(DlsIk, InvalidArgumentsAreRejected) {
  const auto chain = fr3Chain();
  auto data = chain.makeData();
  const Eigen::Isometry3d target = chain.tipPose(data, fr3ReadyPose());
  const Eigen::VectorXd start = fr3ReadyPose();
  const auto expectInvalid = [&](IkOptions o, const char* what) {
    EXPECT_THROW((void)solveIk(chain, data, target, start, o), InvalidArgument) << what;
  };
  IkOptions o;
  o.damping = 0.0;
  expectInvalid(o, "damping 0");
  o = {}, o.position_gain = 1.5;
  expectInvalid(o, "gain > 1");
  o = {}, o.orientation_gain = 0.0;
  expectInvalid(o, "gain 0");
  o = {}, o.null_space_gain = -1.0;
  expectInvalid(o, "negative pull");
  o = {}, o.max_step = 0.0;
  expectInvalid(o, "step 0");
  o = {}, o.max_iterations = 0;
  expectInvalid(o, "no iterations");
  o = {}, o.position_tolerance = NAN;
  expectInvalid(o, "NaN tolerance");
  Eigen::Isometry3d bad = target;
  bad.translation().x() = NAN;
  EXPECT_THROW((void)solveIk(chain, data, bad, start), InvalidArgument);
  EXPECT_THROW((void)solveIk(chain, data, target, Eigen::VectorXd::Zero(6)), DimensionMismatch);
  const auto other = SerialChain<double>::fromJoints(
      "base", {{"j", JointType::kRevolute, "l", Eigen::Isometry3d::Identity(), Eigen::Vector3d::UnitZ(), -1, 1, 1}});
  IkWorkspace<double> wrong(other);
  Eigen::VectorXd q = start;
  EXPECT_THROW((void)dlsStep(chain, data, target, q, {}, wrong), DimensionMismatch);
}

}  // namespace
}  // namespace dse
