// MMD-FK against a single trajectory (the point mass) and the grouped objective of the held-out
// search: closed forms written out pair by pair, gradients against central differences, properness.

#include "dse/mmd/grouped_mmd.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "dse/mmd/fk_features.hpp"
#include "dse/mmd/fk_kernel.hpp"
#include "dse/mmd/rational_quadratic_kernel.hpp"
#include "dse/rng.hpp"
#include "planar_arm.hpp"

namespace {

using dse::Batch;
using dse::Index;
using dse::testing::armTrajectories;
using dse::testing::PlanarArm;
using Rq = dse::RationalQuadraticKernel<>;
using Fk = dse::FkKernel<Rq>;

// 1/(m(m-1)) sum_{a != b} K(x_a, x_b) - 2/m sum_a K(x_a, y) + K(y, y), pair by pair.
double pointMassMmd(const Fk& k, const Batch<double>& x, const Eigen::RowVectorXd& y) {
  const auto m = static_cast<double>(x.rows());
  double xx = 0.0, xy = 0.0;
  for (Index a = 0; a < x.rows(); ++a) {
    for (Index b = 0; b < x.rows(); ++b)
      if (a != b) xx += k(x.row(a), x.row(b));
    xy += k(x.row(a), y);
  }
  return xx / (m * (m - 1.0)) - 2.0 * xy / m + k(y, y);
}

struct Sets {
  PlanarArm<double> arm;
  dse::FkFeatures x, y;
  double gamma = 0.0;
  Sets() {
    dse::Rng rng(31);
    x = dse::computeFkFeatures(arm, armTrajectories(rng, 9, 4, 0.0), 4);
    y = dse::computeFkFeatures(arm, armTrajectories(rng, 3, 4, 0.2), 4);
    gamma = 40.0;
  }
};

TEST(MmdFkObjective, AgainstOneTrajectoryIsTheUnbiasedMmdToItsPointMass) {
  const Sets s;
  const Fk kernel(Rq(s.gamma), s.x);
  const Eigen::RowVectorXd y = s.y.positions.row(1);
  const dse::MmdFkObjective<Rq> one(kernel, y);
  EXPECT_EQ(one.numDemos(), 1);
  EXPECT_DOUBLE_EQ(one.demoTerm(), 1.0);  // K(y, y) = k(0), the control-point weights sum to one
  EXPECT_NEAR(one.value(s.x.positions), pointMassMmd(kernel, s.x.positions, y), 1e-13);
  // Samples exactly at y score 0 (every pair is 1): the point mass is matched.
  const Batch<double> at_y = y.replicate(4, 1);
  EXPECT_NEAR(one.value(at_y), 0.0, 1e-14);
  // Spread samples score more than samples at y (the score is proper for the point mass).
  EXPECT_GT(one.value(s.x.positions), 0.05);
}

TEST(GroupedMmdFkObjective, IsTheWeightedSumOfItsGroupsWithTheirGradients) {
  const Sets s;
  const Fk kernel(Rq(s.gamma), s.x);
  // Rows 0-3 against y_0 alone, rows 4-8 against {y_1, y_2}, weights 0.25 and 0.75.
  std::vector<dse::GroupedMmdFkObjective<Rq>::Group> groups;
  groups.push_back({dse::MmdFkObjective<Rq>(kernel, s.y.positions.row(0)), 4, 0.25});
  groups.push_back({dse::MmdFkObjective<Rq>(kernel, s.y.positions.bottomRows(2)), 5, 0.75});
  const dse::GroupedMmdFkObjective<Rq> f(std::move(groups));
  EXPECT_EQ(f.numRows(), 9);
  dse::GroupedMmdFkObjective<Rq>::Workspace ws;
  const double expected =
      0.25 * pointMassMmd(kernel, s.x.positions.topRows(4), s.y.positions.row(0)) +
      0.75 * dse::mmdSquaredUnbiased(kernel, s.x.positions.bottomRows(5), s.y.positions.bottomRows(2));
  EXPECT_NEAR(f.value(s.x.positions, ws), expected, 1e-13);

  Batch<double> gradient(9, s.x.positions.cols());
  EXPECT_NEAR(f.valueAndGradient(s.x.positions, gradient, ws), expected, 1e-13);
  Batch<double> probe = s.x.positions;
  double worst = 0.0;
  const double h = 1e-5;
  for (Index i = 0; i < probe.rows(); ++i)
    for (Index c = 0; c < probe.cols(); ++c) {
      const double keep = probe(i, c);
      probe(i, c) = keep + h;
      const double up = f.value(probe, ws);
      probe(i, c) = keep - h;
      const double down = f.value(probe, ws);
      probe(i, c) = keep;
      worst = std::max(worst, std::abs((up - down) / (2.0 * h) - gradient(i, c)));
    }
  EXPECT_LT(worst / gradient.cwiseAbs().maxCoeff(), 1e-6);
}

TEST(GroupedMmdFkObjective, RejectsBadGroupsAndRowCounts) {
  const Sets s;
  const Fk kernel(Rq(s.gamma), s.x);
  using Group = dse::GroupedMmdFkObjective<Rq>::Group;
  const auto one = [&](Index rows, double weight) {
    std::vector<Group> g;
    g.push_back({dse::MmdFkObjective<Rq>(kernel, s.y.positions.row(0)), rows, weight});
    return g;
  };
  EXPECT_THROW(dse::GroupedMmdFkObjective<Rq>(std::vector<Group>{}), dse::InvalidArgument);
  EXPECT_THROW(dse::GroupedMmdFkObjective<Rq>(one(1, 1.0)), dse::InvalidArgument);
  EXPECT_THROW(dse::GroupedMmdFkObjective<Rq>(one(3, NAN)), dse::InvalidArgument);
  const dse::GroupedMmdFkObjective<Rq> f(one(3, 1.0));
  dse::GroupedMmdFkObjective<Rq>::Workspace ws;
  EXPECT_THROW((void)f.value(s.x.positions, ws), dse::DimensionMismatch);  // 9 rows for 3
}

}  // namespace
