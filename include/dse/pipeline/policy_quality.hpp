#pragma once
// The policy-quality gate: does a policy's rollouts look like held-out trajectories of the skill it
// learned? Three numbers against a reference set that no fitting step has seen:
//
//   roughness ratio   mean squared second difference of the joints, rollouts / reference. Noise
//                     on the waypoints raises it by orders of magnitude; a smooth motion of the
//                     wrong shape does not, hence the other two.
//   path error [m]    the flange's path relative to its start, RMS over the waypoints, to the
//                     nearest reference path; averaged over the rollouts.
//   MMD-FK, p-value   MMD^2_u-FK of the rollouts against the reference and the permutation test's
//                     p-value (dse/mmd/permutation_test.hpp); gamma by the median heuristic over the
//                     distinct pairs of the reference set unless given.
//
// Each comes with its floor when an independent `floor` set of the same skill (the same size as the
// rollouts) is given: what a perfect learner, one that samples the skill's own distribution, scores.
// The gate passes when the roughness ratio is at most max_roughness_ratio and the test does not
// reject at level alpha.

#include <algorithm>
#include <cmath>
#include <concepts>
#include <cstdint>
#include <limits>
#include <ostream>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/kinematics/kinematic_chain.hpp"
#include "dse/mmd/fk_features.hpp"
#include "dse/mmd/fk_kernel.hpp"
#include "dse/mmd/median_heuristic.hpp"
#include "dse/mmd/mmd.hpp"
#include "dse/mmd/permutation_test.hpp"
#include "dse/mmd/rational_quadratic_kernel.hpp"

namespace dse {

struct PolicyQualityOptions {
  double gamma = 0.0;           // of the RQ kernel [1/m^2]; 0: the median heuristic on the reference
  Index permutations = 1000;    // of the permutation test
  std::uint64_t seed = 0x9a7e;  // of the permutations
  double max_roughness_ratio = 3.0;
  double alpha = 0.05;
};

struct PolicyQuality {
  static constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  double roughness = kNaN, reference_roughness = kNaN, roughness_ratio = kNaN;
  double path_error = kNaN, path_error_floor = kNaN;  // m
  double gamma = kNaN;
  double mmd = kNaN, mmd_floor = kNaN;
  double p_value = kNaN, p_value_floor = kNaN;
  double max_roughness_ratio = 3.0, alpha = 0.05;

