// Per-rollout figures (dse/pipeline/rollout_figures.hpp): the gate's path error and MMD-FK split
// over the rollouts, so that the viewer's per-rollout numbers add up to the report's.
#include <gtest/gtest.h>

#include "dse/dse.hpp"
#include "dse/pipeline/rollout_figures.hpp"

namespace {

dse::TrajectoryDataset skill(const dse::SerialChain<double>& chain, const char* name, dse::Index count,
                             std::uint64_t seed) {
  dse::DemonstrationOptions d;
  d.horizon = 16;
  d.seed = seed;
  return dse::generateDemonstrations(chain, dse::fr3ReadyPose(), dse::mixtureByName(name), count, d);
}

TEST(RolloutFigures, SplitThePolicyQualityGatesPathErrorAndMmdOverTheRollouts) {
  const auto chain = dse::fr3Chain<double>();
  const dse::TrajectoryDataset reference = skill(chain, "SpiralX", 8, 3);
  // Rollouts of two kinds: three of the skill itself and four of another.
  dse::Batch<double> rollouts(7, reference.trajectories().cols());
  rollouts.topRows(3) = skill(chain, "SpiralX", 3, 4).trajectories();
  rollouts.bottomRows(4) = skill(chain, "CircleY", 4, 5).trajectories();
  const double gamma = 300.0;
  dse::PolicyQualityOptions o;
  o.gamma = gamma;
  o.permutations = 10;
  const dse::PolicyQuality q = dse::assessPolicyQuality(chain, rollouts, reference.trajectories(), nullptr, o);

  const Eigen::VectorXd errors = dse::rolloutPathErrors(chain, rollouts, reference.trajectories());
  ASSERT_EQ(errors.size(), 7);
  EXPECT_NEAR(errors.mean(), q.path_error, 1e-15);
  EXPECT_LT(errors.head(3).maxCoeff(), errors.tail(4).minCoeff());  // the skill's own are nearer
  const Eigen::VectorXd shares = dse::mmdShares(chain, rollouts, reference.trajectories(), gamma);
  ASSERT_EQ(shares.size(), 7);
  EXPECT_NEAR(shares.sum(), q.mmd, 1e-14);
  EXPECT_GT(q.mmd, 0.01);
  EXPECT_LT(shares.head(3).maxCoeff(), shares.tail(4).minCoeff());  // the others carry the discrepancy

  EXPECT_THROW((void)dse::mmdShares(chain, rollouts.topRows(1), reference.trajectories(), gamma), dse::InvalidArgument);
  EXPECT_THROW((void)dse::mmdShares(chain, rollouts, reference.trajectories(), 0.0), dse::InvalidArgument);
  EXPECT_THROW((void)dse::mmdShares(chain, rollouts.leftCols(14), reference.trajectories(), gamma),
               dse::DimensionMismatch);
  EXPECT_THROW((void)dse::rolloutPathErrors(chain, rollouts.leftCols(14), reference.trajectories()),
               dse::DimensionMismatch);
}

}  // namespace
