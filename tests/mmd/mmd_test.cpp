// MMD-FK: the estimators against a brute-force reference, the objective's gradient against finite
// differences, unbiasedness, thread-count independence and the permutation test.

#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "dse/mmd/fk_features.hpp"
#include "dse/mmd/fk_kernel.hpp"
#include "dse/mmd/gaussian_kernel.hpp"
#include "dse/mmd/median_heuristic.hpp"
#include "dse/mmd/mmd.hpp"
#include "dse/mmd/permutation_test.hpp"
#include "dse/mmd/rational_quadratic_kernel.hpp"
#include "dse/rng.hpp"
#include "dse/thread_pool.hpp"
#include "planar_arm.hpp"
#include "pool_runs.hpp"

namespace {

using dse::Batch;
using dse::Index;
using dse::testing::armTrajectories;
using dse::testing::PlanarArm;
using Rq = dse::RationalQuadraticKernel<>;

// MMD-FK written out from its definition, independently of the library's feature layout and
// Gram algebra: forward kinematics straight from the chain for every pair, the RQ kernel per
// control point, the squared distance averaged over waypoints, plain loops over pairs.
class BruteForceMmd {
 public:
  BruteForceMmd(const PlanarArm<double>& arm, Index horizon, double gamma)
      : arm_(arm), horizon_(horizon), gamma_(gamma) {}

  double kernel(const Batch<double>& a, Index i, const Batch<double>& b, Index j) const {
    const Eigen::VectorXd w = arm_.controlPointWeights();
    double value = 0.0;
    for (Index m = 0; m < arm_.numControlPoints(); ++m) {
      double d2 = 0.0;
      for (Index k = 0; k < horizon_; ++k) d2 += (point(a, i, k, m) - point(b, j, k, m)).squaredNorm();
      d2 /= static_cast<double>(horizon_);
      value += w[m] * std::pow(1.0 + gamma_ / 2.0 * d2, -2.0);
    }
    return value / w.sum();
  }

  double mmd(const Batch<double>& x, const Batch<double>& y, bool unbiased) const {
    const auto m = static_cast<double>(x.rows()), n = static_cast<double>(y.rows());
    double xx = 0.0, yy = 0.0, xy = 0.0;
    for (Index i = 0; i < x.rows(); ++i)
      for (Index j = 0; j < x.rows(); ++j)
        if (i != j || !unbiased) xx += kernel(x, i, x, j);
    for (Index i = 0; i < y.rows(); ++i)
      for (Index j = 0; j < y.rows(); ++j)
        if (i != j || !unbiased) yy += kernel(y, i, y, j);
    for (Index i = 0; i < x.rows(); ++i)
      for (Index j = 0; j < y.rows(); ++j) xy += kernel(x, i, y, j);
    return unbiased ? xx / (m * (m - 1)) + yy / (n * (n - 1)) - 2 * xy / (m * n)
                    : xx / (m * m) + yy / (n * n) - 2 * xy / (m * n);
  }

 private:
  Eigen::Vector3d point(const Batch<double>& q, Index i, Index k, Index m) const {
    auto data = arm_.makeData();
    const Eigen::VectorXd qk = q.row(i).segment(k * 3, 3).transpose();
    Eigen::Matrix<double, 3, Eigen::Dynamic> points(3, 3);
    arm_.controlPointPositions(data, qk, points);
    return points.col(m);
  }

