#pragma once
// Joint-space demonstrations of a task-space skill, made the way the paper made its datasets
// (§IV-A): from a random start pose, the skill's end-effector path is tracked by damped-least-
// squares differential IK and recorded at the trajectory's waypoints.
//
// One attempt, with its own Rng(seed, attempt):
//   1. start pose: the home configuration's tip pose, its position moved uniformly within
//      +-start_box, its orientation turned by a rotation vector drawn uniformly from the ball of
//      radius start_rotation; q_0 = solveIk(start pose) from home. Not converging rejects the
//      attempt (counted as failed_start).
//   2. phases s_0 = 0 < s_1 < ... < s_{H-1} = 1, evenly spaced, or with timing jitter: increments
//      1 + timing_jitter * N(0, 1), floored at 0.2, renormalised.
//   3. between waypoints, `substeps` dlsStep calls follow the commanded pose at intermediate
//      phases; at each waypoint up to `corrections` more steps bring the error below half the
//      tolerance. The waypoint is recorded; an error above the tolerance (position_tolerance m,
//      orientation_tolerance rad) against the commanded pose rejects the attempt (failed_tracking).
//   4. measurement noise: joint_noise * N(0, 1) rad added to every recorded position, clamped
//      into the joint limits (the hand-guided, noisy demonstrations of the paper's S and Spring
//      experiments).
// The commanded pose at phase s is commandedPose(start, skill(s)) (motion_primitive.hpp).
// Attempts run in parallel; they are accepted in attempt order, so the dataset depends only on the
// seed, never on the thread count. Failures are never silent: the report counts them, and fewer
// than `count` accepted trajectories within max_attempts is a NumericalError.

#include <algorithm>
#include <cmath>
#include <concepts>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "dse/data/trajectory_dataset.hpp"
#include "dse/error.hpp"
#include "dse/kinematics/dls_ik.hpp"
#include "dse/kinematics/kinematic_chain.hpp"
#include "dse/memory_budget.hpp"
#include "dse/motion/skill_mixture.hpp"
#include "dse/rng.hpp"
#include "dse/thread_pool.hpp"

namespace dse {

struct DemonstrationOptions {
  Index horizon = 32;    // waypoints per trajectory (the benchmark workload's 32)
  double dt = 0.1;       // seconds between waypoints, stored as metadata
  int substeps = 12;     // dlsStep calls per waypoint interval
  int corrections = 20;  // at most this many extra steps at each waypoint
  Eigen::Vector3d start_box = Eigen::Vector3d::Constant(0.08);  // m, half extents around home's tip
  double start_rotation = 0.25;                                 // rad, radius of the start orientation perturbation
  double position_tolerance = 2e-3;                             // m, largest accepted tracking error at a waypoint
  double orientation_tolerance = 0.02;                          // rad
  double joint_noise = 0.0;    // rad, std of the measurement noise on recorded waypoints
  double timing_jitter = 0.0;  // relative std of the phase increments
  Index max_attempts = 0;      // 0: 4 * count + 16
  std::uint64_t seed = 0;
  IkOptions ik = trackingIk();  // for the start solve and the tracking

  static IkOptions trackingIk() {
    IkOptions o;
    o.damping = 5e-3;
    o.max_iterations = 300;
    o.position_tolerance = 2e-4;
    o.orientation_tolerance = 2e-3;
    return o;
  }
};

struct DemonstrationReport {
  Index requested = 0;
  Index accepted = 0;
  Index attempts = 0;
  Index failed_start = 0;
  Index failed_tracking = 0;
  double max_position_error = 0.0;             // m, over the accepted trajectories' waypoints
  double max_orientation_error = 0.0;          // rad
  std::vector<std::size_t> components;         // the mixture component each accepted trajectory follows
  std::vector<Eigen::Isometry3d> start_poses;  // the commanded start pose of each accepted trajectory

