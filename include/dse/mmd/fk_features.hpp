#pragma once
// Forward-kinematics features: what MMD-FK sees of a joint trajectory.
//
// A trajectory of H waypoints of an n-joint robot (one batch row, waypoint-major, dse/batch.hpp) is
// mapped once, through any KinematicChain, to the base-frame positions P_mk of its M control points
// m at every waypoint k. The features of a batch are stored as
//
//   positions   count x (M * H * 3), row-major, column (m * H + k) * 3 + c = coordinate c of P_mk
//
// so the whole trajectory of one control point is the contiguous column block [m*H*3, (m+1)*H*3)
// and every Gram block of MMD-FK is a dense matrix product of two such blocks (dse/mmd/fk_kernel.hpp).
// Features are double whatever the chain's scalar: a float chain's positions are converted.

#include <cmath>
#include <concepts>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/finite_scan.hpp"
#include "dse/kinematics/kinematic_chain.hpp"
#include "dse/thread_pool.hpp"

namespace dse {

// The features of a batch; positions.cols() == weights.size() * horizon * 3.
struct FkFeatures {
  Batch<double> positions;  // count x (M * H * 3), layout above
  Eigen::VectorXd weights;  // M control-point weights, copied from the chain
  Index horizon = 0;        // H

  [[nodiscard]] Index count() const { return positions.rows(); }
  [[nodiscard]] Index numControlPoints() const { return weights.size(); }
  // The column of coordinate c of control point m at waypoint k.
  [[nodiscard]] Index column(Index m, Index k, Index c) const { return (m * horizon + k) * 3 + c; }
};

// Per-thread scratch of computeFkFeatures for one chain (Pinocchio's Data(model)): a chain Data and
// two small buffers per worker of the default pool. Workers are made on first use, and again only
// if the pool grows; afterwards computeFkFeatures runs without allocation for batches of one shape.
// The workspace refers to its chain, which must outlive it.
template <KinematicChain Chain>
class FkFeatureWorkspace {
 public:
  using Scalar = typename Chain::Scalar;

  struct Worker {
    typename Chain::Data data;
    Eigen::Matrix<Scalar, Eigen::Dynamic, 1> q;
    Eigen::Matrix<Scalar, 3, Eigen::Dynamic> points;
    Batch<Scalar> waypoint_points;                                   // H x 3M, for a BatchedKinematicChain
    Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic> jacobian;  // 3M x n, for pullBackFkGradient
    Eigen::Matrix<Scalar, Eigen::Dynamic, 1> cotangent;              // 3M
    Batch<Scalar> waypoint_cotangents;                               // H x 3M, for a batched VJP
  };

  explicit FkFeatureWorkspace(const Chain& chain) : chain_(&chain) {}

  [[nodiscard]] const Chain& chain() const { return *chain_; }

  // Makes sure there are at least `num_workers` workers.
  void reserveWorkers(int num_workers) {
    while (static_cast<int>(workers_.size()) < num_workers)
      workers_.push_back(
          Worker{chain_->makeData(), Eigen::Matrix<Scalar, Eigen::Dynamic, 1>(chain_->dof()),
                 Eigen::Matrix<Scalar, 3, Eigen::Dynamic>(3, chain_->numControlPoints()), Batch<Scalar>(),
                 Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>(3 * chain_->numControlPoints(), chain_->dof()),
                 Eigen::Matrix<Scalar, Eigen::Dynamic, 1>(3 * chain_->numControlPoints()), Batch<Scalar>()});
  }

  [[nodiscard]] Worker& worker(int w) { return workers_[static_cast<std::size_t>(w)]; }