  const PlanarArm<double>& arm_;
  Index horizon_;
  double gamma_;
};

TEST(MmdFk, EstimatorsMatchBruteForce) {
  const PlanarArm<double> arm;
  const Index horizon = 6;
  dse::Rng rng(21);
  struct Case {
    double offset_y, gamma;
  };
  // Overlapping sets, clearly separated sets, and a wide kernel.
  for (const Case c : {Case{0.0, 20.0}, Case{0.5, 20.0}, Case{0.2, 0.5}}) {
    const Batch<double> qx = armTrajectories(rng, 9, horizon, 0.0);
    const Batch<double> qy = armTrajectories(rng, 5, horizon, c.offset_y);
    const auto fx = dse::computeFkFeatures(arm, qx, horizon), fy = dse::computeFkFeatures(arm, qy, horizon);
    const dse::FkKernel kernel(Rq(c.gamma), fx);
    const BruteForceMmd reference(arm, horizon, c.gamma);
    const double u = reference.mmd(qx, qy, true), v = reference.mmd(qx, qy, false);
    EXPECT_NEAR(dse::mmdSquaredUnbiased(kernel, fx.positions, fy.positions), u, 1e-12) << c.offset_y;
    EXPECT_NEAR(dse::mmdSquaredBiased(kernel, fx.positions, fy.positions), v, 1e-12) << c.offset_y;
    const dse::MmdFkObjective objective(kernel, fy.positions);
    EXPECT_NEAR(objective.value(fx.positions), u, 1e-12) << c.offset_y;
    double yy = 0.0;
    for (Index a = 0; a < qy.rows(); ++a)
      for (Index b = 0; b < qy.rows(); ++b)
        if (a != b) yy += reference.kernel(qy, a, qy, b);
    EXPECT_NEAR(objective.demoTerm(), yy / (5.0 * 4.0), 1e-12);
    EXPECT_GT(v, u);  // the V-statistic's upward bias
  }
}

TEST(MmdFk, NearDuplicateSetsFarFromTheOriginKeepTheirDigits) {
  // Y = X + 1e-5 rad, and both sets moved 20 m away (MMD is translation invariant): d2 ~ 1e-10 m^2
  // against |P|^2 ~ 400 m^2 per waypoint. Without centring, the cancellation in |a|^2 + |b|^2 - 2 a.b
  // would cost ~ gamma * 1e-16 * 400 ~ 2e-11 in every kernel value.
  const PlanarArm<double> arm;
  dse::Rng rng(4);
  const Batch<double> qx = armTrajectories(rng, 6, 4, 1.0);
  Batch<double> qy = qx;
  for (Index i = 0; i < qy.size(); ++i) qy.data()[i] += 1e-5 * rng.normal();
  auto fx = dse::computeFkFeatures(arm, qx, 4), fy = dse::computeFkFeatures(arm, qy, 4);
  for (Index c = 0; c < fx.positions.cols(); ++c) {
    const double shift = c % 3 == 0 ? 16.0 : (c % 3 == 1 ? -12.0 : 0.5);
    fx.positions.col(c).array() += shift;
    fy.positions.col(c).array() += shift;
  }
  const double gamma = 500.0;
  const dse::FkKernel kernel(Rq(gamma), fx);
  const BruteForceMmd reference(arm, 4, gamma);
  const double u = reference.mmd(qx, qy, true);
  EXPECT_NEAR(dse::mmdSquaredUnbiased(kernel, fx.positions, fy.positions), u, 1e-12);
  EXPECT_NEAR(dse::MmdFkObjective(kernel, fy.positions).value(fx.positions), u, 1e-12);
  EXPECT_NEAR(dse::mmdSquaredBiased(kernel, fx.positions, fy.positions), reference.mmd(qx, qy, false), 1e-12);
}

// max_ij |analytic - central difference| / max_ij |analytic| over every entry of X.
template <class K>
double gradientError(const dse::MmdFkObjective<K>& objective, const Batch<double>& x, double step) {
  Batch<double> gradient(x.rows(), x.cols());
  typename dse::MmdFkObjective<K>::Workspace ws;
  objective.valueAndGradient(x, gradient, ws);
  Batch<double> probe = x;
  double worst = 0.0;
  for (Index i = 0; i < x.rows(); ++i)
    for (Index c = 0; c < x.cols(); ++c) {
      probe(i, c) = x(i, c) + step;
      const double plus = objective.value(probe, ws);
      probe(i, c) = x(i, c) - step;
      const double minus = objective.value(probe, ws);
      probe(i, c) = x(i, c);
      worst = std::max(worst, std::abs((plus - minus) / (2 * step) - gradient(i, c)));
    }
  return worst / gradient.cwiseAbs().maxCoeff();
}

TEST(MmdFkObjective, GradientMatchesCentralDifferences) {
  const PlanarArm<double> arm;
  dse::Rng rng(9);
  const auto fx = dse::computeFkFeatures(arm, armTrajectories(rng, 6, 4, 0.0), 4);
  const auto fy = dse::computeFkFeatures(arm, armTrajectories(rng, 4, 4, 0.3), 4);
  const double gamma = dse::medianHeuristicGamma(fx, fy);
  const dse::MmdFkObjective rq(dse::FkKernel(Rq(gamma), fx), fy.positions);
  EXPECT_LT(gradientError(rq, fx.positions, 1e-5), 1e-6);
  const dse::MmdFkObjective gauss(dse::FkKernel(dse::GaussianKernel<>(gamma), fx), fy.positions);
  EXPECT_LT(gradientError(gauss, fx.positions, 1e-5), 1e-6);

  // A control point of weight 0 has a zero gradient block; the others still match.
  const dse::MmdFkObjective reweighted(dse::FkKernel(Rq(gamma), Eigen::Vector3d(1.0, 0.0, 3.0), 4), fy.positions);
  Batch<double> gradient(fx.count(), fx.positions.cols());
  reweighted.valueAndGradient(fx.positions, gradient);
  EXPECT_EQ(gradient.middleCols(12, 12).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_GT(gradient.middleCols(0, 12).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_LT(gradientError(reweighted, fx.positions, 1e-5), 1e-6);
}

// Random features at the reference workload's sizes: M = 6 control points, H = 32.
Batch<double> randomFeatures(dse::Rng& rng, Index count, double shift) {
  Batch<double> f(count, 6 * 32 * 3);
  for (Index i = 0; i < f.size(); ++i) f.data()[i] = 0.3 + shift + 0.05 * rng.normal();
  return f;
}

TEST(MmdFkObjective, BitIdenticalForAnyThreadCountAndWorkspace) {
  dse::Rng rng(17);
  const Batch<double> x = randomFeatures(rng, 50, 0.0), y = randomFeatures(rng, 15, 0.01);
  const dse::MmdFkObjective objective(dse::FkKernel(Rq(500.0), Eigen::VectorXd::Ones(6), 32), y);
  Batch<double> g1(50, x.cols()), g2(50, x.cols());
  const double v1 = dse::test::onPool(1, [&] { return objective.valueAndGradient(x, g1); });
  EXPECT_NEAR(v1, dse::mmdSquaredUnbiased(objective.kernel(), x, y), 1e-13);
  for (const int threads : {2, 3}) {
    bool dispatched = false;
    dse::test::onPool(
        threads,
        [&] {
          decltype(objective)::Workspace ws;
          for (int repeat = 0; repeat < 2; ++repeat) {
            const double v2 = objective.valueAndGradient(x, g2, ws);
            EXPECT_EQ(v1, v2) << threads;
            EXPECT_TRUE(g1 == g2) << threads;
            EXPECT_EQ(objective.value(x, ws), v1) << threads;
          }
          return 0;
        },
        &dispatched);
    EXPECT_TRUE(dispatched) << threads << " threads: the pool ran nothing";
  }
}

TEST(MmdFk, UnbiasedEstimatorAveragesToZeroUnderTheNull) {
  // 300 independent pairs of sets (m = 8, n = 6) from one distribution. MMD^2_u must average to 0
  // within 4 standard errors of the mean (measured: mean 4e-5, SE 5.3e-3); the V-statistic, biased
  // upwards by (1/m + 1/n)(1 - E k(x, x')), must sit far above 0 on the same data (measured 0.21).
  const PlanarArm<double> arm;
  const Index horizon = 8, reps = 300;
  dse::Rng rng(2024);
  const double gamma =
      dse::medianHeuristicGamma(dse::computeFkFeatures(arm, armTrajectories(rng, 20, horizon, 0.0), horizon),
                                dse::computeFkFeatures(arm, armTrajectories(rng, 20, horizon, 0.0), horizon));
  double su = 0, su2 = 0, sv = 0, sv2 = 0;
  for (Index r = 0; r < reps; ++r) {
    const auto fx = dse::computeFkFeatures(arm, armTrajectories(rng, 8, horizon, 0.0), horizon);
    const auto fy = dse::computeFkFeatures(arm, armTrajectories(rng, 6, horizon, 0.0), horizon);
    const dse::FkKernel kernel(Rq(gamma), fx);
    const double u = dse::mmdSquaredUnbiased(kernel, fx.positions, fy.positions);
    const double v = dse::mmdSquaredBiased(kernel, fx.positions, fy.positions);
    su += u, su2 += u * u, sv += v, sv2 += v * v;
  }
  const double n = static_cast<double>(reps);
  const double mean_u = su / n, se_u = std::sqrt((su2 / n - mean_u * mean_u) / (n - 1));
  const double mean_v = sv / n, se_v = std::sqrt((sv2 / n - mean_v * mean_v) / (n - 1));
  RecordProperty("mean_u", std::to_string(mean_u));
  RecordProperty("standard_error_u", std::to_string(se_u));
  RecordProperty("mean_v", std::to_string(mean_v));
  EXPECT_LT(std::abs(mean_u), 4 * se_u) << "mean " << mean_u << ", standard error " << se_u;
  EXPECT_GT(mean_v, 10 * se_v) << "mean " << mean_v << ", standard error " << se_v;
  EXPECT_GT(se_u, 1e-4);  // a real spread: the test could fail
}

TEST(PermutationTest, RejectsClearlyDifferentSets) {
  const PlanarArm<double> arm;
  dse::Rng rng(31);
  const auto fx = dse::computeFkFeatures(arm, armTrajectories(rng, 12, 8, 0.0), 8);
  const auto fy = dse::computeFkFeatures(arm, armTrajectories(rng, 10, 8, 0.4), 8);
  const dse::FkKernel kernel(Rq(dse::medianHeuristicGamma(fx, fy)), fx);
  const auto result = dse::permutationTest(kernel, fx.positions, fy.positions, 499, 7);
  EXPECT_LT(result.p_value, 0.01);
  EXPECT_EQ(result.num_permutations, 499);
  EXPECT_DOUBLE_EQ(result.p_value, (1.0 + static_cast<double>(result.num_at_least)) / 500.0);
  EXPECT_NEAR(result.statistic, dse::mmdSquaredUnbiased(kernel, fx.positions, fy.positions), 1e-14);
}

TEST(PermutationTest, UniformUnderTheNull) {
  // 200 seeds, each with fresh X, Y (m = n = 10) from one distribution and B = 199. Under
  // exchangeability P(p < 0.1) = 19/200 and P(p < 0.5) = 99/200 exactly; the counts are
  // Binomial(200, .) with standard deviations 4.15 and 7.07, tested within 3.5 of them.
  const PlanarArm<double> arm;
  dse::Rng rng(77);
  int below_01 = 0, below_05 = 0;
  double p_sum = 0;
  for (std::uint64_t seed = 0; seed < 200; ++seed) {
    const auto fx = dse::computeFkFeatures(arm, armTrajectories(rng, 10, 6, 0.0), 6);
    const auto fy = dse::computeFkFeatures(arm, armTrajectories(rng, 10, 6, 0.0), 6);
    const dse::FkKernel kernel(Rq(10.0), fx);
    const double p = dse::permutationTest(kernel, fx.positions, fy.positions, 199, seed).p_value;
    below_01 += p < 0.1;
    below_05 += p < 0.5;
    p_sum += p;
  }
  EXPECT_NEAR(below_01, 19.0, 3.5 * 4.15);
  EXPECT_NEAR(below_05, 99.0, 3.5 * 7.07);
  EXPECT_NEAR(p_sum / 200, 0.5025, 3.5 * 0.2887 / std::sqrt(200.0));  // mean of a uniform p-value
}

TEST(PermutationTest, RelabellingsAreUniformSubsets) {
  // Two tight pairs {0, 1}, {2, 3}: only the observed split and its mirror image reach the observed
  // statistic, 2 of the 6 equally likely 2-subsets. Over B = 3000 relabellings the count is
  // Binomial(3000, 1/3): mean 1000, standard deviation 25.8, tested within 4 of them.
  Eigen::Matrix4d gram;
  gram << 1.0, 0.9, 0.1, 0.1,  //
      0.9, 1.0, 0.1, 0.1,      //
      0.1, 0.1, 1.0, 0.9,      //
      0.1, 0.1, 0.9, 1.0;
  const auto result = dse::permutationTest(Eigen::MatrixXd(gram), 2, 3000, 11);
  EXPECT_DOUBLE_EQ(result.statistic, 0.9 + 0.9 - 2 * 0.1);
  EXPECT_NEAR(static_cast<double>(result.num_at_least), 1000.0, 4 * 25.8);
}

TEST(PermutationTest, DeterministicBySeedForAnyThreadCount) {
  const PlanarArm<double> arm;
  dse::Rng rng(5);
  const auto fx = dse::computeFkFeatures(arm, armTrajectories(rng, 8, 6, 0.0), 6);
  const auto fy = dse::computeFkFeatures(arm, armTrajectories(rng, 8, 6, 0.05), 6);
  const dse::FkKernel kernel(Rq(10.0), fx);
  const auto test = [&] { return dse::permutationTest(kernel, fx.positions, fy.positions, 1000, 3); };
  bool dispatched = false;
  const auto one = dse::test::onPool(1, test), two = dse::test::onPool(2, test, &dispatched);
  EXPECT_TRUE(dispatched) << "the two-thread pool ran nothing";
  EXPECT_EQ(one.num_at_least, two.num_at_least);
  EXPECT_NE(one.num_at_least, dse::permutationTest(kernel, fx.positions, fy.positions, 1000, 4).num_at_least);
}

TEST(MmdFk, RejectsBadInput) {
  const dse::FkKernel kernel(Rq(1.0), Eigen::VectorXd::Ones(2), 3);
  const Batch<double> ok = Batch<double>::Zero(4, 18), one_row = Batch<double>::Zero(1, 18);
  EXPECT_THROW((void)dse::mmdSquaredUnbiased(kernel, ok, Batch<double>::Zero(4, 17)), dse::DimensionMismatch);
  EXPECT_THROW((void)dse::mmdSquaredUnbiased(kernel, one_row, ok), dse::InvalidArgument);
  // One target trajectory is a point mass (the held-out search's per-demo groups); none is an error.
  EXPECT_NO_THROW((void)dse::MmdFkObjective(kernel, one_row));
  EXPECT_THROW((void)dse::MmdFkObjective(kernel, Batch<double>::Zero(0, 18)), dse::InvalidArgument);
  const dse::MmdFkObjective objective(kernel, ok);
  EXPECT_THROW((void)objective.value(one_row), dse::InvalidArgument);
  Batch<double> wrong(3, 18);
  EXPECT_THROW(objective.valueAndGradient(ok, wrong), dse::DimensionMismatch);
  Batch<double> nan = ok;
  nan(3, 5) = NAN;
  EXPECT_THROW((void)objective.value(nan), dse::InvalidArgument);
  Batch<double> huge = ok;
  huge(2, 7) = 1e200;  // finite, but its square is not
  EXPECT_THROW((void)objective.value(huge), dse::NumericalError);
  EXPECT_THROW((void)dse::permutationTest(kernel, ok, one_row, 10, 1), dse::InvalidArgument);
  EXPECT_THROW((void)dse::permutationTest(Eigen::MatrixXd::Zero(6, 6), 3, 0, 1), dse::InvalidArgument);
  EXPECT_THROW((void)dse::permutationTest(Eigen::MatrixXd::Zero(6, 5), 3, 10, 1), dse::DimensionMismatch);
}

}  // namespace
