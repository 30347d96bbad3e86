#pragma once
// Per-rollout figures of a method's rollouts against a reference set, what the viewer page shows
// on hovering one rollout (dse/view/view_scene.hpp): the policy-quality gate's numbers
// (dse/pipeline/policy_quality.hpp) split over the rollouts they average.
//
//   path error [m]     rollout i's start-relative flange path, RMS over the waypoints, to the
//                      nearest reference path; their mean is PolicyQuality::path_error.
//   MMD-FK share       rollout i's part of MMD^2_u-FK(rollouts, reference):
//                        c_i = 1/(m(m-1)) sum_{j != i} K(x_i, x_j) - 2/(mn) sum_j K(x_i, y_j)
//                              + 1/m * 1/(n(n-1)) sum_{j != l} K(y_j, y_l),
//                      which sum to MMD^2_u (PolicyQuality::mmd at the same gamma). A rollout far
//                      from the reference has a high share; a negative one is closer to the
//                      reference than to the other rollouts.

#include <concepts>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/kinematics/kinematic_chain.hpp"
#include "dse/mmd/fk_features.hpp"
#include "dse/mmd/fk_kernel.hpp"
#include "dse/mmd/rational_quadratic_kernel.hpp"
#include "dse/pipeline/policy_quality.hpp"

namespace dse {

// Each rollout's path error [m] against `reference` (both count x horizon * dof, joint space).
// Throws DimensionMismatch for shapes that disagree with each other or the chain.
template <ManipulatorChain Chain>
requires std::same_as<typename Chain::Scalar, double>
[[nodiscard]] Eigen::VectorXd rolloutPathErrors(const Chain& chain, ConstBatchRef<double> rollouts,
                                                ConstBatchRef<double> reference) {
  if (rollouts.cols() != reference.cols() || rollouts.rows() < 1 || reference.rows() < 1)
    throw DimensionMismatch(formatMessage("rolloutPathErrors: rollouts ", rollouts.rows(), " x ", rollouts.cols(),
                                          ", reference ", reference.rows(), " x ", reference.cols()));
  const Batch<double> paths = startRelativeTipPaths(chain, rollouts);
  const Batch<double> reference_paths = startRelativeTipPaths(chain, reference);
  Eigen::VectorXd errors(paths.rows());
  for (Index i = 0; i < paths.rows(); ++i) errors[i] = nearestPathError(paths.row(i), reference_paths);
  return errors;
}

// Each rollout's share of MMD^2_u-FK(rollouts, reference) under the rational quadratic kernel of
// `gamma` [1/m^2], the gate's. Throws InvalidArgument for fewer than 2 rows in a set or a gamma
// that is not > 0, DimensionMismatch for shapes that disagree.
template <ManipulatorChain Chain>
requires std::same_as<typename Chain::Scalar, double>
[[nodiscard]] Eigen::VectorXd mmdShares(const Chain& chain, ConstBatchRef<double> rollouts,
                                        ConstBatchRef<double> reference, double gamma) {
  if (rollouts.rows() < 2 || reference.rows() < 2)
    throw InvalidArgument(formatMessage("mmdShares: MMD^2_u needs >= 2 rollouts and reference trajectories, got ",
                                        rollouts.rows(), " and ", reference.rows()));
  if (rollouts.cols() != reference.cols() || reference.cols() % chain.dof() != 0)
    throw DimensionMismatch(formatMessage("mmdShares: rollouts have ", rollouts.cols(), " columns, the reference ",
                                          reference.cols(), ", the chain ", chain.dof(), " joints"));
  const Index H = reference.cols() / chain.dof();
  const FkFeatures x = computeFkFeatures(chain, rollouts, H), y = computeFkFeatures(chain, reference, H);
  using Kern = RationalQuadraticKernel<double>;
  const Eigen::MatrixXd g = FkKernel<Kern>(Kern(gamma), y).pooledGram(x.positions, y.positions);
  const Index m = rollouts.rows(), n = reference.rows();
  const auto md = static_cast<double>(m), nd = static_cast<double>(n);
  const Eigen::MatrixXd yy = g.bottomRightCorner(n, n);
  const double reference_term = (yy.sum() - yy.trace()) / (nd * (nd - 1.0)) / md;
  Eigen::VectorXd shares(m);
  for (Index i = 0; i < m; ++i)
    shares[i] = (g.row(i).head(m).sum() - g(i, i)) / (md * (md - 1.0)) - 2.0 * g.row(i).tail(n).sum() / (md * nd) +
                reference_term;
  return shares;
}

}  // namespace dse