  [[nodiscard]] std::string summary() const {
    return formatMessage(accepted, "/", requested, " trajectories from ", attempts, " attempts (", failed_start,
                         " unreachable starts, ", failed_tracking, " lost tracking); max tracking error ",
                         max_position_error * 1e3, " mm, ", max_orientation_error, " rad");
  }
};

// The commanded pose at an offset from the start pose (motion_primitive.hpp's convention).
inline Eigen::Isometry3d commandedPose(const Eigen::Isometry3d& start, const PoseOffset& offset) {
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.translation() = start.translation() + offset.position;
  const double angle = offset.rotation.norm();
  const Eigen::Matrix3d turn =
      angle > 0.0 ? Eigen::AngleAxisd(angle, offset.rotation / angle).toRotationMatrix() : Eigen::Matrix3d::Identity();
  pose.linear() = turn * start.linear();
  return pose;
}

namespace detail {

inline double rotationAngle(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return Eigen::AngleAxisd(a * b.transpose()).angle();
}

struct DemonstrationAttempt {
  enum class Outcome { kAccepted, kFailedStart, kFailedTracking } outcome = Outcome::kFailedStart;
  Eigen::VectorXd row;  // horizon * dof, waypoint-major
  std::size_t component = 0;
  Eigen::Isometry3d start = Eigen::Isometry3d::Identity();
  double max_position_error = 0.0;
  double max_orientation_error = 0.0;
};

template <ManipulatorChain Chain>
void runDemonstrationAttempt(const Chain& chain, typename Chain::Data& data, IkWorkspace<double>& ik,
                             const Eigen::VectorXd& home, const SkillMixture& skill, const DemonstrationOptions& o,
                             std::uint64_t attempt, DemonstrationAttempt& out) {
  Rng rng(o.seed, attempt);
  const Index n = chain.dof(), H = o.horizon;
  out.component = skill.draw(rng);
  const Skill& path = skill.components[out.component];

  Eigen::Isometry3d start = chain.tipPose(data, home);
  for (int c = 0; c < 3; ++c) start.translation()[c] += rng.uniform(-o.start_box[c], o.start_box[c]);
  Eigen::Vector3d turn;
  do {
    turn = Eigen::Vector3d(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1));
  } while (turn.squaredNorm() > 1.0);
  start = commandedPose(start, PoseOffset{Eigen::Vector3d::Zero(), o.start_rotation * turn});
  out.start = start;

  const IkResult<double> solved = solveIk(chain, data, start, home, o.ik, ik);
  if (!solved.converged) {
    out.outcome = DemonstrationAttempt::Outcome::kFailedStart;
    return;
  }

  std::vector<double> phase(static_cast<std::size_t>(H), 0.0);
  for (Index k = 1; k < H; ++k)
    phase[k] = phase[k - 1] + (o.timing_jitter > 0.0 ? std::max(0.2, 1.0 + o.timing_jitter * rng.normal()) : 1.0);
  for (auto& s : phase) s = H > 1 ? s / phase[H - 1] : 0.0;

  Eigen::VectorXd q = solved.q;
  out.row.resize(H * n);
  out.max_position_error = out.max_orientation_error = 0.0;
  const double settle_position = 0.5 * o.position_tolerance, settle_orientation = 0.5 * o.orientation_tolerance;
  for (Index k = 0; k < H; ++k) {
    if (k > 0)
      for (int j = 1; j <= o.substeps; ++j) {
        const double s = phase[k - 1] + (phase[k] - phase[k - 1]) * j / o.substeps;
        dlsStep(chain, data, commandedPose(start, path(s)), q, o.ik, ik);
      }
    const Eigen::Isometry3d target = commandedPose(start, path(phase[k]));
    double position_error = 0.0, orientation_error = 0.0;
    for (int c = 0;; ++c) {
      const Eigen::Isometry3d reached = chain.tipPose(data, q);
      position_error = (reached.translation() - target.translation()).norm();
      orientation_error = rotationAngle(target.linear(), reached.linear());
      if ((position_error <= settle_position && orientation_error <= settle_orientation) || c == o.corrections) break;
      dlsStep(chain, data, target, q, o.ik, ik);
    }
    if (position_error > o.position_tolerance || orientation_error > o.orientation_tolerance) {
      out.outcome = DemonstrationAttempt::Outcome::kFailedTracking;
      return;
    }
    out.max_position_error = std::max(out.max_position_error, position_error);
    out.max_orientation_error = std::max(out.max_orientation_error, orientation_error);
    out.row.segment(k * n, n) = q;
  }
  if (o.joint_noise > 0.0)
    for (Index k = 0; k < H; ++k)
      for (Index j = 0; j < n; ++j)
        out.row[k * n + j] = std::clamp(out.row[k * n + j] + o.joint_noise * rng.normal(), chain.lowerLimits()[j],
                                        chain.upperLimits()[j]);
  out.outcome = DemonstrationAttempt::Outcome::kAccepted;
}

inline void checkDemonstrationOptions(const DemonstrationOptions& o, Index count) {
  const auto fail = [](const char* field, double value, const char* domain) {
    return InvalidArgument(
        formatMessage("generateDemonstrations: DemonstrationOptions::", field, " = ", value, " is not ", domain));
  };
  if (count < 1) throw InvalidArgument(formatMessage("generateDemonstrations: count = ", count, " < 1"));
  if (o.horizon < 1) throw fail("horizon", double(o.horizon), ">= 1");
  if (!(o.dt >= 0.0)) throw fail("dt", o.dt, ">= 0");
  if (o.substeps < 1) throw fail("substeps", o.substeps, ">= 1");
  if (o.corrections < 0) throw fail("corrections", o.corrections, ">= 0");
  if (!(o.start_box.array() >= 0.0).all() || !o.start_box.allFinite())
    throw fail("start_box", o.start_box.minCoeff(), "finite and >= 0");
  if (!(o.start_rotation >= 0.0 && o.start_rotation < 3.14))
    throw fail("start_rotation", o.start_rotation, "in [0, pi)");
  if (!(o.position_tolerance > 0.0)) throw fail("position_tolerance", o.position_tolerance, "> 0");
  if (!(o.orientation_tolerance > 0.0)) throw fail("orientation_tolerance", o.orientation_tolerance, "> 0");
  if (!(o.joint_noise >= 0.0) || !std::isfinite(o.joint_noise)) throw fail("joint_noise", o.joint_noise, ">= 0");
  if (!(o.timing_jitter >= 0.0) || !std::isfinite(o.timing_jitter))
    throw fail("timing_jitter", o.timing_jitter, ">= 0");
  if (o.max_attempts < 0) throw fail("max_attempts", double(o.max_attempts), ">= 0");
}

// The dataset's rows, before anything is allocated: count x horizon x dof doubles.
inline void checkDemonstrationSize(const DemonstrationOptions& o, Index count, Index dof) {
  if (o.horizon > std::numeric_limits<Index>::max() / Index{sizeof(double)} / std::max<Index>(dof, 1))
    throw InvalidArgument(
        formatMessage("generateDemonstrations: DemonstrationOptions::horizon = ", o.horizon, " is too long to store"));
  checkMemoryBudget("generateDemonstrations", "count", count, o.horizon * dof * Index{sizeof(double)});
}

}  // namespace detail

