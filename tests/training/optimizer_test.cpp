#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <numbers>
#include <vector>

#include "dse/rng.hpp"
#include "dse/squared_norm.hpp"
#include "dse/thread_pool.hpp"
#include "dse/training/adam.hpp"
#include "dse/training/ema.hpp"
#include "dse/training/gradient_clipping.hpp"
#include "dse/training/learning_rate_schedule.hpp"

namespace {

using dse::Index;
using dse::Vector;

TEST(Adam, FirstTwoStepsFollowTheFormula) {
  const dse::AdamOptions options{0.01, 0.9, 0.999, 1e-8, 0.0};
  dse::Adam<double> adam(3, options);
  Vector<double> theta(3), g1(3), g2(3);
  theta << 1.0, -2.0, 0.5;
  g1 << 0.3, -4.0, 1e-9;
  g2 << -0.1, 2.0, 5.0;
  const Vector<double> theta0 = theta;
  adam.step(theta, g1);
  // Step 1: m_hat = g, v_hat = g^2, so each coordinate moves lr * g / (|g| + eps).
  for (Index i = 0; i < 3; ++i) EXPECT_NEAR(theta[i], theta0[i] - 0.01 * g1[i] / (std::abs(g1[i]) + 1e-8), 1e-15) << i;
  const Vector<double> theta1 = theta;
  adam.step(theta, g2);
  for (Index i = 0; i < 3; ++i) {
    const double m = 0.9 * 0.1 * g1[i] + 0.1 * g2[i];
    const double v = 0.999 * 0.001 * g1[i] * g1[i] + 0.001 * g2[i] * g2[i];
    const double m_hat = m / (1 - 0.81), v_hat = v / (1 - 0.999 * 0.999);
    EXPECT_NEAR(theta[i], theta1[i] - 0.01 * m_hat / (std::sqrt(v_hat) + 1e-8), 1e-15) << i;
  }
  EXPECT_EQ(adam.stepCount(), 2);
}

TEST(Adam, ConvergesOnAnIllConditionedQuadratic) {
  // f(x) = 0.5 sum a_i (x_i - c_i)^2 with curvatures spanning three decades.
  const Index n = 20;
  Vector<double> a(n), c(n), x = Vector<double>::Zero(n);
  dse::Rng rng(3);
  for (Index i = 0; i < n; ++i) {
    a[i] = std::pow(10.0, -1.0 + 3.0 * static_cast<double>(i) / (n - 1));
    c[i] = rng.uniform(-3.0, 3.0);
  }
  const int steps = 3000;
  const dse::WarmupCosineSchedule lr(0.1, 0, steps, 0.0);
  dse::Adam<double> adam(n);
  for (int k = 0; k < steps; ++k) {
    const Vector<double> g = a.cwiseProduct(x - c);
    adam.step(x, g, lr(k));
  }
  EXPECT_LT((x - c).cwiseAbs().maxCoeff(), 1e-4);
}

TEST(Adam, DecoupledWeightDecayShrinksGeometrically) {
  Vector<double> theta(2), zero = Vector<double>::Zero(2);
  theta << 3.0, -1.5;
  dse::Adam<double> adamw(2, {0.1, 0.9, 0.999, 1e-8, 0.01});
  for (int k = 0; k < 50; ++k) adamw.step(theta, zero);
  EXPECT_NEAR(theta[0], 3.0 * std::pow(1.0 - 0.1 * 0.01, 50), 1e-14);
  EXPECT_NEAR(theta[1], -1.5 * std::pow(1.0 - 0.1 * 0.01, 50), 1e-14);
  Vector<double> still(2);
  still << 3.0, -1.5;
  dse::Adam<double> adam(2, {0.1, 0.9, 0.999, 1e-8, 0.0});
  for (int k = 0; k < 50; ++k) adam.step(still, zero);
  EXPECT_EQ(still[0], 3.0);  // plain Adam leaves a zero-gradient parameter alone
}

TEST(Adam, RejectsBadInput) {
  EXPECT_THROW(dse::Adam<float>(3, {1e-3, 1.0, 0.999, 1e-8, 0.0}), dse::InvalidArgument);
  EXPECT_THROW(dse::Adam<float>(3, {1e-3, 0.9, 0.999, 0.0, 0.0}), dse::InvalidArgument);
  EXPECT_THROW(dse::Adam<float>(3, {-1.0, 0.9, 0.999, 1e-8, 0.0}), dse::InvalidArgument);
  dse::Adam<float> adam(3);
  Vector<float> theta = Vector<float>::Ones(3), g = Vector<float>::Ones(3);
  EXPECT_THROW(adam.step(theta, Vector<float>::Ones(2)), dse::DimensionMismatch);
  g[1] = std::numeric_limits<float>::infinity();
  EXPECT_THROW(adam.step(theta, g), dse::NumericalError);
  EXPECT_EQ(adam.stepCount(), 0);
  EXPECT_EQ(theta, Vector<float>::Ones(3));
}

// A gradient handed over block by block, formed in the buffer as the sum of two parts, steps to
// the bits of the stored sum; the blocks cover every entry once, none longer than kBlock.
TEST(Adam, BlockwiseGradientGivesTheStoredGradientsBits) {
  const Index n = 3 * dse::Adam<float>::kBlock + 77;
  dse::Rng rng(9);
  Vector<float> theta(n), first(n), second(n);
  for (Index i = 0; i < n; ++i) {
    theta[i] = static_cast<float>(rng.normal());
    first[i] = static_cast<float>(rng.normal());
    second[i] = static_cast<float>(rng.normal(0.0, 1e-3));
  }
  const dse::AdamOptions options{1e-2, 0.9, 0.999, 1e-8, 1e-3};
  dse::Adam<float> stored(n, options), blockwise(n, options);
  Vector<float> a = theta, b = theta;
  dse::ThreadPool pool(2);
  const dse::ThreadPoolScope scope(&pool);
  for (int step = 0; step < 3; ++step) {
    const Vector<float> sum = first + second;
    stored.step(a, sum, 1e-2);
    std::vector<int> seen(static_cast<std::size_t>(n), 0);
    blockwise.stepOnFiniteBlocks(b, 1e-2, [&](Index begin, Index size, float* buffer) {
      EXPECT_LE(size, dse::Adam<float>::kBlock);
      for (Index i = 0; i < size; ++i) {
        buffer[i] = first[begin + i] + second[begin + i];
        ++seen[static_cast<std::size_t>(begin + i)];
      }
      return static_cast<const float*>(buffer);
    });
    for (Index i = 0; i < n; ++i) ASSERT_EQ(seen[static_cast<std::size_t>(i)], 1) << i;
    ASSERT_EQ(std::memcmp(a.data(), b.data(), sizeof(float) * n), 0) << "step " << step;
    first *= -0.5f;
  }
  EXPECT_EQ(blockwise.stepCount(), 3);
  EXPECT_EQ(std::memcmp(stored.secondMoment().data(), blockwise.secondMoment().data(), sizeof(float) * n), 0);
  EXPECT_GT((a - theta).cwiseAbs().maxCoeff(), 1e-3f);
}

TEST(WarmupCosineSchedule, ValuesAtGivenSteps) {
  const double peak = 1e-3, floor = 1e-5;
  const dse::WarmupCosineSchedule lr(peak, 10, 110, floor);
  EXPECT_DOUBLE_EQ(lr(0), 1e-4);
  EXPECT_DOUBLE_EQ(lr(4), 5e-4);
  EXPECT_DOUBLE_EQ(lr(9), peak);
  EXPECT_DOUBLE_EQ(lr(10), peak);
  EXPECT_DOUBLE_EQ(lr(35), floor + (peak - floor) * 0.5 * (1.0 + std::cos(std::numbers::pi / 4)));
  EXPECT_DOUBLE_EQ(lr(60), floor + (peak - floor) * 0.5);
  EXPECT_DOUBLE_EQ(lr(110), floor);
  EXPECT_DOUBLE_EQ(lr(5000), floor);
  for (int s = 10; s < 110; ++s) EXPECT_GT(lr(s), lr(s + 1)) << s;
  const dse::WarmupCosineSchedule no_warmup(2.0, 0, 4);
  EXPECT_DOUBLE_EQ(no_warmup(0), 2.0);
  EXPECT_DOUBLE_EQ(no_warmup(2), 1.0);
  EXPECT_THROW(dse::WarmupCosineSchedule(1.0, 5, 4), dse::InvalidArgument);
  EXPECT_THROW(dse::WarmupCosineSchedule(1.0, 0, 4, 2.0), dse::InvalidArgument);
  EXPECT_THROW(dse::WarmupCosineSchedule(0.0, 0, 4), dse::InvalidArgument);
  EXPECT_THROW(static_cast<void>(lr(-1)), dse::InvalidArgument);
}

TEST(GradientClipping, ScalesToTheNormAndKeepsTheDirection) {
  Vector<double> g(2);
  g << 3.0, 4.0;
  EXPECT_DOUBLE_EQ(dse::clipGradientNorm(g, 1.0), 5.0);
  EXPECT_DOUBLE_EQ(g[0], 0.6);
  EXPECT_DOUBLE_EQ(g[1], 0.8);
  EXPECT_DOUBLE_EQ(dse::clipGradientNorm(g, 10.0), 1.0);  // below the threshold: unchanged
  EXPECT_DOUBLE_EQ(g[0], 0.6);
  Vector<float> f = Vector<float>::Constant(400, 2.0f);  // norm 40
  EXPECT_NEAR(dse::clipGradientNorm(f, 4.0), 40.0, 1e-12);
  EXPECT_NEAR(f.cast<double>().norm(), 4.0, 1e-6);
  EXPECT_FLOAT_EQ(f[123], 0.2f);
  EXPECT_THROW(dse::clipGradientNorm(f, 0.0), dse::InvalidArgument);
  f[7] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_THROW(dse::clipGradientNorm(f, 1.0), dse::NumericalError);
}

// Contiguous or strided, clipGradientNorm takes the trainer's norm (squaredNormInDouble), to the bit.
TEST(GradientClipping, ContiguousAndStridedGradientsGiveTheTrainersNorm) {
  dse::Rng rng(9);
  Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> m(20000, 3);
  for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = static_cast<float>(rng.normal(0.0, 1.0));
  Vector<float> contiguous = m.col(1);
  const double expected = std::sqrt(dse::squaredNormInDouble(contiguous.data(), contiguous.size()));
  auto strided = m.col(1);  // every third float of m
  // Eigen's sequential sum differs in the last bits here, so the test sees a norm of another rule.
  ASSERT_NE(std::sqrt(strided.cast<double>().squaredNorm()), expected);
  EXPECT_EQ(dse::clipGradientNorm(contiguous, 1e9), expected);
  EXPECT_EQ(dse::clipGradientNorm(strided, 1e9), expected);
}

TEST(ParameterEma, FollowsItsFormula) {
  Vector<double> start(2), target(2);
  start << 1.0, -1.0;
  target << 3.0, 5.0;
  dse::ParameterEma<double> fixed(start, 0.9, false);
  for (int k = 0; k < 7; ++k) fixed.update(target);
  const double keep = std::pow(0.9, 7);
  EXPECT_NEAR(fixed.parameters()[0], keep * 1.0 + (1 - keep) * 3.0, 1e-14);
  EXPECT_NEAR(fixed.parameters()[1], keep * -1.0 + (1 - keep) * 5.0, 1e-14);

  dse::ParameterEma<double> warm(start, 0.9);
  EXPECT_DOUBLE_EQ(warm.decayAt(0), 0.1);
  EXPECT_DOUBLE_EQ(warm.decayAt(8), 9.0 / 18.0);
  EXPECT_DOUBLE_EQ(warm.decayAt(80), 0.9);  // 81 / 90 reaches the cap
  EXPECT_DOUBLE_EQ(warm.decayAt(1000), 0.9);
  double expected = 1.0;
  Vector<double> theta(2);
  for (int k = 0; k < 5; ++k) {
    theta << k, 2.0 * k;
    const double d = std::min(0.9, (1.0 + k) / (10.0 + k));
    expected = d * expected + (1 - d) * k;
    warm.update(theta);
  }
  EXPECT_NEAR(warm.parameters()[0], expected, 1e-14);
  EXPECT_EQ(warm.numUpdates(), 5);
  EXPECT_THROW(warm.update(Vector<double>::Zero(3)), dse::DimensionMismatch);
  EXPECT_THROW(dse::ParameterEma<double>(start, 1.0), dse::InvalidArgument);
}

}  // namespace
