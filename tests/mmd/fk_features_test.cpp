// Kernels, the median heuristic, FK features and the FK kernel.

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>

#include <ceres/jet.h>

#include "dse/kinematics/fr3.hpp"
#include "dse/mmd/fk_features.hpp"
#include "dse/mmd/fk_kernel.hpp"
#include "dse/mmd/gaussian_kernel.hpp"
#include "dse/mmd/median_heuristic.hpp"
#include "dse/mmd/rational_quadratic_kernel.hpp"
#include "dse/rng.hpp"
#include "dse/thread_pool.hpp"
#include "planar_arm.hpp"
#include "pool_runs.hpp"

namespace {

using dse::Batch;
using dse::Index;
using dse::testing::PlanarArm;
using Jet = ceres::Jet<double, 1>;

static_assert(dse::Kernel<dse::RationalQuadraticKernel<float>>);
static_assert(dse::Kernel<dse::RationalQuadraticKernel<Jet>>);
static_assert(dse::Kernel<dse::GaussianKernel<Jet>>);

TEST(RationalQuadraticKernel, ValuesAtKnownDistances) {
  const dse::RationalQuadraticKernel<> k(8.0);
  EXPECT_EQ(k.gamma(), 8.0);
  EXPECT_EQ(k.value(0.0), 1.0);
  EXPECT_DOUBLE_EQ(k.value(2.0 / 8.0), 0.25);        // (1 + 1)^-2
  EXPECT_DOUBLE_EQ(k.value(6.0 / 8.0), 1.0 / 16.0);  // (1 + 3)^-2
  EXPECT_DOUBLE_EQ(k.derivative(0.0), -8.0);         // -gamma
  EXPECT_DOUBLE_EQ(k.derivative(2.0 / 8.0), -1.0);   // -gamma / 2^3
  EXPECT_FLOAT_EQ(dse::RationalQuadraticKernel<float>(8.0f).value(0.25f), 0.25f);
}

TEST(RationalQuadraticKernel, DerivativeIsTheJetDerivativeOfTheValue) {
  for (const double gamma : {0.5, 20.0, 500.0}) {
    const dse::RationalQuadraticKernel<> k(gamma);
    const dse::RationalQuadraticKernel<Jet> kj{Jet(gamma)};
    for (const double r2 : {0.0, 1e-4, 0.01, 0.3, 2.0, 40.0}) {
      const Jet v = kj.value(Jet(r2, 0));
      EXPECT_NEAR(v.a, k.value(r2), 1e-16);
      EXPECT_NEAR(v.v[0], k.derivative(r2), 1e-14 * std::abs(k.derivative(r2)));
      const double h = 1e-6 * std::max(r2, 1e-3);
      EXPECT_NEAR((k.value(r2 + h) - k.value(std::max(r2 - h, 0.0))) / (r2 + h - std::max(r2 - h, 0.0)),
                  k.derivative(r2), 1e-5 * std::abs(k.derivative(r2)));
    }
  }
}

TEST(GaussianKernel, ValuesAndDerivative) {
  const dse::GaussianKernel<> k(3.0);
  EXPECT_EQ(k.value(0.0), 1.0);
  EXPECT_DOUBLE_EQ(k.value(2.0 / 3.0), std::exp(-1.0));
  const dse::GaussianKernel<Jet> kj{Jet(3.0)};
  for (const double r2 : {0.0, 0.1, 1.0, 5.0}) {
    EXPECT_DOUBLE_EQ(k.value(r2), std::exp(-1.5 * r2));
    EXPECT_NEAR(kj.value(Jet(r2, 0)).v[0], k.derivative(r2), 1e-15);
    EXPECT_DOUBLE_EQ(k.derivative(r2), -1.5 * std::exp(-1.5 * r2));
  }
}

TEST(Kernels, RejectNonPositiveOrNonFiniteGamma) {
  for (const double gamma : {0.0, -1.0, std::nan(""), std::numeric_limits<double>::infinity()}) {
    EXPECT_THROW(dse::RationalQuadraticKernel<>{gamma}, dse::InvalidArgument) << gamma;
    EXPECT_THROW(dse::GaussianKernel<>{gamma}, dse::InvalidArgument) << gamma;
  }
}

// Features of points on the x axis: M control points, H waypoints, point i at x = values[i] * (k + 1)
// for waypoint k (control point 0; the others get garbage and weight 0 where asked).
dse::FkFeatures lineFeatures(const std::vector<double>& values, Index horizon, Eigen::VectorXd weights) {
  dse::FkFeatures f;
  f.weights = std::move(weights);
  f.horizon = horizon;
  f.positions = Batch<double>::Zero(static_cast<Index>(values.size()), f.weights.size() * horizon * 3);
  for (Index i = 0; i < f.count(); ++i)
    for (Index k = 0; k < horizon; ++k) {
      f.positions(i, f.column(0, k, 0)) = values[static_cast<std::size_t>(i)] * static_cast<double>(k + 1);
      for (Index m = 1; m < f.numControlPoints(); ++m)
        f.positions(i, f.column(m, k, 1)) = 1e3 * static_cast<double>(i * i + m);
    }
  return f;
}

TEST(MedianHeuristic, KnownSets) {
  const Eigen::VectorXd one = Eigen::VectorXd::Ones(1);
  // Squared distances {1, 9, 4}: median 4, gamma 2 / 4.
  EXPECT_DOUBLE_EQ(dse::medianSquaredDistance(lineFeatures({0, 1, 3}, 1, one)), 4.0);
  EXPECT_DOUBLE_EQ(dse::medianHeuristicGamma(lineFeatures({0, 1}, 1, one), lineFeatures({3}, 1, one)), 0.5);
  // {1, 9, 49, 4, 36, 16}: even count, mean of 9 and 16.
  EXPECT_DOUBLE_EQ(dse::medianSquaredDistance(lineFeatures({0, 1, 3, 7}, 1, one)), 12.5);
  // Waypoint k at (k + 1) x: d2 averaged over H = 2 is (1 + 4) / 2 = 2.5 times the H = 1 value.
  EXPECT_DOUBLE_EQ(dse::medianSquaredDistance(lineFeatures({0, 1, 3}, 2, one)), 10.0);
  // A control point of weight 0 does not count, whatever its positions.
  EXPECT_DOUBLE_EQ(dse::medianSquaredDistance(lineFeatures({0, 1, 3}, 1, Eigen::Vector2d(1.0, 0.0))), 4.0);
  // With weight it does: its distances {1e6, 1.6e7, 9e6} join {1, 9, 4}; median (9 + 1e6) / 2.
  EXPECT_DOUBLE_EQ(dse::medianSquaredDistance(lineFeatures({0, 1, 3}, 1, Eigen::Vector2d(1.0, 1.0))),
                   (9.0 + 1e6) / 2.0);
}

TEST(MedianHeuristic, RejectsBadInput) {
  const Eigen::VectorXd one = Eigen::VectorXd::Ones(1);
  EXPECT_THROW((void)dse::medianSquaredDistance(lineFeatures({0}, 1, one)), dse::InvalidArgument);
  EXPECT_THROW((void)dse::medianSquaredDistance(lineFeatures({0, 1}, 1, one), lineFeatures({2}, 2, one)),
               dse::DimensionMismatch);
  EXPECT_THROW((void)dse::medianHeuristicGamma(lineFeatures({2, 2, 2}, 1, one), lineFeatures({2}, 1, one)),
               dse::NumericalError);
  auto bad = lineFeatures({0, 1}, 1, one);
  bad.positions(1, 0) = NAN;
  EXPECT_THROW((void)dse::medianSquaredDistance(bad), dse::InvalidArgument);
}

TEST(FkFeatures, EqualHandComputedPositions) {
  const PlanarArm<double> arm;  // lengths 0.5, 0.4, 0.3; weights 1, 1, 2
  const double h = PlanarArm<double>::kBaseHeight;
  Batch<double> q(1, 2 * 3);
  q << std::numbers::pi / 2, -std::numbers::pi / 2, std::numbers::pi / 2,  // waypoint 0
      0.0, 0.0, 0.0;                                                       // waypoint 1
  const dse::FkFeatures f = dse::computeFkFeatures(arm, q, 2);
  ASSERT_EQ(f.positions.rows(), 1);
  ASSERT_EQ(f.positions.cols(), 3 * 2 * 3);
  EXPECT_EQ(f.horizon, 2);
  EXPECT_EQ(f.weights, Eigen::Vector3d(1.0, 1.0, 2.0));
  const double expected[2][3][3] = {{{0.0, 0.5, h}, {0.4, 0.5, h}, {0.4, 0.8, h}},
                                    {{0.5, 0.0, h}, {0.9, 0.0, h}, {1.2, 0.0, h}}};
  for (Index k = 0; k < 2; ++k)
    for (Index m = 0; m < 3; ++m)
      for (Index c = 0; c < 3; ++c)
        EXPECT_NEAR(f.positions(0, (m * 2 + k) * 3 + c), expected[k][m][c], 1e-15) << k << m << c;
}

TEST(FkFeatures, FloatChainGivesDoubleFeatures) {
  dse::Rng rng(3);
  const Batch<double> q = dse::testing::armTrajectories(rng, 5, 4, 0.1);
  const dse::FkFeatures fd = dse::computeFkFeatures(PlanarArm<double>(), q, 4);
  const dse::FkFeatures ff = dse::computeFkFeatures(PlanarArm<float>(), q.cast<float>(), 4);
  EXPECT_LT((fd.positions - ff.positions).cwiseAbs().maxCoeff(), 1e-6);
  EXPECT_GT((fd.positions - ff.positions).cwiseAbs().maxCoeff(), 0.0);  // really float arithmetic
}

TEST(FkFeatures, ThreadCountDoesNotChangeTheBits) {
  dse::Rng rng(11);
  const Batch<double> q = dse::testing::armTrajectories(rng, 37, 16, -0.2);
  const PlanarArm<double> arm;
  const dse::FkFeatures one = dse::test::onPool(1, [&] { return dse::computeFkFeatures(arm, q, 16); });
  for (const int threads : {2, 3}) {
    bool dispatched = false;
    dse::test::onPool(
        threads,
        [&] {
          dse::FkFeatureWorkspace<PlanarArm<double>> workspace(arm);
          dse::FkFeatures many;
          for (int repeat = 0; repeat < 2; ++repeat) {  // the second pass reuses workspace and output
            dse::computeFkFeatures(arm, q, 16, many, workspace);
            EXPECT_TRUE(many.positions == one.positions) << threads << " threads";
          }
          return 0;
        },
        &dispatched);
    EXPECT_TRUE(dispatched) << threads << " threads: the pool ran nothing";
  }
}

TEST(FkFeatures, RejectsBadInput) {
  const PlanarArm<double> arm, other;
  Batch<double> q = Batch<double>::Zero(2, 4 * 3);
  EXPECT_THROW((void)dse::computeFkFeatures(arm, q, 3), dse::DimensionMismatch);
  EXPECT_THROW((void)dse::computeFkFeatures(arm, q, 0), dse::InvalidArgument);
  dse::FkFeatureWorkspace<PlanarArm<double>> workspace(other);
  dse::FkFeatures out;
  EXPECT_THROW(dse::computeFkFeatures(arm, q, 4, out, workspace), dse::InvalidArgument);
  q(1, 2 * 3 + 0) = NAN;
  try {
    (void)dse::computeFkFeatures(arm, q, 4);
    ADD_FAILURE() << "no exception";
  } catch (const dse::InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("trajectory 1, waypoint 2, joint 0"), std::string::npos) << e.what();
  }
}

