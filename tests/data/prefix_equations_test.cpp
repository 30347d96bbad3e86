#include "dse/data/prefix_equations.hpp"

#include <gtest/gtest.h>

#include "dse/data/normalizer.hpp"
#include "dse/data/temporal_basis.hpp"
#include "dse/error.hpp"
#include "dse/rng.hpp"

namespace {

using dse::Batch;
using dse::Index;
using dse::Normalizer;
using dse::TemporalBasis;

Eigen::VectorXd randomVector(Index n, std::uint64_t seed, double lo, double hi) {
  dse::Rng rng(seed);
  Eigen::VectorXd v(n);
  for (Index i = 0; i < n; ++i) v[i] = lo + (hi - lo) * rng.uniform();
  return v;
}

// The equations hold on every sample's own waypoints: for a sample s decoded and denormalised
// into q, C s = targets(q's first P waypoints), for each kind of basis, standardised or not.
TEST(PrefixEquations, HoldOnTheWaypointsASampleDecodesTo) {
  const Index H = 32, dof = 3;
  const Normalizer joints(Normalizer::Kind::kMinMax, randomVector(dof, 1, -1, 1), randomVector(dof, 2, 0.3, 2));
  for (const TemporalBasis& plain :
       {TemporalBasis::dct(H, 12), TemporalBasis::bspline(H, 10), TemporalBasis::identity(H)}) {
    const Index K = plain.numCoefficients();
    for (const bool standardised : {false, true}) {
      const TemporalBasis basis =
          standardised
              ? plain.withStandardization(Normalizer(Normalizer::Kind::kGaussian, randomVector(K * dof, 3, -0.5, 0.5),
                                                     randomVector(K * dof, 4, 0.05, 1.5)))
              : plain;
      Batch<double> s(4, K * dof);
      for (Index i = 0; i < s.rows(); ++i) s.row(i) = randomVector(K * dof, 10 + static_cast<std::uint64_t>(i), -2, 2);
      Batch<double> q = basis.decode<double>(s);
      joints.denormalize<double>(q);
      for (const Index P : {Index{1}, Index{3}, std::min<Index>(K, 8)}) {
        const dse::PrefixEquations equations(basis, joints, P);
        EXPECT_EQ(equations.waypoints(), P);
        EXPECT_EQ(equations.dof(), dof);
        ASSERT_EQ(equations.matrix().rows(), P * dof);
        ASSERT_EQ(equations.matrix().cols(), K * dof);
        Batch<double> d(s.rows(), P * dof);
        equations.targets<double>(q.leftCols(P * dof), d);
        EXPECT_LE((s * equations.matrix().transpose() - d).cwiseAbs().maxCoeff(), 1e-12)
            << "P = " << P << (standardised ? ", standardised" : "");
        // A sample that differs from s in one waypoint's joint breaks exactly that equation.
        Batch<double> moved = q.leftCols(P * dof);
        moved(0, (P - 1) * dof + 1) += 0.25;
        Batch<double> d_moved(s.rows(), P * dof);
        equations.targets<double>(moved, d_moved);
        const Batch<double> residual = s * equations.matrix().transpose() - d_moved;
        EXPECT_NEAR(residual(0, (P - 1) * dof + 1), -0.25 / joints.scale()[1], 1e-12);
        EXPECT_LE(residual.row(0).cwiseAbs().sum() - std::abs(residual(0, (P - 1) * dof + 1)), 1e-11);
      }
    }
  }
}

TEST(PrefixEquations, SoftnessIsZeroAtTheExactWaypoints) {
  const dse::PrefixEquations equations(TemporalBasis::dct(16, 8), Normalizer::identity(2), 4);
  const Eigen::VectorXd s = equations.softness(0.1, {0, 3});
  ASSERT_EQ(s.size(), 8);
  for (Index i = 0; i < 8; ++i) EXPECT_DOUBLE_EQ(s[i], (i < 2 || i >= 6) ? 0.0 : 0.01) << i;
  EXPECT_EQ(equations.softness(0.0, {}), Eigen::VectorXd::Zero(8));
  EXPECT_THROW((void)equations.softness(0.1, {4}), dse::InvalidArgument);
  EXPECT_THROW((void)equations.softness(-1.0, {0}), dse::InvalidArgument);
}

TEST(PrefixEquations, RejectsBadInput) {
  const TemporalBasis dct = TemporalBasis::dct(16, 8);
  EXPECT_THROW(dse::PrefixEquations(TemporalBasis(), Normalizer::identity(2), 1), dse::InvalidArgument);
  EXPECT_THROW(dse::PrefixEquations(dct, Normalizer::identity(2), 0), dse::InvalidArgument);
  EXPECT_THROW(dse::PrefixEquations(dct, Normalizer::identity(2), 17), dse::InvalidArgument);
  EXPECT_THROW(dse::PrefixEquations(dct.withStandardization(Normalizer::identity(8 * 3)), Normalizer::identity(2), 2),
               dse::DimensionMismatch);
  const dse::PrefixEquations equations(dct, Normalizer::identity(2), 2);
  Batch<double> waypoints(1, 4), wrong(1, 3);
  EXPECT_THROW(equations.targets<double>(waypoints, wrong), dse::DimensionMismatch);
  EXPECT_THROW(equations.targets<double>(wrong, wrong), dse::DimensionMismatch);
}

}  // namespace
