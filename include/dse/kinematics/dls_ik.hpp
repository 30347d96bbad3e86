#pragma once
// Damped-least-squares differential inverse kinematics of the tip of any ManipulatorChain
// (dse/kinematics/kinematic_chain.hpp), e.g. a SerialChain.
//
// One step at joint positions q towards a target pose (p*, R*):
//   e   = [p* - p(q); log(R* R(q)^T)]        position error (m) and rotation-vector error (rad),
//                                             both in the base frame; only the first block in
//                                             position mode
//   v   = [k_p e_p; k_o e_o]
//   A   = J J^T + lambda^2 I                 J the tip's geometric Jacobian (6 x n, or its 3
//                                             position rows)
//   dq  = J^T A^-1 v + (z - J^T A^-1 J z)    the second term is z = k_n (q_mid - q) on the joints
//                                             with finite limits, projected onto the (damped)
//                                             null space: it pulls towards mid-range without
//                                             disturbing the task
//   dq *= min(1, max_step / |dq|_inf)
//   q  <- clamp(q + dq, lower, upper)
// so every iterate stays within the joint limits (Wampler 1986; Nakamura & Hanafusa 1986). A joint
// at a limit whose dq points outwards is removed from J and z and dq solved again (at most n + 1
// solves), so the other joints do its share of the task (Baerlocher & Boulic 2004).
//
// solveIk repeats the step until the error is within tolerance; dlsStep takes one step, for
// tracking a moving target (call it once per control tick with the current target).
//
// No function here allocates, except solveIk for its result vector (and its workspace in the
// overload that makes one). Thread-safety: as the chain's: one Data and one IkWorkspace per thread.

#include <cmath>
#include <concepts>

#include <Eigen/Cholesky>
#include <Eigen/Geometry>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/kinematics/kinematic_chain.hpp"

namespace dse {

enum class IkMode : int {
  kPose = 0,      // position and orientation of the tip (6-D error)
  kPosition = 1,  // position of the tip only (3-D error); the target's rotation is ignored
};

struct IkOptions {
  IkMode mode = IkMode::kPose;
  double damping = 1e-2;                // lambda > 0 (m or rad): bounds |dq| near singularities
  double position_gain = 1.0;           // k_p in (0, 1]: fraction of the position error removed per step
  double orientation_gain = 1.0;        // k_o in (0, 1]
  double null_space_gain = 0.05;        // k_n >= 0: fraction of the distance to mid-range per step
  double max_step = 0.2;                // > 0: largest joint change per step, rad or m
  int max_iterations = 200;             // >= 1 (solveIk)
  double position_tolerance = 1e-4;     // > 0, m (solveIk)
  double orientation_tolerance = 1e-3;  // > 0, rad (solveIk; ignored in position mode)
};

// The tip's error before a step: |p* - p| and |log(R* R^T)| (the angle between R* and R, in [0, pi]).
template <class Scalar>
struct IkError {
  Scalar position;
  Scalar orientation;
};

template <class Scalar>
struct IkResult {
  Eigen::Matrix<Scalar, Eigen::Dynamic, 1> q;  // the last iterate, within the limits
  bool converged = false;                      // both errors within tolerance (position only in kPosition)
  int iterations = 0;                          // steps taken
  Scalar position_error = Scalar(0);           // at q
  Scalar orientation_error = Scalar(0);        // at q
};

// Scratch for the IK of one chain; sized once, reused without allocation.
template <class Scalar>
struct alignas(kWorkspaceAlignment) IkWorkspace {
  using VectorX = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
  using Matrix6 = Eigen::Matrix<Scalar, 6, 6>;
  using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;

  // The factorisations start from the identity: Eigen's default-constructed LLT leaves its status
  // uninitialised, and copying one (a std::vector of workspaces growing) reads it, which UBSan
  // reports as an invalid enum value.
  template <ManipulatorChain Chain>
  requires std::same_as<typename Chain::Scalar, Scalar>
  explicit IkWorkspace(const Chain& chain) : IkWorkspace(chain.dof()) {}

  explicit IkWorkspace(Index dof)
      : jacobian(6, dof),
        masked(6, dof),
        step(dof),
        pull(dof),
        active(dof),
        llt6(Matrix6::Identity()),
        llt3(Matrix3::Identity()) {}