// FR3 trajectories near the ready pose and a random feature cotangent G: pullBackFkGradient gives
// the gradient of <G, features(q)>, checked against central differences of computeFkFeatures.
struct PullBackCase {
  dse::SerialChain<double> chain = dse::fr3Chain();
  Index horizon = 5;
  Batch<double> q, g;
  explicit PullBackCase(Index count) {
    dse::Rng rng(21);
    q.resize(count, horizon * 7);
    const Eigen::VectorXd ready = dse::fr3ReadyPose();
    for (Index r = 0; r < count; ++r)
      for (Index c = 0; c < q.cols(); ++c) q(r, c) = ready[c % 7] + 0.3 * rng.normal();
    g.resize(count, chain.numControlPoints() * horizon * 3);
    for (Index i = 0; i < g.size(); ++i) g.data()[i] = rng.normal();
  }
};

TEST(FkFeatures, PullBackIsTheGradientOfTheFeaturesAlongACotangent) {
  PullBackCase c(3);
  Batch<double> grad;
  dse::FkFeatureWorkspace<dse::SerialChain<double>> workspace(c.chain);
  dse::pullBackFkGradient(c.chain, c.q, c.horizon, c.g, grad, workspace);
  ASSERT_EQ(grad.rows(), 3);
  ASSERT_EQ(grad.cols(), c.horizon * 7);
  const auto f = [&](const Batch<double>& q) {
    return (dse::computeFkFeatures(c.chain, q, c.horizon).positions.array() * c.g.array()).sum();
  };
  const double h = 1e-6;
  for (Index r = 0; r < 3; ++r)
    for (Index col = 0; col < c.q.cols(); ++col) {
      Batch<double> plus = c.q, minus = c.q;
      plus(r, col) += h;
      minus(r, col) -= h;
      EXPECT_NEAR(grad(r, col), (f(plus) - f(minus)) / (2.0 * h), 1e-7) << "row " << r << ", column " << col;
    }
}

