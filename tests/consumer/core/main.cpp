// A downstream program on dse::core alone: the Eigen-only umbrella header, used for the FR3's
// forward kinematics (built in code, no URDF parser), a diffusion composition and MMD-FK, each
// checked against known numbers.
#include <dse/core.hpp>

#include <cmath>
#include <cstdio>

#include "core_checks.hpp"

int main() {
  std::printf("dse %s (core)\n", dse::kVersionString);

  // Kinematics: the FR3 built in code (no URDF parser), the flange at the ready pose.
  const dse::SerialChain<double> chain = dse::fr3Chain<double>();
  if (checkCore(chain) != 0) return 1;

  // MMD-FK: a set of configurations against itself shifted by a joint offset is farther than
  // against a copy of itself.
  dse::Batch<double> a(8, 7), b(8, 7);
  for (dse::Index i = 0; i < 8; ++i)
    a.row(i) = dse::fr3ReadyPose().transpose() + 0.05 * Eigen::RowVectorXd::Constant(7, static_cast<double>(i) - 3.5);
  b = a.array() + 0.3;
  const dse::FkFeatures fa = dse::computeFkFeatures(chain, a, 1), fb = dse::computeFkFeatures(chain, b, 1);
  const dse::FkKernel<dse::RationalQuadraticKernel<double>> kernel(
      dse::RationalQuadraticKernel<double>(dse::medianHeuristicGamma(fa)), fa);
  const double same = dse::mmdSquaredBiased(kernel, fa.positions, fa.positions);
  const double shifted = dse::mmdSquaredBiased(kernel, fa.positions, fb.positions);
  std::printf("MMD-FK^2 (V): same %.3g, shifted %.3g\n", same, shifted);
  if (!(std::abs(same) < 1e-12 && shifted > 1e-3)) return 1;
  return 0;
}
