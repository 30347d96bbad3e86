#include "dse/data/temporal_basis.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "dse/rng.hpp"

namespace dse {
namespace {

Batch<double> randomBatch(Index rows, Index cols, std::uint64_t seed) {
  Rng rng(seed);
  Batch<double> b(rows, cols);
  for (Index i = 0; i < b.size(); ++i) b.data()[i] = rng.normal();
  return b;
}

// Smooth trajectories: a few low-frequency cosines per joint.
Batch<double> smoothTrajectories(Index rows, Index H, Index dof, std::uint64_t seed) {
  Rng rng(seed);
  Batch<double> b(rows, H * dof);
  for (Index r = 0; r < rows; ++r)
    for (Index j = 0; j < dof; ++j) {
      const double a = rng.normal(), c = rng.normal(), phase = rng.uniform(0.0, 1.0);
      for (Index h = 0; h < H; ++h) {
        const double u = static_cast<double>(h) / static_cast<double>(H - 1);
        b(r, h * dof + j) = a + c * std::sin(2.0 * std::numbers::pi * (u + phase));
      }
    }
  return b;
}

TEST(TemporalBasis, DctIsOrthonormalAndMatchesTheClosedForm) {
  const TemporalBasis b = TemporalBasis::dct(32, 12);
  EXPECT_EQ(b.horizon(), 32);
  EXPECT_EQ(b.numCoefficients(), 12);
  EXPECT_LT((b.synthesis().transpose() * b.synthesis() - Eigen::MatrixXd::Identity(12, 12)).norm(), 1e-13);
  EXPECT_NEAR(b.synthesis()(0, 0), 1.0 / std::sqrt(32.0), 1e-15);
  EXPECT_NEAR(b.synthesis()(5, 3), std::sqrt(2.0 / 32.0) * std::cos(std::numbers::pi * 5.5 * 3.0 / 32.0), 1e-15);
  // The full DCT (K = H) is an orthogonal change of basis: decode(encode(x)) = x.
  const TemporalBasis full = TemporalBasis::dct(16, 16);
  const Batch<double> x = randomBatch(3, 16 * 4, 1);
  EXPECT_LT((full.decode<double>(full.encode<double>(x)) - x).cwiseAbs().maxCoeff(), 1e-13);
}

TEST(TemporalBasis, EncodeIsTheLeastSquaresProjection) {
  for (const TemporalBasis& b : {TemporalBasis::dct(24, 8), TemporalBasis::bspline(24, 8)}) {
    SCOPED_TRACE(b.describe());
    const Index dof = 3;
    const Batch<double> x = randomBatch(4, 24 * dof, 2);
    const Batch<double> c = b.encode<double>(x);
    const Batch<double> projected = b.decode<double>(c);
    // The residual is orthogonal to every basis function, joint by joint.
    for (Index r = 0; r < x.rows(); ++r)
      for (Index j = 0; j < dof; ++j) {
        Eigen::VectorXd residual(24);
        for (Index h = 0; h < 24; ++h) residual[h] = x(r, h * dof + j) - projected(r, h * dof + j);
        EXPECT_LT((b.synthesis().transpose() * residual).cwiseAbs().maxCoeff(), 1e-12);
      }
    // Coefficients of a function in the span come back exactly.
    const Batch<double> c2 = randomBatch(2, 8 * dof, 3);
    EXPECT_LT((b.encode<double>(b.decode<double>(c2)) - c2).cwiseAbs().maxCoeff(), 1e-12);
  }
}

TEST(TemporalBasis, BSplineIsAPartitionOfUnityThroughItsEndPoints) {
  const TemporalBasis b = TemporalBasis::bspline(20, 7);
  for (Index h = 0; h < 20; ++h) {
    EXPECT_NEAR(b.synthesis().row(h).sum(), 1.0, 1e-14) << "waypoint " << h;
    EXPECT_GE(b.synthesis().row(h).minCoeff(), 0.0);
  }
  EXPECT_DOUBLE_EQ(b.synthesis()(0, 0), 1.0);
  EXPECT_DOUBLE_EQ(b.synthesis()(19, 6), 1.0);
}

TEST(TemporalBasis, DecodeTransposeIsTheAdjointOfDecode) {
  const Batch<double> data = smoothTrajectories(40, 32, 7, 4);
  for (const TemporalBasis& b :
       {TemporalBasis::identity(32), TemporalBasis::dct(32, 12), TemporalBasis::bspline(32, 10),
        TemporalBasis::dct(32, 12).standardizedOn(Normalizer::Kind::kGaussian, data)}) {
    SCOPED_TRACE(b.describe());
    const Index K = b.numCoefficients();
    const Batch<double> c = randomBatch(3, K * 7, 5), g = randomBatch(3, 32 * 7, 6);
    // <decode(c + e) - decode(c), g> = <e, decodeTranspose(g)> for an affine decode.
    const Batch<double> e = randomBatch(3, K * 7, 7);
    const Batch<double> lhs_batch = b.decode<double>(c + e) - b.decode<double>(c);
    Batch<double> gt(3, K * 7);
    b.decodeTranspose<double>(g, gt);
    const double lhs = lhs_batch.cwiseProduct(g).sum(), rhs = e.cwiseProduct(gt).sum();
    EXPECT_NEAR(lhs, rhs, 1e-10 * std::max(1.0, std::abs(lhs)));
  }
}

TEST(TemporalBasis, StandardisationGivesUnitSpreadAndKeepsTheProjection) {
  const Batch<double> data = smoothTrajectories(200, 32, 7, 8);
  const TemporalBasis plain = TemporalBasis::dct(32, 12);
  const TemporalBasis b = plain.standardizedOn(Normalizer::Kind::kGaussian, data);
  ASSERT_TRUE(b.isStandardized());
  EXPECT_EQ(b.standardization().dim(), 12 * 7);
  const Batch<double> c = b.encode<double>(data);
  const Eigen::RowVectorXd mean = c.colwise().mean();
  const Eigen::RowVectorXd var = (c.rowwise() - mean).colwise().squaredNorm() / static_cast<double>(c.rows());
  EXPECT_LT(mean.cwiseAbs().maxCoeff(), 1e-9);
  for (Index i = 0; i < var.size(); ++i)
    if (b.standardization().scale()[i] != 1.0) {
      EXPECT_NEAR(var[i], 1.0, 1e-9) << "coefficient " << i;
    }
  // decode(encode(x)) is the same projection with or without standardisation.
  EXPECT_LT((b.decode<double>(c) - plain.decode<double>(plain.encode<double>(data))).cwiseAbs().maxCoeff(), 1e-12);
  // Float batches agree with double ones to float rounding.
  const Batch<float> cf = c.topRows(5).cast<float>();
  EXPECT_LT((b.decode<float>(cf).cast<double>() - b.decode<double>(c.topRows(5))).cwiseAbs().maxCoeff(), 1e-4);
  EXPECT_FALSE(b == plain);
  EXPECT_TRUE(b == plain.standardizedOn(Normalizer::Kind::kGaussian, data));
}

TEST(TemporalBasis, ASmoothSignalNeedsFewCoefficients) {
  // The point of the basis: 12 DCT coefficients carry a smooth motion to well under a millimetre-scale
  // error, while white noise of the same size loses most of its energy.
  const TemporalBasis b = TemporalBasis::dct(32, 12);
  const Batch<double> smooth = smoothTrajectories(20, 32, 7, 9);
  const Batch<double> noise = randomBatch(20, 32 * 7, 10);
  const auto residual = [&](const Batch<double>& x) {
    return (b.decode<double>(b.encode<double>(x)) - x).squaredNorm() / x.squaredNorm();
  };
  EXPECT_LT(residual(smooth), 1e-3);
  EXPECT_GT(residual(noise), 0.5);
}

TEST(TemporalBasis, RejectsBadShapesWithClearErrors) {
  EXPECT_THROW(TemporalBasis::dct(0, 1), InvalidArgument);
  EXPECT_THROW(TemporalBasis::dct(8, 9), InvalidArgument);
  EXPECT_THROW(TemporalBasis::bspline(8, 3), InvalidArgument);
  EXPECT_THROW(TemporalBasis::make(TemporalBasis::Kind::kIdentity, 8, 4), InvalidArgument);
  const TemporalBasis b = TemporalBasis::dct(8, 4);
  Batch<double> wrong(2, 13);
  wrong.setZero();
  try {
    (void)b.encode<double>(wrong);
    ADD_FAILURE() << "13 columns were encoded as 8-step trajectories";
  } catch (const DimensionMismatch& e) {
    EXPECT_THAT(e.what(), testing::HasSubstr("13 columns"));
  }
  Batch<double> out(2, 3 * 4);
  EXPECT_THROW(b.encode<double>(Batch<double>::Zero(2, 8 * 2), out), DimensionMismatch);
  EXPECT_THROW((void)TemporalBasis().decode<double>(Batch<double>::Zero(1, 4)), InvalidArgument);
  EXPECT_THROW((void)b.withStandardization(Normalizer::identity(5)), DimensionMismatch);
  // A standardisation for 7 joints does not decode 3.
  const TemporalBasis s = b.withStandardization(Normalizer::identity(4 * 7));
  EXPECT_THROW((void)s.decode<double>(Batch<double>::Zero(1, 4 * 3)), DimensionMismatch);
  try {
    b.requireSame(TemporalBasis::dct(8, 5), "policy A and policy B");
    ADD_FAILURE() << "different bases passed requireSame";
  } catch (const InvalidArgument& e) {
    EXPECT_THAT(e.what(), testing::HasSubstr("policy A and policy B"));
    EXPECT_THAT(e.what(), testing::HasSubstr("dct K 4"));
  }
}

}  // namespace
}  // namespace dse
