#include "dse/diffusion/gaussian_score_model.hpp"

#include <gtest/gtest.h>

#include "random_batch.hpp"

#include <cmath>
#include <limits>
#include <numbers>
#include <vector>

#include "dse/rng.hpp"
#include "dse/testing/score_model_properties.hpp"

namespace {

using dse::Batch;
using Real = long double;
using Mixture = dse::GaussianMixtureScoreModel<double>;

const dse::BetaSchedule& cosine() {
  static const auto s = dse::BetaSchedule::cosine(100);
  return s;
}

// A three-component mixture in 2-D, one variance 0 (a point mass in that coordinate).
dse::GaussianMixtureScoreModel<double> threeModes(dse::Index observation_dim = 0) {
  Eigen::MatrixXd means(3, 2), variances(3, 2);
  means << 2.0, -1.0, -3.0, 0.5, 0.0, 4.0;
  variances << 0.5, 1.5, 0.2, 0.0, 2.0, 0.3;
  return {cosine(), Eigen::Vector3d(0.2, 0.5, 0.3), means, variances, observation_dim};
}

// log q_t(x) of the diffused mixture, written out independently in long double.
Real mixtureLogDensity(const dse::GaussianMixtureScoreModel<double>& m, int t, const std::vector<Real>& x) {
  const Real ab = m.schedule().alphaBar(t);
  Real total = 0;
  for (dse::Index k = 0; k < m.numComponents(); ++k) {
    Real log_density = std::log(static_cast<Real>(m.weights()[k]));
    for (std::size_t j = 0; j < x.size(); ++j) {
      const Real s = ab * m.variances()(k, static_cast<dse::Index>(j)) + 1 - ab;
      const Real d = x[j] - std::sqrt(ab) * m.means()(k, static_cast<dse::Index>(j));
      log_density += -0.5L * d * d / s - 0.5L * std::log(2 * std::numbers::pi_v<Real> * s);
    }
    total += std::exp(log_density);
  }
  return std::log(total);
}

TEST(GaussianScoreModel, MatchesTheClosedFormAtEveryStep) {
  const Eigen::Vector3d mean(1.0, -2.0, 0.5), variance(0.25, 4.0, 0.0);
  const dse::GaussianScoreModel<double> model(cosine(), mean, variance);
  const Batch<double> x = dse::test::randomBatch(5, 3, 1, 2.0);
  Batch<double> eps(5, 3);
  for (const int t : {0, 1, 17, 50, 98, 99}) {
    model.predictNoise(x, t, Batch<double>(), eps);
    const Real ab = cosine().alphaBar(t);
    for (int i = 0; i < 5; ++i)
      for (int j = 0; j < 3; ++j) {
        const Real expected = std::sqrt(1 - ab) * (x(i, j) - std::sqrt(ab) * mean[j]) / (ab * variance[j] + 1 - ab);
        ASSERT_NEAR(eps(i, j), static_cast<double>(expected), 1e-14 * (1 + std::abs(static_cast<double>(expected))))
            << "t = " << t;
      }
    EXPECT_TRUE(model.marginalMean(t).isApprox(std::sqrt(cosine().alphaBar(t)) * mean));
    EXPECT_NEAR(model.marginalVariance(t)[1], static_cast<double>(ab * 4 + 1 - ab), 1e-15);
  }
  EXPECT_EQ(model.numTrainSteps(), 100);
  EXPECT_EQ(model.actionDim(), 3);
  EXPECT_EQ(model.observationDim(), 0);
}

// eps = -sqrt(1 - abar_t) grad log q_t, with the gradient by central differences of the density.
TEST(GaussianMixtureScoreModel, IsTweediesNoiseOfTheDiffusedMixture) {
  const auto model = threeModes();
  const Batch<double> x = dse::test::randomBatch(6, 2, 2, 2.5);
  Batch<double> eps(6, 2);
  dse::GaussianMixtureScoreModel<double>::Workspace ws;
  for (const int t : {0, 5, 30, 60, 90, 99}) {
    model.predictNoise(x, t, Batch<double>(), eps, ws);
    const Real ab = cosine().alphaBar(t), h = 1e-5L;
    for (int i = 0; i < 6; ++i)
      for (int j = 0; j < 2; ++j) {
        std::vector<Real> xp{x(i, 0), x(i, 1)}, xm = xp;
        xp[static_cast<std::size_t>(j)] += h;
        xm[static_cast<std::size_t>(j)] -= h;
        const Real grad = (mixtureLogDensity(model, t, xp) - mixtureLogDensity(model, t, xm)) / (2 * h);
        const double expected = static_cast<double>(-std::sqrt(1 - ab) * grad);
        ASSERT_NEAR(eps(i, j), expected, 1e-6 * (1 + std::abs(expected))) << "t = " << t << " row " << i;
      }
  }
}

TEST(GaussianMixtureScoreModel, OneComponentIsTheGaussian) {
  const Eigen::Vector2d mean(3.0, -1.0), variance(0.5, 2.0);
  const dse::GaussianScoreModel<double> gaussian(cosine(), mean, variance);
  const dse::GaussianMixtureScoreModel<double> mixture(cosine(), Eigen::VectorXd::Ones(1), mean.transpose(),
                                                       variance.transpose());
  const Batch<double> x = dse::test::randomBatch(8, 2, 3, 3.0), v = dse::test::randomBatch(8, 2, 4);
  Batch<double> a(8, 2), b(8, 2);
  dse::GaussianMixtureScoreModel<double>::Workspace ws;
  for (const int t : {0, 40, 99}) {
    gaussian.predictNoise(x, t, Batch<double>(), a);
    mixture.predictNoise(x, t, Batch<double>(), b, ws);
    EXPECT_TRUE(b.isApprox(a, 1e-13)) << "t = " << t;
    gaussian.noiseVjp(x, t, Batch<double>(), v, a);
    mixture.noiseVjp(x, t, Batch<double>(), v, b, ws);
    EXPECT_TRUE(b.isApprox(a, 1e-13)) << "t = " << t;
  }
}

// Far from every mode the responsibilities underflow in a naive softmax; log-sum-exp keeps them,
// and the noise is that of the nearest component alone.
TEST(GaussianMixtureScoreModel, StableFarFromTheModes) {
  const auto model = threeModes();
  Batch<double> x(2, 2), eps(2, 2);
  x << 1e3, 1e3, -2e3, 5e2;
  dse::GaussianMixtureScoreModel<double>::Workspace ws;
  model.predictNoise(x, 0, Batch<double>(), eps, ws);
  ASSERT_TRUE(eps.allFinite());
  const Real ab = cosine().alphaBar(0);
  // Row 0: the component with the widest variance along the far direction dominates; check it
  // against every single-component prediction and require a match with one of them.
  for (int i = 0; i < 2; ++i) {
    bool matched = false;
    for (int k = 0; k < 3; ++k) {
      bool all = true;
      for (int j = 0; j < 2; ++j) {
        const Real s = ab * model.variances()(k, j) + 1 - ab;
        const Real e = std::sqrt(1 - ab) * (x(i, j) - std::sqrt(ab) * model.means()(k, j)) / s;
        all = all && std::abs(static_cast<double>(e) - eps(i, j)) <= 1e-9 * std::abs(eps(i, j));
      }
      matched = matched || all;
    }
    EXPECT_TRUE(matched) << "row " << i << ": " << eps.row(i);
  }
}

TEST(GaussianMixtureScoreModel, JacobianIsSymmetric) {
  const auto model = threeModes();
  const Batch<double> x = dse::test::randomBatch(10, 2, 5, 2.0), v = dse::test::randomBatch(10, 2, 6),
                      w = dse::test::randomBatch(10, 2, 7);
  Batch<double> jv(10, 2), jw(10, 2);
  dse::GaussianMixtureScoreModel<double>::Workspace ws;
  for (const int t : {0, 50, 99}) {
    model.noiseVjp(x, t, Batch<double>(), v, jv, ws);
    model.noiseVjp(x, t, Batch<double>(), w, jw, ws);
    for (int i = 0; i < 10; ++i)
      EXPECT_NEAR(jv.row(i).dot(w.row(i)), jw.row(i).dot(v.row(i)), 1e-12 * (1 + std::abs(jv.row(i).dot(w.row(i)))));
  }
}

TEST(GaussianScoreModels, SatisfyTheScoreModelProperties) {
  const dse::GaussianScoreModel<double> gaussian(cosine(), Eigen::Vector3d(1, 2, 3), Eigen::Vector3d(0.5, 1, 0));
  EXPECT_TRUE(dse::testing::scoreModelPropertiesHold(gaussian, {.input_scale = 2.0}));
  EXPECT_TRUE(
      dse::testing::scoreModelPropertiesHold(threeModes(), {.input_scale = 3.0, .steps = {0, 1, 25, 50, 75, 99}}));
  EXPECT_TRUE(dse::testing::scoreModelPropertiesHold(threeModes(4), {.seed = 5}));  // with observations
  // A trajectory-sized mixture (horizon 32 x 7 joints): rows agree with the batch to the default
  // 1000 epsilon (matrix-product kernels differ with the batch size), the VJP to 1e-6.
  dse::Rng rng(3);
  Eigen::MatrixXd means(3, 224), variances(3, 224);
  for (dse::Index k = 0; k < 3; ++k)
    for (dse::Index j = 0; j < 224; ++j) means(k, j) = rng.uniform(-1, 1), variances(k, j) = rng.uniform(0.05, 0.5);
  const Mixture wide(cosine(), Eigen::Vector3d(0.3, 0.3, 0.4), means, variances);
  EXPECT_TRUE(dse::testing::scoreModelPropertiesHold(wide, {.batch = 9, .input_scale = 0.3}));
  // float: the same properties, VJP against differences at a float-sized step.
  EXPECT_TRUE(
      dse::testing::scoreModelPropertiesHold(gaussian.cast<float>(), {.vjp_step = 1e-2, .vjp_tolerance = 1e-3}));
  EXPECT_TRUE(dse::testing::scoreModelPropertiesHold(
      threeModes().cast<float>(), {.batch_tolerance = 1e-6, .vjp_step = 1e-2, .vjp_tolerance = 2e-2}));
}

// The property checks report a broken model (they are not vacuous).
TEST(GaussianScoreModels, PropertyChecksCatchAWrongVjp) {
  struct WrongVjp : dse::GaussianScoreModel<double> {
    using GaussianScoreModel::GaussianScoreModel;
    void noiseVjp(dse::ConstBatchRef<double> a_t, int t, dse::ConstBatchRef<double> obs,
                  dse::ConstBatchRef<double> cotangent, dse::BatchRef<double> grad) const {
      GaussianScoreModel::noiseVjp(a_t, t, obs, cotangent, grad);
      grad *= 1.001;
    }
  };
  const WrongVjp wrong(cosine(), Eigen::Vector2d(1, 2), Eigen::Vector2d(1, 1));
  EXPECT_FALSE(dse::testing::scoreModelPropertiesHold(wrong));
  struct RowCoupled : dse::GaussianScoreModel<double> {
    using GaussianScoreModel::GaussianScoreModel;
    void predictNoise(dse::ConstBatchRef<double> a_t, int t, dse::ConstBatchRef<double> obs,
                      dse::BatchRef<double> eps) const {
      GaussianScoreModel::predictNoise(a_t, t, obs, eps);
      eps.array() += a_t.mean();  // leaks information between rows
    }
  };
  const RowCoupled coupled(cosine(), Eigen::Vector2d(1, 2), Eigen::Vector2d(1, 1));
  const auto result = dse::testing::scoreModelPropertiesHold(coupled, {.check_vjp = false});
  EXPECT_FALSE(result);
  EXPECT_NE(std::string(result.message()).find("batchMatchesRows"), std::string::npos) << result.message();
}

TEST(GaussianScoreModels, RejectBadParametersAndCalls) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(dse::GaussianScoreModel<double>(cosine(), Eigen::Vector2d(0, 0), Eigen::Vector3d(1, 1, 1)),
               dse::DimensionMismatch);
  EXPECT_THROW(dse::GaussianScoreModel<double>(cosine(), Eigen::Vector2d(0, nan), Eigen::Vector2d(1, 1)),
               dse::InvalidArgument);
  EXPECT_THROW(dse::GaussianScoreModel<double>(cosine(), Eigen::Vector2d(0, 0), Eigen::Vector2d(1, -1)),
               dse::InvalidArgument);
  EXPECT_THROW(dse::GaussianScoreModel<double>(cosine(), Eigen::VectorXd(), Eigen::VectorXd()), dse::DimensionMismatch);
  EXPECT_THROW(dse::GaussianScoreModel<double>(cosine(), Eigen::Vector2d(0, 0), Eigen::Vector2d(1, 1), -1),
               dse::InvalidArgument);
  const Eigen::MatrixXd means = Eigen::MatrixXd::Zero(2, 3), variances = Eigen::MatrixXd::Ones(2, 3);
  EXPECT_THROW(dse::GaussianMixtureScoreModel<double>(cosine(), Eigen::Vector2d(0.5, 0.6), means, variances),
               dse::InvalidArgument);
  EXPECT_THROW(dse::GaussianMixtureScoreModel<double>(cosine(), Eigen::Vector2d(1.0, 0.0), means, variances),
               dse::InvalidArgument);
  EXPECT_THROW(dse::GaussianMixtureScoreModel<double>(cosine(), Eigen::Vector3d(0.2, 0.3, 0.5), means, variances),
               dse::DimensionMismatch);
  EXPECT_THROW(
      dse::GaussianMixtureScoreModel<double>(cosine(), Eigen::Vector2d(0.5, 0.5), means, Eigen::MatrixXd::Ones(2, 2)),
      dse::DimensionMismatch);