// `count` demonstrations of `skill` on `chain`, starting around the configuration `home` (e.g.
// fr3ReadyPose()). Metadata: the chain's joint names, dt and the skill's name; robot is left to
// the caller. Throws InvalidArgument for bad options or a home outside the limits,
// DimensionMismatch for a home of another size, NumericalError when fewer than `count`
// attempts succeed within max_attempts (the report, when given, says why).
template <ManipulatorChain Chain>
requires std::same_as<typename Chain::Scalar, double> TrajectoryDataset generateDemonstrations(
    const Chain& chain, const Eigen::VectorXd& home, const SkillMixture& skill, Index count,
    const DemonstrationOptions& options = {}, DemonstrationReport* report = nullptr, ThreadPool* pool = nullptr) {
  detail::checkDemonstrationOptions(options, count);
  detail::checkDemonstrationSize(options, count, chain.dof());
  skill.validate();
  if (home.size() != chain.dof())
    throw DimensionMismatch(formatMessage("generateDemonstrations: home has ", home.size(), " entries, the chain has ",
                                          chain.dof(), " joints"));
  if ((home.array() < chain.lowerLimits().array()).any() || (home.array() > chain.upperLimits().array()).any())
    throw InvalidArgument("generateDemonstrations: home is outside the joint limits");
  const ThreadPoolScope scope(pool);
  ThreadPool& threads = currentThreadPool();
  const Index max_attempts = options.max_attempts > 0 ? options.max_attempts : 4 * count + 16;

  std::vector<typename Chain::Data> data;
  std::vector<IkWorkspace<double>> ik;
  for (int w = 0; w < threads.numThreads(); ++w) {
    data.push_back(chain.makeData());
    ik.emplace_back(chain);
  }
  DemonstrationReport local;
  DemonstrationReport& r = report ? *report : local;
  r = DemonstrationReport{};
  r.requested = count;
  Batch<double> rows(count, options.horizon * chain.dof());
  std::vector<detail::DemonstrationAttempt> block;
  while (r.accepted < count && r.attempts < max_attempts) {
    const Index size = std::min(std::max<Index>(count - r.accepted, 8), max_attempts - r.attempts);
    block.assign(static_cast<std::size_t>(size), {});
    const Index first = r.attempts;
    threads.parallelFor(size, [&](Index i, int worker) {
      detail::runDemonstrationAttempt(chain, data[worker], ik[worker], home, skill, options,
                                      static_cast<std::uint64_t>(first + i), block[i]);
    });
    for (const auto& attempt : block) {
      if (r.accepted == count) break;
      ++r.attempts;
      switch (attempt.outcome) {
        case detail::DemonstrationAttempt::Outcome::kFailedStart:
          ++r.failed_start;
          break;
        case detail::DemonstrationAttempt::Outcome::kFailedTracking:
          ++r.failed_tracking;
          break;
        case detail::DemonstrationAttempt::Outcome::kAccepted:
          rows.row(r.accepted) = attempt.row.transpose();
          r.components.push_back(attempt.component);
          r.start_poses.push_back(attempt.start);
          r.max_position_error = std::max(r.max_position_error, attempt.max_position_error);
          r.max_orientation_error = std::max(r.max_orientation_error, attempt.max_orientation_error);
          ++r.accepted;
          break;
      }
    }
  }
  if (r.accepted < count)
    throw NumericalError(formatMessage("generateDemonstrations(", skill.name, "): ", r.summary()));
  TrajectoryMetadata metadata;
  metadata.skill = skill.name;
  metadata.dt = options.dt;
  if constexpr (requires { chain.jointNames(); }) metadata.joint_names = chain.jointNames();
  return TrajectoryDataset(std::move(rows), options.horizon, std::move(metadata));
}

}  // namespace dse