TEST(FkFeatures, PullBackIsBitIdenticalOnAnyThreadCount) {
  PullBackCase c(23);
  Batch<double> one;
  dse::test::onPool(1, [&] {
    dse::FkFeatureWorkspace<dse::SerialChain<double>> workspace(c.chain);
    dse::pullBackFkGradient(c.chain, c.q, c.horizon, c.g, one, workspace);
    return 0;
  });
  bool dispatched = false;
  dse::test::onPool(
      2,
      [&] {
        dse::FkFeatureWorkspace<dse::SerialChain<double>> workspace(c.chain);
        Batch<double> two;
        dse::pullBackFkGradient(c.chain, c.q, c.horizon, c.g, two, workspace);
        EXPECT_TRUE(two == one);
        return 0;
      },
      &dispatched);
  EXPECT_TRUE(dispatched);
}

TEST(FkFeatures, PullBackRejectsShapesThatDisagree) {
  PullBackCase c(2);
  Batch<double> grad;
  dse::FkFeatureWorkspace<dse::SerialChain<double>> workspace(c.chain), other(c.chain);
  EXPECT_THROW(dse::pullBackFkGradient(c.chain, c.q, c.horizon + 1, c.g, grad, workspace), dse::DimensionMismatch);
  EXPECT_THROW(dse::pullBackFkGradient(c.chain, c.q, c.horizon, c.g.leftCols(3), grad, workspace),
               dse::DimensionMismatch);
  EXPECT_THROW(dse::pullBackFkGradient(c.chain, c.q, 0, c.g, grad, workspace), dse::InvalidArgument);
  const dse::SerialChain<double> second = dse::fr3Chain();
  EXPECT_THROW(dse::pullBackFkGradient(second, c.q, c.horizon, c.g, grad, other), dse::InvalidArgument);
}