  const dse::GaussianScoreModel<double> model(cosine(), Eigen::Vector2d(0, 0), Eigen::Vector2d(1, 1), 3);
  Batch<double> x(4, 2), eps(4, 2), obs(4, 3);
  x.setZero();
  obs.setZero();
  EXPECT_NO_THROW(model.predictNoise(x, 0, obs, eps));
  EXPECT_THROW(model.predictNoise(x, 100, obs, eps), dse::InvalidArgument);
  EXPECT_THROW(model.predictNoise(x, -1, obs, eps), dse::InvalidArgument);
  EXPECT_THROW(model.predictNoise(x, 0, Batch<double>(4, 2), eps), dse::DimensionMismatch);
  EXPECT_THROW(model.predictNoise(x, 0, Batch<double>(), eps), dse::DimensionMismatch);  // obs required
  Batch<double> short_eps(3, 2);
  EXPECT_THROW(model.predictNoise(x, 0, obs, short_eps), dse::DimensionMismatch);
  EXPECT_THROW(model.predictNoise(Batch<double>(4, 3), 0, obs, eps), dse::DimensionMismatch);
  EXPECT_THROW(model.noiseVjp(x, 0, obs, Batch<double>(4, 1), eps), dse::DimensionMismatch);
  try {
    model.predictNoise(x, 0, Batch<double>(4, 2), eps);
  } catch (const dse::DimensionMismatch& e) {
    EXPECT_NE(std::string(e.what()).find("obs is 4 x 2, expected 4 x 3"), std::string::npos) << e.what();
  }
}

TEST(GaussianScoreModels, ObservationsAreIgnored) {
  const auto with_obs = threeModes(2);
  const auto without = threeModes();
  const Batch<double> x = dse::test::randomBatch(5, 2, 8, 2.0), obs = dse::test::randomBatch(5, 2, 9, 10.0);
  Batch<double> a(5, 2), b(5, 2);
  dse::GaussianMixtureScoreModel<double>::Workspace ws;
  with_obs.predictNoise(x, 30, obs, a, ws);
  without.predictNoise(x, 30, Batch<double>(), b, ws);
  EXPECT_EQ(a, b);
}

}  // namespace
