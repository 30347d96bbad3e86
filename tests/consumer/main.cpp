// A downstream program: includes dse's umbrella header and uses each component once, checking the
// numbers it gets so that a broken install fails the test rather than merely compiling.
#include <dse/dse.hpp>

#include <cmath>
#include <cstdio>

int main() {
  std::printf("dse %s\n", dse::kVersionString);

  // dse::urdf: the bundled FR3, found without a path; the flange at the ready pose.
  const dse::SerialChain<double> chain = dse::loadUrdfChain(dse::fr3UrdfPath());
  auto data = chain.makeData();
  const Eigen::Vector3d flange = chain.tipPose(data, dse::fr3ReadyPose()).translation();
  std::printf("FR3 flange at ready: %.4f %.4f %.4f\n", flange.x(), flange.y(), flange.z());
  if ((flange - Eigen::Vector3d(0.3069, 0.0, 0.5903)).norm() > 1e-4) return 1;

  // dse::core: the 1:1 composition of N((5,5), I) and N((-5,-5), I) samples around the origin.
  const auto schedule = dse::BetaSchedule::cosine(100);
  using Gaussian = dse::GaussianScoreModel<double>;
  dse::Composition composition(Eigen::Vector2d(0.5, 0.5), Gaussian(schedule, Eigen::Vector2d(5, 5), Eigen::Vector2d(1, 1)),
                               Gaussian(schedule, Eigen::Vector2d(-5, -5), Eigen::Vector2d(1, 1)));
  const dse::SamplingPlan plan = dse::makeDdpmPlan(schedule);
  const dse::NoiseTape<double> tape(plan, 2000, 2, 1);
  dse::Batch<double> samples(2000, 2), obs(2000, 0);
  dse::sample(composition, plan, tape, obs, samples);
  const Eigen::Vector2d mean = samples.colwise().mean();
  std::printf("1:1 composition mean: %.3f %.3f\n", mean.x(), mean.y());
  if (mean.norm() > 0.15) return 1;

  // dse::ceres: a step on the simplex stays on it.
  const dse::SimplexManifold simplex(3);
  const double w[3] = {0.2, 0.3, 0.5}, delta[2] = {10.0, -4.0};
  double out[3];
  if (!simplex.Plus(w, delta, out) || out[0] + out[1] + out[2] != 1.0 || out[0] < 0 || out[1] < 0 || out[2] < 0)
    return 1;
  std::printf("simplex step: %.3f %.3f %.3f\n", out[0], out[1], out[2]);
  return 0;
}
