// docs/design.md's "Extending dse: a checklist", done once for a small new type of each kind: a
// kernel (the inverse multiquadric), a schedule (constant betas), an analytic score model (an
// isotropic Gaussian), a chain (a planar 2-link arm) and a motion primitive (a figure eight). Each
// satisfies its concept, passes its suite from dse/testing, and is used once through the public
// machinery: the model composed with a shipped one and sampled, the chain's FK features of the
// samples, the kernel's MMD-FK of them, the primitive tracked by the demonstration generator.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "dse/diffusion/composition.hpp"
#include "dse/diffusion/gaussian_score_model.hpp"
#include "dse/diffusion/noise_schedule.hpp"
#include "dse/diffusion/noise_tape.hpp"
#include "dse/diffusion/sampler.hpp"
#include "dse/diffusion/sampling_plan.hpp"
#include "dse/diffusion/score_model_arguments.hpp"
#include "dse/kinematics/fr3.hpp"
#include "dse/kinematics/kinematic_chain.hpp"
#include "dse/mmd/fk_features.hpp"
#include "dse/mmd/fk_kernel.hpp"
#include "dse/mmd/kernel.hpp"
#include "dse/mmd/mmd.hpp"
#include "dse/motion/demonstration_generator.hpp"
#include "dse/motion/motion_primitive.hpp"
#include "dse/motion/skill_mixture.hpp"
#include "dse/testing/composed_score_model_properties.hpp"
#include "dse/testing/kernel_properties.hpp"
#include "dse/testing/kinematic_chain_properties.hpp"
#include "dse/testing/motion_primitive_properties.hpp"
#include "dse/testing/noise_schedule_properties.hpp"
#include "dse/testing/score_model_properties.hpp"