TEST(FkKernel, GramMatchesPairwiseEvaluationAndIsExactOnTheDiagonal) {
  dse::Rng rng(5);
  const PlanarArm<double> arm;
  auto fa = dse::computeFkFeatures(arm, dse::testing::armTrajectories(rng, 7, 8, 0.0), 8);
  auto fb = dse::computeFkFeatures(arm, dse::testing::armTrajectories(rng, 4, 8, 0.3), 8);
  // 30 m from the origin: uncentred Gram products would lose ~1e-12 to cancellation.
  fa.positions.array() += 30.0;
  fb.positions.array() += 30.0;
  const dse::FkKernel kernel(dse::RationalQuadraticKernel<>(20.0), fa);
  EXPECT_DOUBLE_EQ(kernel.weights().sum(), 1.0);
  EXPECT_DOUBLE_EQ(kernel.weights()[2], 0.5);
  const Eigen::MatrixXd ab = kernel.gram(fa.positions, fb.positions);
  const Eigen::MatrixXd aa = kernel.gram(fa.positions);
  for (Index i = 0; i < 7; ++i) {
    EXPECT_EQ(aa(i, i), 1.0);
    for (Index j = 0; j < 4; ++j) EXPECT_NEAR(ab(i, j), kernel(fa.positions.row(i), fb.positions.row(j)), 1e-14);
    for (Index j = 0; j < 7; ++j) {
      EXPECT_EQ(aa(i, j), aa(j, i));
      EXPECT_NEAR(aa(i, j), kernel(fa.positions.row(i), fa.positions.row(j)), 1e-14);
    }
  }
  EXPECT_LT(ab.maxCoeff(), 0.99);  // the sets are apart: the test sees real kernel values
  EXPECT_GT(ab.minCoeff(), 0.01);
}

