#pragma once
// What both consumer programs check of dse::core, on a chain they built their own way: the FR3
// flange at the ready pose and a 1:1 composition of two Gaussians sampling around the origin.
#include <dse/core.hpp>

#include <cstdio>

// 0 when the numbers are right.
inline int checkCore(const dse::SerialChain<double>& chain) {
  auto data = chain.makeData();
  const Eigen::Vector3d flange = chain.tipPose(data, dse::fr3ReadyPose()).translation();
  std::printf("FR3 flange at ready: %.4f %.4f %.4f\n", flange.x(), flange.y(), flange.z());
  if ((flange - Eigen::Vector3d(0.3069, 0.0, 0.5903)).norm() > 1e-4) return 1;

  const auto schedule = dse::BetaSchedule::cosine(100);
  using Gaussian = dse::GaussianScoreModel<double>;
  dse::Composition composition(Eigen::Vector2d(0.5, 0.5),
                               Gaussian(schedule, Eigen::Vector2d(5, 5), Eigen::Vector2d(1, 1)),
                               Gaussian(schedule, Eigen::Vector2d(-5, -5), Eigen::Vector2d(1, 1)));
  const dse::SamplingPlan plan = dse::makeDdpmPlan(schedule);
  const dse::NoiseTape<double> tape(plan, 2000, 2, 1);
  dse::Batch<double> samples(2000, 2), obs(2000, 0);
  dse::sample(composition, plan, tape, obs, samples);
  const Eigen::Vector2d mean = samples.colwise().mean();
  std::printf("1:1 composition mean: %.3f %.3f\n", mean.x(), mean.y());
  return mean.norm() > 0.15 ? 1 : 0;
}
