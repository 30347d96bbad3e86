#include "dse/data/normalizer.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <utility>
#include <vector>

#include "dse/rng.hpp"

namespace dse {
namespace {

// count x (horizon * dof) trajectories whose joint j lies around offset[j] with spread scale[j].
Batch<double> trajectories(Index count, Index horizon, Index dof, std::uint64_t seed) {
  Rng rng(seed);
  Batch<double> t(count, horizon * dof);
  for (Index r = 0; r < count; ++r)
    for (Index c = 0; c < t.cols(); ++c) {
      const auto j = static_cast<double>(c % dof);
      t(r, c) = (j - 2.0) * 0.7 + (0.1 + 0.3 * j) * rng.normal();
    }
  return t;
}

// The extremes of each joint after min-max normalisation.
std::pair<double, double> normalizedRange(const Batch<double>& t, Index dof, Index j) {
  double lo = INFINITY, hi = -INFINITY;
  for (Index r = 0; r < t.rows(); ++r)
    for (Index c = j; c < t.cols(); c += dof) lo = std::min(lo, t(r, c)), hi = std::max(hi, t(r, c));
  return {lo, hi};
}

TEST(Normalizer, MinMaxMapsTheDataOntoMinusOneOne) {
  // Exactly at the extremes when midpoint and half-range are exact (here: dyadic data).
  Batch<double> dyadic(2, 6);
  dyadic << -4.0, 0.125, 1.5, 2.0, 3.25, -0.75,  //
      0.5, -2.0, 7.0, -1.0, 0.0, 1.0;
  Normalizer::fit(Normalizer::Kind::kMinMax, dyadic, 3).normalize<double>(dyadic);
  for (Index j = 0; j < 3; ++j) EXPECT_EQ(normalizedRange(dyadic, 3, j), std::make_pair(-1.0, 1.0)) << j;

  // In general shift = (hi + lo) / 2 is rounded, and x -> (x - shift) / scale rounds twice more,
  // so an extreme lands within u (|hi + lo| / (hi - lo) + 3) of +-1, u = 2^-53 (first order). For
  // this joint-like data (|centre| up to 5 half-ranges) that is a few ulps; 89 of the 700
  // extremes are not exactly +-1.
  const Index dof = 7;
  const double u = 0x1p-53;
  for (std::uint64_t seed = 0; seed < 50; ++seed) {
    Batch<double> t = trajectories(16, 9, dof, seed);
    const Normalizer n = Normalizer::fit(Normalizer::Kind::kMinMax, t, dof);
    std::vector<std::pair<double, double>> raw;
    for (Index j = 0; j < dof; ++j) raw.push_back(normalizedRange(t, dof, j));
    n.normalize<double>(t);
    for (Index j = 0; j < dof; ++j) {
      const auto [lo, hi] = raw[static_cast<std::size_t>(j)];
      const double bound = 1.01 * u * (std::abs(hi + lo) / (hi - lo) + 3.0);
      const auto [nlo, nhi] = normalizedRange(t, dof, j);
      EXPECT_LE(std::abs(nlo + 1.0), bound) << "seed " << seed << " joint " << j;
      EXPECT_LE(std::abs(nhi - 1.0), bound) << "seed " << seed << " joint " << j;
    }
  }
}

TEST(Normalizer, GaussianGivesMeanZeroAndStdOne) {
  const Index dof = 5, horizon = 6;
  Batch<double> t = trajectories(200, horizon, dof, 3);
  const Normalizer n = Normalizer::fit(Normalizer::Kind::kGaussian, t, dof);
  // The fitted statistics against a two-pass oracle.
  const double count = 200.0 * horizon;
  for (Index j = 0; j < dof; ++j) {
    double mean = 0.0, var = 0.0;
    for (Index r = 0; r < t.rows(); ++r)
      for (Index k = 0; k < horizon; ++k) mean += t(r, k * dof + j) / count;
    for (Index r = 0; r < t.rows(); ++r)
      for (Index k = 0; k < horizon; ++k) var += std::pow(t(r, k * dof + j) - mean, 2) / count;
    EXPECT_NEAR(n.shift()[j], mean, 1e-14);
    EXPECT_NEAR(n.scale()[j], std::sqrt(var), 1e-12);
  }
  n.normalize<double>(t);
  for (Index j = 0; j < dof; ++j) {
    double sum = 0.0, sum2 = 0.0;
    for (Index r = 0; r < t.rows(); ++r)
      for (Index k = 0; k < horizon; ++k) sum += t(r, k * dof + j), sum2 += t(r, k * dof + j) * t(r, k * dof + j);
    EXPECT_NEAR(sum / count, 0.0, 1e-13) << j;
    EXPECT_NEAR(std::sqrt(sum2 / count), 1.0, 1e-12) << j;
  }
}

TEST(Normalizer, NormalizeDenormalizeRoundTripsTo1e15Relative) {
  const Index dof = 7;
  const Batch<double> original = trajectories(32, 8, dof, 9);
  for (const auto kind : {Normalizer::Kind::kMinMax, Normalizer::Kind::kGaussian, Normalizer::Kind::kIdentity}) {
    const Normalizer n = Normalizer::fit(kind, original, dof);
    Batch<double> t = original;
    n.normalize<double>(t);
    if (kind == Normalizer::Kind::kIdentity) {
      EXPECT_EQ(t, original);
    }
    n.denormalize<double>(t);
    const double error = (t - original).cwiseAbs().maxCoeff();
    EXPECT_LE(error, 1e-15 * original.cwiseAbs().maxCoeff()) << static_cast<int>(kind);
  }
}

TEST(Normalizer, FloatBatchesAndConstantDimensions) {
  Batch<double> t(3, 4);  // horizon 2, dof 2; joint 1 is constant
  t << 0, 5, 2, 5,        //
      1, 5, 4, 5,         //
      -4, 5, 3, 5;
  const Normalizer n = Normalizer::fit(Normalizer::Kind::kMinMax, t, 2);
  EXPECT_EQ(n.shift()[0], 0.0);
  EXPECT_EQ(n.scale()[0], 4.0);
  EXPECT_EQ(n.shift()[1], 5.0);
  EXPECT_EQ(n.scale()[1], 1.0);  // no spread: scale 1, so it maps to 0
  Batch<float> f = t.cast<float>();
  n.normalize<float>(f);
  EXPECT_EQ(f(2, 0), -1.0f);
  EXPECT_EQ(f(1, 2), 1.0f);
  EXPECT_EQ(f(0, 1), 0.0f);
  EXPECT_EQ(f(0, 2), 0.5f);
}

TEST(Normalizer, RequireSameThrowsForDifferentNormalisers) {
  const Batch<double> t = trajectories(8, 4, 3, 1);
  const Normalizer a = Normalizer::fit(Normalizer::Kind::kMinMax, t, 3);
  const Normalizer copy = a;
  EXPECT_NO_THROW(a.requireSame(copy, "policy 2"));
  EXPECT_THROW(a.requireSame(Normalizer::fit(Normalizer::Kind::kGaussian, t, 3), "policy 2"), InvalidArgument);
  EXPECT_THROW(a.requireSame(Normalizer::identity(3), "policy 2"), InvalidArgument);
  EXPECT_THROW(a.requireSame(Normalizer::fit(Normalizer::Kind::kMinMax, t, 1), "policy 2"), InvalidArgument);
  Eigen::VectorXd shift = a.shift();
  shift[2] = std::nextafter(shift[2], INFINITY);  // one ulp apart
  const Normalizer b(Normalizer::Kind::kMinMax, shift, a.scale());
  try {
    a.requireSame(b, "policy 2");
    FAIL() << "no InvalidArgument";
  } catch (const InvalidArgument& e) {
    EXPECT_THAT(e.what(), ::testing::HasSubstr("policy 2: normalisers differ"));
  }
}

TEST(Normalizer, RejectsBadInput) {
  Batch<double> t = trajectories(4, 3, 2, 1);
  EXPECT_THROW((void)Normalizer::fit(Normalizer::Kind::kMinMax, t, 4), DimensionMismatch);
  EXPECT_THROW((void)Normalizer::fit(Normalizer::Kind::kMinMax, t, 0), DimensionMismatch);
  EXPECT_THROW((void)Normalizer::fit(Normalizer::Kind::kMinMax, Batch<double>(0, 6), 2), DimensionMismatch);
  t(1, 1) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW((void)Normalizer::fit(Normalizer::Kind::kGaussian, t, 2), InvalidArgument);
  EXPECT_THROW(Normalizer(Normalizer::Kind::kMinMax, Eigen::VectorXd::Zero(2), Eigen::VectorXd::Zero(2)),
               InvalidArgument);
  EXPECT_THROW(Normalizer(Normalizer::Kind::kMinMax, Eigen::VectorXd::Zero(2), Eigen::VectorXd::Ones(3)),
               DimensionMismatch);
  Batch<double> wrong(2, 5);
  EXPECT_THROW(Normalizer::identity(2).normalize<double>(wrong), DimensionMismatch);
}

}  // namespace
}  // namespace dse
