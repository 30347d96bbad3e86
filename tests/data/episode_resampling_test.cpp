#include "dse/data/episode_resampling.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "dse/rng.hpp"

namespace dse {
namespace {

using ::testing::HasSubstr;

template <class Fn>
std::string invalidArgument(Fn&& fn) {
  try {
    fn();
  } catch (const InvalidArgument& e) {
    return e.what();
  }
  ADD_FAILURE() << "no InvalidArgument";
  return {};
}

// q_j(t) = sin(w_j t + j) with w_j = 1 + j/2: |q_j''| <= w_j^2.
double analytic(double t, Index j) {
  const double w = 1.0 + 0.5 * static_cast<double>(j);
  return std::sin(w * t + static_cast<double>(j));
}

TEST(ResampleEpisode, InTimeMatchesTheAnalyticTrajectoryToTheInterpolationBound) {
  Rng rng(11);
  const Index samples = 40, dof = 3, horizon = 25;
  std::vector<double> t(samples);
  t[0] = 0.7;
  double longest = 0.0;
  for (Index i = 1; i < samples; ++i) {
    const double step = 0.02 + 0.08 * rng.uniform();
    t[static_cast<std::size_t>(i)] = t[static_cast<std::size_t>(i - 1)] + step;
    longest = std::max(longest, step);
  }
  Batch<double> q(samples, dof);
  for (Index i = 0; i < samples; ++i)
    for (Index j = 0; j < dof; ++j) q(i, j) = analytic(t[static_cast<std::size_t>(i)], j);
  const Batch<double> out = resampleEpisode(q, horizon, t);
  ASSERT_EQ(out.rows(), horizon);
  ASSERT_EQ(out.cols(), dof);
  const double curvature = std::pow(1.0 + 0.5 * static_cast<double>(dof - 1), 2);
  const double bound = longest * longest / 8.0 * curvature;
  double worst = 0.0;
  for (Index k = 0; k < horizon; ++k) {
    const double time = t.front() + static_cast<double>(k) * (t.back() - t.front()) / static_cast<double>(horizon - 1);
    for (Index j = 0; j < dof; ++j) worst = std::max(worst, std::abs(out(k, j) - analytic(time, j)));
  }
  EXPECT_LE(worst, bound);
  EXPECT_GT(worst, 0.0);  // the grid falls between samples: interpolated, not copied
  EXPECT_EQ(out.row(0), q.row(0));
  EXPECT_EQ(out.row(horizon - 1), q.row(samples - 1));

  // In phase, uneven stamps are not the time grid: the answer differs by far more than the bound.
  const Batch<double> by_phase = resampleEpisode(q, horizon);
  EXPECT_GT((by_phase - out).cwiseAbs().maxCoeff(), 10 * bound);
}

TEST(ResampleEpisode, KeepsAStraightLineAndTheSamplesOnTheirOwnGrid) {
  Batch<double> line(7, 2);
  for (Index i = 0; i < 7; ++i) line.row(i) << static_cast<double>(i) / 6.0, 2.0 - static_cast<double>(i) / 3.0;
  const Batch<double> fine = resampleEpisode(line, 13);
  for (Index k = 0; k < 13; ++k) {
    EXPECT_NEAR(fine(k, 0), static_cast<double>(k) / 12.0, 1e-15) << k;
    EXPECT_NEAR(fine(k, 1), 2.0 - static_cast<double>(k) / 6.0, 1e-15) << k;
  }
  EXPECT_EQ(resampleEpisode(line, 7), line);  // horizon = samples in phase: the samples themselves
  EXPECT_EQ(resampleEpisode(line.topRows(1), 1), line.topRows(1));
  // One waypoint of many samples: the last (python's resample sets the first, then the last).
  EXPECT_EQ(resampleEpisode(line, 1), line.bottomRows(1));
}

TEST(ResampleEpisode, RejectsWhatCannotBeResampled) {
  Batch<double> q = Batch<double>::Zero(5, 2);
  const std::vector<double> t{0.0, 0.1, 0.2, 0.2, 0.4};
  EXPECT_THAT(invalidArgument([&] { (void)resampleEpisode(q, 8, t, "demo_3"); }),
              HasSubstr("demo_3: time stamps must increase strictly, sample 3 has 0.2"));
  const std::vector<double> four{0.0, 0.1, 0.2, 0.3};
  EXPECT_THAT(invalidArgument([&] { (void)resampleEpisode(q, 8, four); }), HasSubstr("4 time stamps for 5 samples"));
  const std::vector<double> nan_first{std::nan(""), 0.1, 0.2, 0.3, 0.4};
  EXPECT_THAT(invalidArgument([&] { (void)resampleEpisode(q, 8, nan_first); }), HasSubstr("sample 1 has 0.1"));
  EXPECT_THAT(invalidArgument([&] { (void)resampleEpisode(q.topRows(1), 8); }),
              HasSubstr("one sample cannot be resampled to 8 waypoints"));
  EXPECT_THAT(invalidArgument([&] { (void)resampleEpisode(q, 0); }), HasSubstr("horizon = 0 < 1"));
  EXPECT_THAT(invalidArgument([&] { (void)resampleEpisode(q.topRows(0), 4); }), HasSubstr("positions of shape (0, 2)"));
  q(2, 1) = std::numeric_limits<double>::infinity();
  EXPECT_THAT(invalidArgument([&] { (void)resampleEpisode(q, 4); }), HasSubstr("sample 2, joint 1 is inf"));
  EXPECT_EQ(episodeTimingByName("phase"), EpisodeTiming::kPhase);
  EXPECT_STREQ(episodeTimingName(EpisodeTiming::kTime), "time");
  EXPECT_THAT(invalidArgument([] { (void)episodeTimingByName("index"); }), HasSubstr("'index'"));
}

}  // namespace
}  // namespace dse