  [[nodiscard]] bool passes() const { return roughness_ratio <= max_roughness_ratio && p_value > alpha; }
};

inline std::ostream& operator<<(std::ostream& os, const PolicyQuality& q) {
  os << "roughness " << q.roughness_ratio << "x the reference's, path error " << 1e3 * q.path_error << " mm";
  if (std::isfinite(q.path_error_floor)) os << " (floor " << 1e3 * q.path_error_floor << ")";
  os << ", MMD-FK " << q.mmd << " p = " << q.p_value;
  if (std::isfinite(q.mmd_floor)) os << " (floor " << q.mmd_floor << " p = " << q.p_value_floor << ")";
  return os << (q.passes() ? ": passes" : ": FAILS");
}

// Mean over trajectories, interior waypoints and joints of (q_{k+1} - 2 q_k + q_{k-1})^2 for rows of
// horizon * dof entries. DimensionMismatch unless the columns split into >= 3 waypoints.
[[nodiscard]] inline double trajectoryRoughness(ConstBatchRef<double> trajectories, Index dof) {
  if (dof < 1 || trajectories.cols() % dof != 0 || trajectories.cols() / dof < 3 || trajectories.rows() < 1)
    throw DimensionMismatch(formatMessage("trajectoryRoughness: ", trajectories.rows(), " x ", trajectories.cols(),
                                          " is not one or more trajectories of >= 3 waypoints of ", dof, " joints"));
  const Index H = trajectories.cols() / dof;
  const auto n = static_cast<double>(trajectories.rows() * (H - 2) * dof);
  const Index w = (H - 2) * dof;
  return (trajectories.rightCols(w) - 2.0 * trajectories.middleCols(dof, w) + trajectories.leftCols(w)).squaredNorm() /
         n;
}

// The flange (tip) path of every trajectory relative to its first waypoint: count x (horizon * 3).
template <ManipulatorChain Chain>
requires std::same_as<typename Chain::Scalar, double>
[[nodiscard]] Batch<double> startRelativeTipPaths(const Chain& chain, ConstBatchRef<double> trajectories) {
  const Index n = chain.dof();
  if (trajectories.cols() % n != 0 || trajectories.cols() == 0)
    throw DimensionMismatch(formatMessage("startRelativeTipPaths: ", trajectories.cols(),
                                          " columns are not whole waypoints of ", n, " joints"));
  const Index H = trajectories.cols() / n;
  Batch<double> paths(trajectories.rows(), 3 * H);
  auto data = chain.makeData();
  for (Index r = 0; r < trajectories.rows(); ++r) {
    Eigen::Vector3d start = Eigen::Vector3d::Zero();
    for (Index k = 0; k < H; ++k) {
      const Eigen::Vector3d p = chain.tipPose(data, trajectories.row(r).segment(k * n, n).transpose()).translation();
      if (k == 0) start = p;
      paths.row(r).segment<3>(3 * k) = (p - start).transpose();
    }
  }
  return paths;
}

// Mean over the rows of `paths` of the RMS distance (per waypoint) to the nearest row of `reference`.
[[nodiscard]] inline double nearestPathError(ConstBatchRef<double> paths, ConstBatchRef<double> reference) {
  if (paths.cols() != reference.cols() || paths.cols() % 3 != 0 || reference.rows() < 1 || paths.rows() < 1)
    throw DimensionMismatch(formatMessage("nearestPathError: paths ", paths.rows(), " x ", paths.cols(),
                                          " and reference ", reference.rows(), " x ", reference.cols()));
  const auto waypoints = static_cast<double>(paths.cols() / 3);
  double total = 0.0;
  for (Index i = 0; i < paths.rows(); ++i)
    total += std::sqrt((reference.rowwise() - paths.row(i)).rowwise().squaredNorm().minCoeff() / waypoints);
  return total / static_cast<double>(paths.rows());
}

// The gate for `rollouts` (joint space, count x horizon * dof) against `reference`; `floor`, when
// not null, is an independent set of the skill scored the same way. Throws DimensionMismatch for
// shapes that do not fit the chain, InvalidArgument for fewer than 2 rows in a set.
template <ManipulatorChain Chain>
requires std::same_as<typename Chain::Scalar, double>
[[nodiscard]] PolicyQuality assessPolicyQuality(const Chain& chain, ConstBatchRef<double> rollouts,
                                                ConstBatchRef<double> reference, const Batch<double>* floor = nullptr,
                                                const PolicyQualityOptions& o = {}) {
  if (rollouts.rows() < 2 || reference.rows() < 2 || (floor && floor->rows() < 2))
    throw InvalidArgument(formatMessage("assessPolicyQuality: needs >= 2 rollouts and reference trajectories, got ",
                                        rollouts.rows(), " and ", reference.rows()));
  if (rollouts.cols() != reference.cols() || (floor && floor->cols() != reference.cols()) ||
      reference.cols() % chain.dof() != 0)
    throw DimensionMismatch(formatMessage("assessPolicyQuality: rollouts have ", rollouts.cols(),
                                          " columns, the reference ", reference.cols(), ", the chain ", chain.dof(),
                                          " joints"));
  const Index n = chain.dof(), H = reference.cols() / n;
  PolicyQuality q;
  q.max_roughness_ratio = o.max_roughness_ratio;
  q.alpha = o.alpha;
  q.roughness = trajectoryRoughness(rollouts, n);
  q.reference_roughness = trajectoryRoughness(reference, n);
  q.roughness_ratio = q.roughness / q.reference_roughness;

  const Batch<double> reference_paths = startRelativeTipPaths(chain, reference);
  q.path_error = nearestPathError(startRelativeTipPaths(chain, rollouts), reference_paths);

  const FkFeatures ref = computeFkFeatures(chain, reference, H);
  q.gamma = o.gamma > 0.0 ? o.gamma : medianHeuristicGamma(ref);
  using Kern = RationalQuadraticKernel<double>;
  const FkKernel<Kern> kernel(Kern(q.gamma), ref);
  const auto score = [&](ConstBatchRef<double> set, double& mmd, double& p) {
    const FkFeatures f = computeFkFeatures(chain, set, H);
    const PermutationTestResult t = permutationTest(kernel, f.positions, ref.positions, o.permutations, o.seed);
    mmd = t.statistic;
    p = t.p_value;
  };
  score(rollouts, q.mmd, q.p_value);
  if (floor) {
    q.path_error_floor = nearestPathError(startRelativeTipPaths(chain, *floor), reference_paths);
    score(*floor, q.mmd_floor, q.p_value_floor);
  }
  return q;
}

}  // namespace dse