namespace {

using dse::Batch;
using dse::ConstBatchRef;
using dse::Index;

// k(r2) = (1 + gamma r2)^(-1/2): positive definite (completely monotone in r2), heavier-tailed
// than the rational quadratic.
template <class Scalar_>
struct InverseMultiquadricKernel {
  using Scalar = Scalar_;
  Scalar g;
  [[nodiscard]] Scalar gamma() const { return g; }
  [[nodiscard]] Scalar value(const Scalar& r2) const { return Scalar(1) / std::sqrt(Scalar(1) + g * r2); }
  [[nodiscard]] Scalar derivative(const Scalar& r2) const {
    const Scalar u = Scalar(1) + g * r2;
    return -g / (Scalar(2) * u * std::sqrt(u));
  }
};
static_assert(dse::Kernel<InverseMultiquadricKernel<double>>);

// beta_t = beta for every t, so alphaBar(t) = (1 - beta)^(t + 1); 0.1 over 100 steps leaves
// alphaBar 3e-5 at the end, so the sampler's start N(0, I) is the last marginal.
struct ConstantBetaSchedule {
  int steps = 100;
  double b = 0.1;
  [[nodiscard]] int numTrainSteps() const { return steps; }
  [[nodiscard]] double beta(int) const { return b; }
  [[nodiscard]] double alpha(int) const { return 1.0 - b; }
  [[nodiscard]] double alphaBar(int t) const { return std::pow(1.0 - b, t + 1); }
};
static_assert(dse::NoiseSchedule<ConstantBetaSchedule>);

// Data N(mu, I) in 2-D: its marginals are N(sqrt(abar_t) mu, I) at every t, and the exact noise
// is eps = sqrt(1 - abar_t) (x - sqrt(abar_t) mu), with the VJP sqrt(1 - abar_t) * cotangent.
struct UnitGaussianScore {
  using Scalar = double;
  ConstantBetaSchedule schedule;
  Eigen::Vector2d mu;
  [[nodiscard]] Index actionDim() const { return 2; }
  [[nodiscard]] Index observationDim() const { return 0; }
  [[nodiscard]] int numTrainSteps() const { return schedule.numTrainSteps(); }
  void predictNoise(ConstBatchRef<double> a_t, int t, ConstBatchRef<double> obs, dse::BatchRef<double> eps) const {
    dse::detail::checkNoiseCall("UnitGaussianScore", 2, 0, t, numTrainSteps(), a_t, obs, eps);
    const double ab = schedule.alphaBar(t);
    eps = std::sqrt(1.0 - ab) * (a_t.rowwise() - std::sqrt(ab) * mu.transpose());
  }
  void noiseVjp(ConstBatchRef<double> a_t, int t, ConstBatchRef<double> obs, ConstBatchRef<double> cotangent,
                dse::BatchRef<double> grad) const {
    dse::detail::checkVjpCall("UnitGaussianScore", 2, 0, t, numTrainSteps(), a_t, obs, cotangent, grad);
    grad = std::sqrt(1.0 - schedule.alphaBar(t)) * cotangent;
  }
};
static_assert(dse::DifferentiableScoreModel<UnitGaussianScore>);

// A planar arm of links 0.4 and 0.3 m in the x-y plane, joints about z; the control points are the
// elbow and the tip.
struct TwoLinkArm {
  using Scalar = double;
  struct Data {};
  static constexpr double l1 = 0.4, l2 = 0.3;
  [[nodiscard]] Index dof() const { return 2; }
  [[nodiscard]] Index numControlPoints() const { return 2; }
  [[nodiscard]] Eigen::VectorXd controlPointWeights() const { return Eigen::Vector2d(0.5, 0.5); }
  [[nodiscard]] Eigen::VectorXd lowerLimits() const { return Eigen::Vector2d::Constant(-std::numbers::pi); }
  [[nodiscard]] Eigen::VectorXd upperLimits() const { return Eigen::Vector2d::Constant(std::numbers::pi); }
  [[nodiscard]] Data makeData() const { return {}; }
  void controlPointPositions(Data&, const Eigen::VectorXd& q, Eigen::Matrix<double, 3, Eigen::Dynamic>& points) const {
    points.resize(3, 2);
    points.col(0) << l1 * std::cos(q[0]), l1 * std::sin(q[0]), 0.0;
    points.col(1) = points.col(0) + Eigen::Vector3d(l2 * std::cos(q[0] + q[1]), l2 * std::sin(q[0] + q[1]), 0.0);
  }
  void controlPointJacobians(Data&, const Eigen::VectorXd& q, Eigen::MatrixXd& J) const {
    const double s1 = std::sin(q[0]), c1 = std::cos(q[0]), s12 = std::sin(q[0] + q[1]), c12 = std::cos(q[0] + q[1]);
    J.setZero(6, 2);
    J(0, 0) = -l1 * s1;
    J(1, 0) = l1 * c1;
    J(3, 0) = -l1 * s1 - l2 * s12;
    J(3, 1) = -l2 * s12;
    J(4, 0) = l1 * c1 + l2 * c12;
    J(4, 1) = l2 * c12;
  }
};
static_assert(dse::DifferentiableKinematicChain<TwoLinkArm>);

// A figure eight of 4 x 2 cm in the base's x-y plane, starting and ending where it began.
struct FigureEight {
  dse::PoseOffset operator()(double s) const {
    const double phase = 2.0 * std::numbers::pi * s;
    return {Eigen::Vector3d(0.02 * std::sin(phase), 0.01 * std::sin(2.0 * phase), 0.0), Eigen::Vector3d::Zero()};
  }
};
static_assert(dse::MotionPrimitive<FigureEight>);

TEST(ExtensionChecklist, EachNewTypePassesItsSuite) {
  EXPECT_TRUE(dse::testing::kernelPropertiesHold(InverseMultiquadricKernel<double>{2.5}));
  EXPECT_TRUE(dse::testing::kernelPropertiesHold(InverseMultiquadricKernel<float>{40.0f}));
  EXPECT_TRUE(dse::testing::noiseSchedulePropertiesHold(ConstantBetaSchedule{}));
  const UnitGaussianScore model{ConstantBetaSchedule{}, Eigen::Vector2d(0.5, -0.25)};
  EXPECT_TRUE(dse::testing::scoreModelPropertiesHold(model));
  EXPECT_TRUE(dse::testing::kinematicChainPropertiesHold(TwoLinkArm{}));
  EXPECT_TRUE(dse::testing::motionPrimitivePropertiesHold(FigureEight{}));
}

TEST(ExtensionChecklist, TheKernelsMmdFkIsItsClosedForm) {
  // One trajectory against one (horizon 1): MMD_b^2 = 2 - 2 sum_m w_m k(|p_m - p'_m|^2), w = 1/2.
  const TwoLinkArm arm;
  Batch<double> a(1, 2), b(1, 2);
  a << 0.3, 0.5;
  b << -0.2, 1.1;
  const dse::FkFeatures fa = dse::computeFkFeatures(arm, a, 1), fb = dse::computeFkFeatures(arm, b, 1);
  const InverseMultiquadricKernel<double> k{3.0};
  const dse::FkKernel<InverseMultiquadricKernel<double>> fk(k, fa);
  TwoLinkArm::Data data;
  Eigen::Matrix<double, 3, Eigen::Dynamic> pa, pb;
  arm.controlPointPositions(data, a.row(0).transpose(), pa);
  arm.controlPointPositions(data, b.row(0).transpose(), pb);
  const double expected =
      2.0 - (k.value((pa.col(0) - pb.col(0)).squaredNorm()) + k.value((pa.col(1) - pb.col(1)).squaredNorm()));
  EXPECT_NEAR(dse::mmdSquaredBiased(fk, fa.positions, fb.positions), expected, 1e-14);
  EXPECT_NEAR(dse::mmdSquaredBiased(fk, fa.positions, fa.positions), 0.0, 1e-15);
}

TEST(ExtensionChecklist, TheModelComposesWithAShippedOneOnTheNewScheduleAndSamples) {
  // Both members have unit variance on the same schedule, so the composed noise is exactly that
  // of N(w1 mu1 + w2 mu2, I): the samples' mean is the weighted mean.
  const ConstantBetaSchedule schedule;
  const UnitGaussianScore mine{schedule, Eigen::Vector2d(0.5, -0.25)};
  const dse::GaussianScoreModel<double, ConstantBetaSchedule> shipped(schedule, Eigen::Vector2d(-0.5, 0.75),
                                                                      Eigen::Vector2d::Ones());
  const dse::Composition<UnitGaussianScore, dse::GaussianScoreModel<double, ConstantBetaSchedule>> composed(
      Eigen::Vector2d(0.25, 0.75), mine, shipped);
  EXPECT_TRUE(dse::testing::composedScoreModelPropertiesHold(composed));
  EXPECT_TRUE(dse::testing::scoreModelPropertiesHold(composed));

  const dse::SamplingPlan plan = dse::makeDdpmPlan(schedule);
  constexpr Index kSamples = 4000;
  const dse::NoiseTape<double> tape(plan, kSamples, 2, 11);
  Batch<double> samples(kSamples, 2);
  dse::sample(composed, plan, tape, Batch<double>(), samples);
  const Eigen::Vector2d mean = samples.colwise().mean().transpose();
  const Eigen::Vector2d expected = 0.25 * Eigen::Vector2d(0.5, -0.25) + 0.75 * Eigen::Vector2d(-0.5, 0.75);
  EXPECT_NEAR(mean[0], expected[0], 4.0 / std::sqrt(double(kSamples)));  // 4 standard errors of N(., 1)
  EXPECT_NEAR(mean[1], expected[1], 4.0 / std::sqrt(double(kSamples)));

  // The samples as joint angles of the arm (horizon 1), scored by the kernel: against another
  // 1000 of the same law MMD_u^2 is about 0 (its spread is ~1/n), against 1000 moved by 0.5 rad it
  // is not.
  const auto featuresOf = [](const Batch<double>& q) { return dse::computeFkFeatures(TwoLinkArm{}, q, 1); };
  const dse::FkFeatures features = featuresOf(samples.topRows(1000));
  const dse::FkKernel<InverseMultiquadricKernel<double>> fk(InverseMultiquadricKernel<double>{10.0}, features);
  const double near =
      dse::mmdSquaredUnbiased(fk, features.positions, featuresOf(samples.middleRows(1000, 1000)).positions);
  const double far = dse::mmdSquaredUnbiased(
      fk, features.positions, featuresOf((samples.middleRows(2000, 1000).array() + 0.5).matrix()).positions);
  EXPECT_LT(std::abs(near), 0.01);
  EXPECT_GT(far, 10.0 * std::abs(near));
}

TEST(ExtensionChecklist, ThePrimitiveIsTrackedByTheDemonstrationGenerator) {
  const auto fr3 = dse::fr3Chain<double>();
  dse::DemonstrationOptions options;
  options.horizon = 9;
  options.seed = 3;
  dse::DemonstrationReport report;
  const dse::TrajectoryDataset demos = dse::generateDemonstrations(
      fr3, dse::fr3ReadyPose(), dse::SkillMixture::of(dse::makeSkill("FigureEight", FigureEight{})), 2, options,
      &report);
  ASSERT_EQ(demos.count(), 2);
  EXPECT_LE(report.max_position_error, options.position_tolerance);
  // Each waypoint's flange sits at the start's plus the primitive's offset at s = k / 8, to the
  // generator's tracking tolerance.
  auto data = fr3.makeData();
  for (Index i = 0; i < demos.count(); ++i) {
    const auto start = fr3.tipPose(data, demos.trajectories().row(i).head(7).transpose());
    for (Index k = 0; k < 9; ++k) {
      const auto reached = fr3.tipPose(data, demos.trajectories().row(i).segment(7 * k, 7).transpose());
      const Eigen::Vector3d offset = reached.translation() - start.translation();
      EXPECT_LE((offset - FigureEight{}(double(k) / 8).position).norm(), 2 * options.position_tolerance)
          << "trajectory " << i << ", waypoint " << k;
    }
  }
}

}  // namespace