 private:
  const Chain* chain_;
  std::vector<Worker> workers_;
};

// Writes the FK features of `trajectories` (count x horizon * chain.dof(), waypoint-major) into
// `out`: out.positions as above, out.weights = chain.controlPointWeights(), out.horizon = horizon.
// `out` is resized only when its shape changes. A BatchedKinematicChain maps each trajectory's
// waypoints in one batched call, any other chain one waypoint at a time. Runs in parallel over trajectories on the
// default pool, one chain Data per worker; every row is computed the same way on any thread, so the result is
// bit-identical for any thread count. Throws DimensionMismatch if the columns are not horizon * dof or the chain
// reports a weight vector of the wrong size, InvalidArgument for horizon < 1, a chain without control points or a
// non-finite joint value (naming row, waypoint and joint), and if `workspace` belongs to another
// chain. Thread-safety: concurrent calls need distinct workspaces and output objects.
template <KinematicChain Chain>
requires std::floating_point<typename Chain::Scalar>
void computeFkFeatures(const Chain& chain, ConstBatchRef<typename Chain::Scalar> trajectories, Index horizon,
                       FkFeatures& out, FkFeatureWorkspace<Chain>& workspace) {
  if (&workspace.chain() != &chain)
    throw InvalidArgument("computeFkFeatures: the workspace was made for another chain");
  const Index dof = chain.dof();
  const Index num_points = chain.numControlPoints();
  if (horizon < 1) throw InvalidArgument(formatMessage("computeFkFeatures: horizon must be >= 1, got ", horizon));
  if (num_points < 1)
    throw InvalidArgument(formatMessage("computeFkFeatures: the chain has ", num_points, " control points"));
  if (trajectories.cols() != horizon * dof)
    throw DimensionMismatch(formatMessage("computeFkFeatures: trajectories have ", trajectories.cols(),
                                          " columns, expected horizon * dof = ", horizon, " * ", dof, " = ",
                                          horizon * dof));
  const auto& weights = chain.controlPointWeights();
  if (weights.size() != num_points)
    throw DimensionMismatch(formatMessage("computeFkFeatures: the chain has ", num_points, " control points but ",
                                          weights.size(), " control point weights"));
  if (const auto bad = firstNonFinite(trajectories))
    throw InvalidArgument(formatMessage("computeFkFeatures: trajectory ", bad->row, ", waypoint ", bad->col / dof,
                                        ", joint ", bad->col % dof, " is ", trajectories(bad->row, bad->col)));

  const Index count = trajectories.rows();
  out.positions.resize(count, num_points * horizon * 3);
  out.weights.resize(num_points);
  out.weights = weights.template cast<double>();
  out.horizon = horizon;

  ThreadPool& pool = currentThreadPool();
  workspace.reserveWorkers(pool.numThreads());
  pool.parallelFor(count, [&](Index i, int w) {
    auto& worker = workspace.worker(w);
    if constexpr (BatchedKinematicChain<Chain>) {
      // The trajectory's waypoints are an H x n row-major block: one batched call.
      if (worker.waypoint_points.rows() != horizon || worker.waypoint_points.cols() != 3 * num_points)
        worker.waypoint_points.resize(horizon, 3 * num_points);
      const Eigen::Map<const Batch<typename Chain::Scalar>> waypoints(trajectories.row(i).data(), horizon, dof);
      chain.controlPointPositions(waypoints, worker.waypoint_points);
      for (Index m = 0; m < num_points; ++m)
        for (Index k = 0; k < horizon; ++k)
          out.positions.row(i).template segment<3>((m * horizon + k) * 3) =
              worker.waypoint_points.row(k).template segment<3>(3 * m).template cast<double>();
      return;
    }
    for (Index k = 0; k < horizon; ++k) {
      worker.q = trajectories.row(i).segment(k * dof, dof).transpose();
      chain.controlPointPositions(worker.data, worker.q, worker.points);
      for (Index m = 0; m < num_points; ++m)
        out.positions.row(i).template segment<3>((m * horizon + k) * 3) =
            worker.points.col(m).template cast<double>().transpose();
    }
  });
}

// The vector-Jacobian product of computeFkFeatures: given d f / d positions (`feature_gradient`,
// count x M * H * 3, the layout of FkFeatures::positions) at `trajectories`, writes d f / d joints
// into `joint_gradient` (count x H * n, resized when its shape differs), each waypoint's block
// J_k^T g_k: a BatchedDifferentiableKinematicChain's batched VJP over each trajectory's waypoints,
// any other chain's Jacobians one waypoint at a time. Runs in parallel over trajectories on the default
// pool; bit-identical for any thread count. Throws DimensionMismatch on shapes that disagree, and
// InvalidArgument as computeFkFeatures for horizon and workspace.
template <DifferentiableKinematicChain Chain>
requires std::floating_point<typename Chain::Scalar>
void pullBackFkGradient(const Chain& chain, ConstBatchRef<typename Chain::Scalar> trajectories, Index horizon,
                        ConstBatchRef<double> feature_gradient, Batch<typename Chain::Scalar>& joint_gradient,
                        FkFeatureWorkspace<Chain>& workspace) {
  using Scalar = typename Chain::Scalar;
  if (&workspace.chain() != &chain)
    throw InvalidArgument("pullBackFkGradient: the workspace was made for another chain");
  if (horizon < 1) throw InvalidArgument(formatMessage("pullBackFkGradient: horizon must be >= 1, got ", horizon));
  const Index n = chain.dof(), num_points = chain.numControlPoints(), count = trajectories.rows();
  if (trajectories.cols() != horizon * n || feature_gradient.rows() != count ||
      feature_gradient.cols() != num_points * horizon * 3)
    throw DimensionMismatch(formatMessage("pullBackFkGradient: trajectories ", count, " x ", trajectories.cols(),
                                          " and a feature gradient ", feature_gradient.rows(), " x ",
                                          feature_gradient.cols(), " for horizon ", horizon, ", ", n, " joints and ",
                                          num_points, " control points"));
  if (joint_gradient.rows() != count || joint_gradient.cols() != horizon * n) joint_gradient.resize(count, horizon * n);
  ThreadPool& pool = currentThreadPool();
  workspace.reserveWorkers(pool.numThreads());
  pool.parallelFor(count, [&](Index r, int w) {
    auto& worker = workspace.worker(w);
    if constexpr (BatchedDifferentiableKinematicChain<Chain>) {
      // The trajectory's waypoints as one H x n block, their cotangents gathered into H x 3M.
      if (worker.waypoint_cotangents.rows() != horizon || worker.waypoint_cotangents.cols() != 3 * num_points)
        worker.waypoint_cotangents.resize(horizon, 3 * num_points);
      for (Index m = 0; m < num_points; ++m)
        for (Index k = 0; k < horizon; ++k)
          worker.waypoint_cotangents.row(k).template segment<3>(3 * m) =
              feature_gradient.row(r).template segment<3>((m * horizon + k) * 3).template cast<Scalar>();
      const Eigen::Map<const Batch<Scalar>> waypoints(trajectories.row(r).data(), horizon, n);
      Eigen::Map<Batch<Scalar>> out(joint_gradient.row(r).data(), horizon, n);
      chain.controlPointVjp(waypoints, worker.waypoint_cotangents, out);
      return;
    }
    for (Index k = 0; k < horizon; ++k) {
      worker.q = trajectories.row(r).segment(k * n, n).transpose();
      chain.controlPointJacobians(worker.data, worker.q, worker.jacobian);
      for (Index m = 0; m < num_points; ++m)
        worker.cotangent.template segment<3>(3 * m) =
            feature_gradient.row(r).template segment<3>((m * horizon + k) * 3).template cast<Scalar>().transpose();
      joint_gradient.row(r).segment(k * n, n).noalias() = (worker.jacobian.transpose() * worker.cotangent).transpose();
    }
  });
}

// As above with a workspace of its own (allocates; for one-off calls).
template <KinematicChain Chain>
requires std::floating_point<typename Chain::Scalar>
[[nodiscard]] FkFeatures computeFkFeatures(const Chain& chain, ConstBatchRef<typename Chain::Scalar> trajectories,
                                           Index horizon) {
  FkFeatures out;
  FkFeatureWorkspace<Chain> workspace(chain);
  computeFkFeatures(chain, trajectories, horizon, out, workspace);
  return out;
}

}  // namespace dse
