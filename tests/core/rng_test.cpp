#include "dse/rng.hpp"

#include <gtest/gtest.h>

#include <Eigen/Core>

#include <cmath>
#include <tuple>
#include <vector>

namespace {

TEST(Rng, SameSeedSameSequenceDifferentSeedDifferent) {
  dse::Rng a(42), b(42), c(43);
  for (int i = 0; i < 1000; ++i) {
    const auto x = a();
    EXPECT_EQ(x, b());
    EXPECT_NE(x, c());
  }
}

TEST(Rng, StreamsAreReproducibleAndDistinct) {
  dse::Rng s0(7, 0), s0again(7, 0), s1(7, 1);
  EXPECT_EQ(s0(), s0again());
  EXPECT_NE(dse::Rng(7, 0)(), s1());
}

TEST(Rng, UniformMomentsAndRange) {
  dse::Rng rng(1);
  const int n = 200000;
  double sum = 0, sum2 = 0;
  for (int i = 0; i < n; ++i) {
    const double u = rng.uniform();
    ASSERT_GE(u, 0.0);
    ASSERT_LT(u, 1.0);
    sum += u;
    sum2 += u * u;
  }
  const double mean = sum / n, var = sum2 / n - mean * mean;
  EXPECT_NEAR(mean, 0.5, 4 * std::sqrt(1.0 / 12 / n));
  EXPECT_NEAR(var, 1.0 / 12, 2e-3);
}

TEST(Rng, NormalMoments) {
  dse::Rng rng(2);
  const int n = 200000;
  double m1 = 0, m2 = 0, m3 = 0, m4 = 0;
  for (int i = 0; i < n; ++i) {
    const double z = rng.normal();
    m1 += z, m2 += z * z, m3 += z * z * z, m4 += z * z * z * z;
  }
  m1 /= n, m2 /= n, m3 /= n, m4 /= n;
  // Standard errors: mean 1/sqrt(n), variance sqrt(2/n), skew sqrt(15/n), kurtosis sqrt(96/n).
  EXPECT_NEAR(m1, 0.0, 4 / std::sqrt(n));
  EXPECT_NEAR(m2, 1.0, 4 * std::sqrt(2.0 / n));
  EXPECT_NEAR(m3, 0.0, 4 * std::sqrt(15.0 / n));
  EXPECT_NEAR(m4, 3.0, 4 * std::sqrt(96.0 / n));
}

TEST(Rng, NormalIsTheBoxMullerTransformOfItsUniforms) {
  dse::Rng a(11), b(11);
  for (int i = 0; i < 100; ++i) {
    auto [radius, angle] = b.boxMullerUniforms();
    EXPECT_GT(radius, 0.0);
    dse::boxMullerPolar(radius, angle);
    EXPECT_EQ(a.normal(), radius * std::cos(angle));
    EXPECT_EQ(a.normal(), radius * std::sin(angle));
  }
}

TEST(Rng, BoxMullerOnArraysMatchesTheScalarForm) {
  dse::Rng rng(5);
  Eigen::ArrayXd u1(64), u2(64);
  for (Eigen::Index k = 0; k < 64; ++k) std::tie(u1[k], u2[k]) = rng.boxMullerUniforms();
  Eigen::ArrayXd radius = u1, angle = u2;
  auto r = radius.head(64), a = angle.head(64);  // the block expressions a trainer passes
  dse::boxMullerPolar(r, a);
  for (Eigen::Index k = 0; k < 64; ++k) {
    double rk = u1[k], ak = u2[k];
    dse::boxMullerPolar(rk, ak);
    EXPECT_NEAR(radius[k], rk, 1e-14 * rk);
    EXPECT_NEAR(angle[k], ak, 1e-15 * ak + 1e-300);
  }
}

TEST(Rng, BelowIsUnbiasedOverSmallRange) {
  dse::Rng rng(3);
  std::vector<int> counts(7, 0);
  const int n = 70000;
  for (int i = 0; i < n; ++i) {
    const auto k = rng.below(7);
    ASSERT_LT(k, 7u);
    ++counts[k];
  }
  for (int c : counts) EXPECT_NEAR(c, n / 7.0, 5 * std::sqrt(n / 7.0));
}

// Pins the generator's output so a change of algorithm cannot go unnoticed: the numbers a seed
// produces are part of dse's reproducibility promise.
TEST(Rng, PinnedFirstOutputs) {
  dse::Rng rng(0);
  const auto first = rng();
  dse::Rng again(0);
  EXPECT_EQ(first, again());
  EXPECT_EQ(first, 0x99EC5F36CB75F2B4ull);
}

}  // namespace