  Eigen::Matrix<Scalar, 6, Eigen::Dynamic> jacobian;
  Eigen::Matrix<Scalar, 6, Eigen::Dynamic> masked;  // jacobian without the joints blocked at a limit
  Eigen::Matrix<Scalar, 6, 1> error;
  Eigen::Matrix<Scalar, 6, 1> solved;
  VectorX step, pull;
  VectorX active;  // 1 for a joint taking part in the step, 0 for one blocked at a limit
  Matrix6 gram6;
  Matrix3 gram3;
  Eigen::LLT<Matrix6> llt6;
  Eigen::LLT<Matrix3> llt3;
};

namespace detail {

inline void checkIkOptions(const IkOptions& o, const char* who) {
  const auto fail = [who](const char* field, double value, const char* domain) {
    return InvalidArgument(formatMessage(who, ": IkOptions::", field, " = ", value, " is not ", domain));
  };
  if (o.mode != IkMode::kPose && o.mode != IkMode::kPosition)
    throw InvalidArgument(formatMessage(who, ": IkOptions::mode = ", static_cast<int>(o.mode), " is not a mode"));
  if (!(o.damping > 0.0) || !std::isfinite(o.damping)) throw fail("damping", o.damping, "finite and > 0");
  if (!(o.position_gain > 0.0 && o.position_gain <= 1.0)) throw fail("position_gain", o.position_gain, "in (0, 1]");
  if (!(o.orientation_gain > 0.0 && o.orientation_gain <= 1.0))
    throw fail("orientation_gain", o.orientation_gain, "in (0, 1]");
  if (!(o.null_space_gain >= 0.0) || !std::isfinite(o.null_space_gain))
    throw fail("null_space_gain", o.null_space_gain, "finite and >= 0");
  if (!(o.max_step > 0.0)) throw fail("max_step", o.max_step, "> 0");
  if (o.max_iterations < 1) throw fail("max_iterations", o.max_iterations, ">= 1");
  if (!(o.position_tolerance > 0.0)) throw fail("position_tolerance", o.position_tolerance, "> 0");
  if (!(o.orientation_tolerance > 0.0)) throw fail("orientation_tolerance", o.orientation_tolerance, "> 0");
}

template <class Scalar>
using IkPose = Eigen::Transform<Scalar, 3, Eigen::Isometry>;
template <class Scalar>
using IkVector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;

template <ManipulatorChain Chain>
void checkIkArguments(const Chain& chain, const IkPose<typename Chain::Scalar>& target,
                      const IkWorkspace<typename Chain::Scalar>& workspace, const IkOptions& options, const char* who) {
  checkIkOptions(options, who);
  using std::isfinite;
  bool finite = true;
  for (Index r = 0; r < 3; ++r)
    for (Index c = 0; c < 4; ++c) finite = finite && isfinite(target.matrix()(r, c));
  if (!finite) throw InvalidArgument(formatMessage(who, ": the target pose is not finite"));
  if (workspace.jacobian.cols() != chain.dof())
    throw DimensionMismatch(formatMessage(who, ": the IkWorkspace was made for ", workspace.jacobian.cols(),
                                          " joints, the chain has ", chain.dof()));
}

// Jacobian and error at q into the workspace.
template <ManipulatorChain Chain>
IkError<typename Chain::Scalar> ikEvaluate(const Chain& chain, typename Chain::Data& data,
                                           const IkPose<typename Chain::Scalar>& target,
                                           const Eigen::Ref<const IkVector<typename Chain::Scalar>>& q,
                                           IkWorkspace<typename Chain::Scalar>& ws) {
  using Scalar = typename Chain::Scalar;
  using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;
  const IkPose<Scalar> tip = chain.tipPoseAndJacobian(data, q, ws.jacobian);
  ws.error.template head<3>() = target.translation() - tip.translation();
  const Matrix3 rotation_error = target.linear() * tip.linear().transpose();
  const Eigen::AngleAxis<Scalar> angle_axis(rotation_error);
  ws.error.template tail<3>() = angle_axis.angle() * angle_axis.axis();
  return {ws.error.template head<3>().norm(), ws.error.template tail<3>().norm()};
}

template <class Scalar>
Scalar clampToLimits(const Scalar& x, const Scalar& lower, const Scalar& upper) {
  return x < lower ? lower : (upper < x ? upper : x);
}

// One step from q with the Jacobian and error in the workspace.
template <ManipulatorChain Chain>
void ikApply(const Chain& chain, Eigen::Ref<IkVector<typename Chain::Scalar>> q, const IkOptions& o,
             IkWorkspace<typename Chain::Scalar>& ws) {
  using Scalar = typename Chain::Scalar;
  using std::isfinite;
  const Index n = chain.dof();
  const Scalar damping2 = Scalar(o.damping * o.damping);
  const auto& lower = chain.lowerLimits();
  const auto& upper = chain.upperLimits();
  const bool pose = o.mode == IkMode::kPose;
  ws.error.template head<3>() *= Scalar(o.position_gain);
  ws.error.template tail<3>() *= Scalar(o.orientation_gain);
  ws.active.setOnes();
  // A joint at a limit whose step points outwards is taken out of the problem and the step solved
  // again without it; clamping alone would leave the other joints a step computed for its motion.
  for (Index pass = 0; pass <= n; ++pass) {
    ws.masked.noalias() = ws.jacobian * ws.active.asDiagonal();
    for (Index i = 0; i < n; ++i) {
      const bool bounded = isfinite(lower[i]) && isfinite(upper[i]);
      ws.pull[i] =
          bounded ? ws.active[i] * Scalar(o.null_space_gain) * (Scalar(0.5) * (lower[i] + upper[i]) - q[i]) : Scalar(0);
    }
    // dq = J^T A^-1 (v - J z) + z: the task step plus the pull projected onto the null space.
    if (pose) {
      ws.gram6.noalias() = ws.masked.lazyProduct(ws.masked.transpose());
      ws.gram6.diagonal().array() += damping2;
      ws.llt6.compute(ws.gram6);
      ws.solved.noalias() = ws.error - ws.masked * ws.pull;
      ws.llt6.solveInPlace(ws.solved);
      ws.step.noalias() = ws.masked.transpose() * ws.solved;
    } else {
      const auto J = ws.masked.template topRows<3>();
      ws.gram3.noalias() = J.lazyProduct(J.transpose());
      ws.gram3.diagonal().array() += damping2;
      ws.llt3.compute(ws.gram3);
      auto solved = ws.solved.template head<3>();
      solved.noalias() = ws.error.template head<3>() - J * ws.pull;
      ws.llt3.solveInPlace(solved);
      ws.step.noalias() = J.transpose() * solved;
    }
    ws.step += ws.pull;
    bool blocked = false;
    for (Index i = 0; i < n; ++i)
      if (ws.active[i] != Scalar(0) &&
          ((q[i] >= upper[i] && ws.step[i] > Scalar(0)) || (q[i] <= lower[i] && ws.step[i] < Scalar(0)))) {
        ws.active[i] = Scalar(0);
        blocked = true;
      }
    if (!blocked) break;
  }
  using std::abs;
  Scalar largest = Scalar(0);
  for (Index i = 0; i < n; ++i) largest = abs(ws.step[i]) > largest ? abs(ws.step[i]) : largest;
  if (largest > Scalar(o.max_step)) ws.step *= Scalar(o.max_step) / largest;
  for (Index i = 0; i < n; ++i) q[i] = clampToLimits(q[i] + ws.step[i], lower[i], upper[i]);
}

}  // namespace detail

// One DLS step of q (n entries, updated in place and clamped into the limits) towards target, the
// desired base_from_tip. Returns the error at q before the step. Throws InvalidArgument for invalid
// options or a non-finite target or q, DimensionMismatch for q, data or workspace of another size.
template <ManipulatorChain Chain>
IkError<typename Chain::Scalar> dlsStep(const Chain& chain, typename Chain::Data& data,
                                        const detail::IkPose<typename Chain::Scalar>& target,
                                        Eigen::Ref<detail::IkVector<typename Chain::Scalar>> q,
                                        const IkOptions& options, IkWorkspace<typename Chain::Scalar>& workspace) {
  using Scalar = typename Chain::Scalar;
  detail::checkIkArguments(chain, target, workspace, options, "dlsStep");
  const IkError<Scalar> error = detail::ikEvaluate(chain, data, target, q, workspace);
  detail::ikApply(chain, q, options, workspace);
  return error;
}

// Iterates dlsStep from q_start (clamped into the limits first) until the error is within the
// tolerances or max_iterations steps were taken. Not converging is reported in the result, not
// thrown. Errors as dlsStep.
template <ManipulatorChain Chain>
IkResult<typename Chain::Scalar> solveIk(const Chain& chain, typename Chain::Data& data,
                                         const detail::IkPose<typename Chain::Scalar>& target,
                                         const Eigen::Ref<const detail::IkVector<typename Chain::Scalar>>& q_start,
                                         const IkOptions& options, IkWorkspace<typename Chain::Scalar>& workspace) {
  using Scalar = typename Chain::Scalar;
  detail::checkIkArguments(chain, target, workspace, options, "solveIk");
  if (q_start.size() != chain.dof())
    throw DimensionMismatch(
        formatMessage("solveIk: q_start has ", q_start.size(), " entries, the chain has ", chain.dof(), " joints"));
  IkResult<Scalar> result;
  result.q.resize(chain.dof());
  for (Index i = 0; i < chain.dof(); ++i)
    result.q[i] = detail::clampToLimits(q_start[i], chain.lowerLimits()[i], chain.upperLimits()[i]);
  for (;;) {
    const IkError<Scalar> error = detail::ikEvaluate(chain, data, target, result.q, workspace);
    result.position_error = error.position;
    result.orientation_error = error.orientation;
    result.converged =
        error.position <= Scalar(options.position_tolerance) &&
        (options.mode == IkMode::kPosition || error.orientation <= Scalar(options.orientation_tolerance));
    if (result.converged || result.iterations == options.max_iterations) return result;
    detail::ikApply(chain, result.q, options, workspace);
    ++result.iterations;
  }
}

template <ManipulatorChain Chain>
IkResult<typename Chain::Scalar> solveIk(const Chain& chain, typename Chain::Data& data,
                                         const detail::IkPose<typename Chain::Scalar>& target,
                                         const Eigen::Ref<const detail::IkVector<typename Chain::Scalar>>& q_start,
                                         const IkOptions& options = {}) {
  IkWorkspace<typename Chain::Scalar> workspace(chain);
  return solveIk(chain, data, target, q_start, options, workspace);
}

}  // namespace dse