TEST(FkKernel, SquaredDistanceIsAveragedOverTheHorizon) {
  // Repeating every waypoint twice doubles H and leaves every d2_m, hence K_FK, unchanged.
  dse::Rng rng(8);
  const PlanarArm<double> arm;
  const Batch<double> q = dse::testing::armTrajectories(rng, 3, 5, 0.0);
  Batch<double> doubled(3, 10 * 3);
  for (Index k = 0; k < 10; ++k) doubled.middleCols(k * 3, 3) = q.middleCols((k / 2) * 3, 3);
  const auto f5 = dse::computeFkFeatures(arm, q, 5);
  const auto f10 = dse::computeFkFeatures(arm, doubled, 10);
  const dse::FkKernel k5(dse::RationalQuadraticKernel<>(30.0), f5), k10(dse::RationalQuadraticKernel<>(30.0), f10);
  for (Index m = 0; m < 3; ++m)
    EXPECT_NEAR(k5.squaredDistance(m, f5.positions.row(0), f5.positions.row(1)),
                k10.squaredDistance(m, f10.positions.row(0), f10.positions.row(1)), 1e-15);
  EXPECT_NEAR((k5.gram(f5.positions) - k10.gram(f10.positions)).cwiseAbs().maxCoeff(), 0.0, 1e-14);
}

TEST(FkKernel, RejectsBadWeightsAndFeatures) {
  const dse::RationalQuadraticKernel<> rq(1.0);
  EXPECT_THROW((dse::FkKernel(rq, Eigen::Vector2d(1.0, -0.5), 4)), dse::InvalidArgument);
  EXPECT_THROW((dse::FkKernel(rq, Eigen::Vector2d(0.0, 0.0), 4)), dse::InvalidArgument);
  EXPECT_THROW((dse::FkKernel(rq, Eigen::Vector2d(1.0, NAN), 4)), dse::InvalidArgument);
  EXPECT_THROW((dse::FkKernel(rq, Eigen::Vector2d(1.0, 1.0), 0)), dse::InvalidArgument);
  const dse::FkKernel kernel(rq, Eigen::Vector2d(1.0, 1.0), 4);
  EXPECT_EQ(kernel.featureDim(), 24);
  EXPECT_THROW((void)kernel.gram(Batch<double>::Zero(3, 23)), dse::DimensionMismatch);
  Batch<double> f = Batch<double>::Zero(3, 24);
  f(2, 17) = INFINITY;
  try {
    (void)kernel.gram(f);
    ADD_FAILURE() << "no exception";
  } catch (const dse::InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("row 2, control point 1, waypoint 1, coordinate 2"), std::string::npos)
        << e.what();
  }
}

}  // namespace
