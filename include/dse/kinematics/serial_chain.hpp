#pragma once
// SerialChain<Scalar>: the forward kinematics of a serial arm of revolute, continuous and prismatic
// joints, a model of the KinematicChain concept (dse/kinematics/kinematic_chain.hpp).
//
// Frames. A chain of n = dof() movable joints has n + 1 frames, all posed in the chain's base frame:
// frame i in [0, n) is the child link of movable joint i, frame n is the tip (the last link of the
// path; it equals frame n - 1 when no fixed joint follows the last movable one). Fixed joints are
// folded into constant transforms, so
//   base_from_frame(i) = base_from_frame(i - 1) * parentFromJoint(i) * Motion_i(q_i),
//   base_from_frame(n) = base_from_frame(n - 1) * parentFromTip(),
// with base_from_frame(-1) = identity and Motion_i a rotation about / translation along the joint
// axis (dse/kinematics/joint_spec.hpp).
//
// Control points. The points whose positions MMD-FK compares (paper Eq. 6) are points fixed on
// frames; the default set and the resolution of a user's points are
// dse/kinematics/control_point_selection.hpp. Weights are 1/M each, or user-given and normalised
// to sum to one (withControlPoints, withControlPointWeights). The chain's constants are a
// ChainGeometry (dse/kinematics/chain_geometry.hpp), built from JointSpecs by foldJointSpecs.
//
// Scalar is float, double or ceres::Jet<double, N>; the same code runs for all of them, so a Jet
// chain (cast<Jet>()) differentiates any of the functions below by forward-mode autodiff.
//
// Thread-safety: a chain is immutable after construction and may be shared between threads. All
// per-call state lives in Data (make one per thread with makeData()); no function allocates after
// makeData().

#include <cmath>
#include <concepts>
#include <numbers>
#include <span>
#include <string>
#include <string_view>
#include <type_traits>
#include <utility>
#include <vector>

#include <Eigen/Geometry>

#include "dse/assert.hpp"
#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/finite_scan.hpp"
#include "dse/kinematics/batched_control_points.hpp"
#include "dse/kinematics/chain_geometry.hpp"
#include "dse/kinematics/control_point.hpp"
#include "dse/kinematics/control_point_selection.hpp"
#include "dse/kinematics/joint_spec.hpp"
#include "dse/kinematics/kinematic_chain.hpp"
#include "dse/rng.hpp"
#include "dse/weights.hpp"

namespace dse {

template <class Scalar_>
class SerialChain {
 public:
  using Scalar = Scalar_;
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;
  using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;
  using Matrix3X = Eigen::Matrix<Scalar, 3, Eigen::Dynamic>;
  using VectorX = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
  using MatrixX = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  using Pose = Eigen::Transform<Scalar, 3, Eigen::Isometry>;

  // Per-thread scratch: the frame poses of the last forwardKinematics call.
  struct Data {
    std::vector<Matrix3> frame_rotation;  // dof + 1 rotations, base_R_frame
    Matrix3X frame_position;              // 3 x (dof + 1), column i = origin of frame i (base frame)
  };

  // Builds a chain from its joints in order from the base link to the tip; the tip is the last
  // joint's child link. Fixed joints may appear anywhere. Throws InvalidArgument naming the joint
  // and field for: an empty base or link name, a repeated link or joint name, a non-finite or
  // non-rigid parent_from_joint, a zero or non-finite axis, lower >= upper or NaN limits (revolute,
  // prismatic), a velocity limit that is not > 0, no movable joint at all.
  static SerialChain fromJoints(std::string base_link, const std::vector<JointSpec>& joints);

  [[nodiscard]] Index dof() const { return static_cast<Index>(geometry_.joints.size()); }
  [[nodiscard]] Index numFrames() const { return dof() + 1; }
  [[nodiscard]] Index numControlPoints() const { return static_cast<Index>(point_frame_.size()); }

  // M weights, >= 0, summing to one.
  [[nodiscard]] const VectorX& controlPointWeights() const { return point_weight_; }
  // Frame index in [0, dof] of each control point, and its offset (3 x M) in that frame.
  [[nodiscard]] const std::vector<Index>& controlPointFrames() const { return point_frame_; }
  [[nodiscard]] const Matrix3X& controlPointOffsets() const { return point_offset_; }

  // Position limits (rad or m; -inf / +inf for continuous joints) and |qdot| limits, n entries each.
  [[nodiscard]] const VectorX& lowerLimits() const { return geometry_.lower; }
  [[nodiscard]] const VectorX& upperLimits() const { return geometry_.upper; }
  [[nodiscard]] const VectorX& velocityLimits() const { return geometry_.velocity; }

  // n movable joint names; n + 1 frame names (frame i's link, the tip last).
  [[nodiscard]] const std::vector<std::string>& jointNames() const { return geometry_.joint_names; }
  [[nodiscard]] const std::vector<std::string>& linkNames() const { return geometry_.link_names; }
  [[nodiscard]] const std::string& baseLink() const { return geometry_.base_link; }
  // Every constant of the chain (joints, tip, limits, names, link anchors).
  [[nodiscard]] const ChainGeometry<Scalar>& geometry() const { return geometry_; }

  // The first frame whose link is `link`; InvalidArgument if it names no frame.
  [[nodiscard]] Index frameIndex(std::string_view link) const {
    for (Index i = 0; i < numFrames(); ++i)
      if (geometry_.link_names[static_cast<std::size_t>(i)] == link) return i;
    throw InvalidArgument(formatMessage("SerialChain::frameIndex: '", link, "' is not a frame of the chain ",
                                        baseLink(), " -> ", linkNames().back()));
  }

  // The constants of movable joint i in [0, dof): its type, the transform from frame i - 1 (the base
  // for i = 0) to the joint frame with fixed joints folded in, and the unit axis in the joint frame.
  // A constant rotation within 1e-14 of a signed permutation (URDF rpy in multiples of pi/2, whose
  // cosines double rounds to 6e-17) is stored as that permutation exactly.
  [[nodiscard]] JointType jointType(Index i) const { return joint(i, "jointType").type; }
  [[nodiscard]] Pose parentFromJoint(Index i) const {
    const Joint& j = joint(i, "parentFromJoint");
    return makePose(j.rotation.matrix, j.translation);
  }
  [[nodiscard]] Vector3 jointAxis(Index i) const { return joint(i, "jointAxis").axis; }
  // The constant transform from frame dof - 1 to the tip (identity when the tip is the last link).
  [[nodiscard]] Pose parentFromTip() const {
    return makePose(geometry_.tip_rotation.matrix, geometry_.tip_translation);
  }

  // The same chain with other control points (see ControlPoint). Throws InvalidArgument for an empty
  // list, an unknown link or frame index, a link fixed to the base (its points never move), a
  // non-finite offset, or weights that are negative, non-finite or sum to zero.
  [[nodiscard]] SerialChain withControlPoints(const std::vector<ControlPoint>& points) const;
  // The same control points with new weights (M entries, >= 0, positive sum; normalised to sum one).
  [[nodiscard]] SerialChain withControlPointWeights(const Eigen::Ref<const Eigen::VectorXd>& weights) const;

  [[nodiscard]] Data makeData() const {
    return Data{std::vector<Matrix3>(static_cast<std::size_t>(numFrames()), Matrix3::Identity()),
                Matrix3X::Zero(3, numFrames())};
  }

  // Poses every frame for joint positions q (n entries) into data. DimensionMismatch if q or data do
  // not fit the chain, InvalidArgument if q is not finite.
  void forwardKinematics(Data& data, const Eigen::Ref<const VectorX>& q) const;

  // base_from_frame(frame) from the last forwardKinematics call on data; frame in [0, dof].
  [[nodiscard]] Pose linkPose(const Data& data, Index frame) const {
    checkData(data, "linkPose");
    if (frame < 0 || frame > dof())
      throw InvalidArgument(formatMessage("SerialChain::linkPose: frame ", frame, " is not in [0, ", dof(), "]"));
    return makePose(data.frame_rotation[static_cast<std::size_t>(frame)], data.frame_position.col(frame));
  }

  // base_from_tip at q (runs forwardKinematics).
  [[nodiscard]] Pose tipPose(Data& data, const Eigen::Ref<const VectorX>& q) const {
    forwardKinematics(data, q);
    return linkPose(data, dof());
  }

  // points (3 x M): column m = base-frame position of control point m at q. Runs forwardKinematics.
  void controlPointPositions(Data& data, const Eigen::Ref<const VectorX>& q, Eigen::Ref<Matrix3X> points) const;

  // The control points of many configurations (the BatchedKinematicChain concept): q is count x n,
  // one configuration a row; points is count x 3M, row c = [x_0 y_0 z_0 x_1 ...] at q.row(c).
  // Configurations run side by side in SIMD lanes (dse/kinematics/batched_control_points.hpp);
  // the result agrees with the one-configuration call to a few ulps. DimensionMismatch on wrong
  // sizes, InvalidArgument for a non-finite entry (naming row and joint). Allocates nothing.
  void controlPointPositions(const Eigen::Ref<const Batch<Scalar>>& q,
                             Eigen::Ref<Batch<Scalar>> points) const requires std::floating_point<Scalar> {
    const char* who = "SerialChain::controlPointPositions";
    if (q.cols() != dof())
      throw DimensionMismatch(formatMessage(who, ": q has ", q.cols(), " columns, the chain has ", dof(), " joints"));
    if (points.rows() != q.rows() || points.cols() != 3 * numControlPoints())
      throw DimensionMismatch(formatMessage(who, ": points is ", points.rows(), " x ", points.cols(), ", expected ",
                                            q.rows(), " x ", 3 * numControlPoints()));
    if (const auto bad = firstNonFinite(q))
      throw InvalidArgument(formatMessage(who, ": q(", bad->row, ", ", bad->col, ") (",
                                          jointNames()[static_cast<std::size_t>(bad->col)], ") is not finite"));
    batchedControlPointPositions(geometry_, std::span<const Index>(point_frame_), point_offset_, q, points);
  }

  // grad (count x n), row c = cotangent.row(c) d points / d q at q.row(c), for cotangent (count x
  // 3M) in the layout of the batched controlPointPositions (the BatchedDifferentiableKinematicChain
  // concept): the control points' Jacobians applied without forming them, the configurations in
  // SIMD lanes (dse/kinematics/batched_control_points.hpp); agrees with controlPointJacobians^T g
  // to rounding. Errors as the batched controlPointPositions; allocates nothing.
  void controlPointVjp(const Eigen::Ref<const Batch<Scalar>>& q, const Eigen::Ref<const Batch<Scalar>>& cotangent,
                       Eigen::Ref<Batch<Scalar>> grad) const requires std::floating_point<Scalar> {
    const char* who = "SerialChain::controlPointVjp";
    if (q.cols() != dof())
      throw DimensionMismatch(formatMessage(who, ": q has ", q.cols(), " columns, the chain has ", dof(), " joints"));
    if (cotangent.rows() != q.rows() || cotangent.cols() != 3 * numControlPoints() || grad.rows() != q.rows() ||
        grad.cols() != dof())
      throw DimensionMismatch(formatMessage(
          who, ": cotangent ", cotangent.rows(), " x ", cotangent.cols(), " and grad ", grad.rows(), " x ", grad.cols(),
          " for ", q.rows(), " configurations, ", numControlPoints(), " control points and ", dof(), " joints"));
    if (dof() > kMaxBatchedVjpJoints)
      throw InvalidArgument(formatMessage(who, ": ", dof(), " joints, at most ", kMaxBatchedVjpJoints));
    if (const auto bad = firstNonFinite(q))
      throw InvalidArgument(formatMessage(who, ": q(", bad->row, ", ", bad->col, ") (",
                                          jointNames()[static_cast<std::size_t>(bad->col)], ") is not finite"));
    batchedControlPointVjp(geometry_, std::span<const Index>(point_frame_), point_offset_, q, cotangent, grad);
  }

  // The geometric Jacobian of the tip at q, J (6 x n): rows 0-2 map qdot to the linear velocity of
  // the tip origin, rows 3-5 to the angular velocity, both in the base frame. Column i of a revolute
  // joint is [z_i x (p_tip - o_i); z_i], of a prismatic joint [z_i; 0], with z_i the joint's unit
  // axis and o_i its origin in the base frame. Runs forwardKinematics, so data then holds q's frames.
  void tipJacobian(Data& data, const Eigen::Ref<const VectorX>& q, Eigen::Ref<MatrixX> J) const;

  // tipPose and tipJacobian from one forward pass (the ManipulatorChain concept).
  Pose tipPoseAndJacobian(Data& data, const Eigen::Ref<const VectorX>& q, Eigen::Ref<MatrixX> J) const {
    tipJacobian(data, q, J);
    return linkPose(data, dof());
  }

  // The position Jacobians of all control points at q, J (3M x n): rows 3m..3m+2 are
  // d p_m / d q in the base frame (zero columns for joints after the point's frame). Runs
  // forwardKinematics.
  void controlPointJacobians(Data& data, const Eigen::Ref<const VectorX>& q, Eigen::Ref<MatrixX> J) const;

  // The same chain in another scalar (float, double, ceres::Jet).
  template <class T>
  [[nodiscard]] SerialChain<T> cast() const;

 private:
  template <class>
  friend class SerialChain;

  using Joint = ChainJoint<Scalar>;

  explicit SerialChain(ChainGeometry<Scalar> geometry) : geometry_(std::move(geometry)) {}

  static Pose makePose(const Matrix3& rotation, const Vector3& translation) {
    Pose pose = Pose::Identity();
    pose.linear() = rotation;
    pose.translation() = translation;
    return pose;
  }

  const Joint& joint(Index i, const char* who) const {
    if (i < 0 || i >= dof())
      throw InvalidArgument(formatMessage("SerialChain::", who, ": joint ", i, " is not in [0, ", dof(), ")"));
    return geometry_.joints[static_cast<std::size_t>(i)];
  }

  void checkData(const Data& data, const char* who) const {
    if (static_cast<Index>(data.frame_rotation.size()) != numFrames() || data.frame_position.cols() != numFrames())
      throw DimensionMismatch(formatMessage("SerialChain::", who, ": Data holds ", data.frame_position.cols(),
                                            " frames, the chain has ", numFrames(), " (use makeData())"));
  }

  void checkConfiguration(const Eigen::Ref<const VectorX>& q, const char* who) const {
    if (q.size() != dof())
      throw DimensionMismatch(
          formatMessage("SerialChain::", who, ": q has ", q.size(), " entries, the chain has ", dof(), " joints"));
    if (const auto bad = firstNonFinite(q))
      throw InvalidArgument(formatMessage("SerialChain::", who, ": q[", bad->row, "] (",
                                          jointNames()[static_cast<std::size_t>(bad->row)], ") is not finite"));
  }

  // The base-frame unit axis of joint i, valid after forwardKinematics.
  Vector3 worldAxis(const Data& data, Index i) const {
    const Joint& j = geometry_.joints[static_cast<std::size_t>(i)];
    const Matrix3& rotation = data.frame_rotation[static_cast<std::size_t>(i)];
    if (j.axis_index < 0) return rotation * j.axis;
    return j.axis_sign > 0 ? Vector3(rotation.col(j.axis_index)) : Vector3(-rotation.col(j.axis_index));
  }

  // d p / d q_i for a point p moved by joint i (base frame), valid after forwardKinematics.
  Vector3 pointVelocityColumn(const Data& data, Index i, const Vector3& point) const {
    const Vector3 z = worldAxis(data, i);
    if (geometry_.joints[static_cast<std::size_t>(i)].type == JointType::kPrismatic) return z;
    return z.cross(point - data.frame_position.col(i));
  }

  Vector3 controlPoint(const Data& data, Index m) const {
    const auto frame = static_cast<std::size_t>(point_frame_[static_cast<std::size_t>(m)]);
    return data.frame_position.col(Index(frame)) + data.frame_rotation[frame] * point_offset_.col(m);
  }

  void setControlPoints(std::vector<Index> frames, Matrix3X offsets, const Eigen::Ref<const Eigen::VectorXd>& weights,
                        const char* who);
  void setDefaultControlPoints();

  ChainGeometry<Scalar> geometry_;
  std::vector<Index> point_frame_;
  Matrix3X point_offset_;
  VectorX point_weight_;
};

// ---- Implementation ------------------------------------------------------------------------------

template <class Scalar>
void SerialChain<Scalar>::forwardKinematics(Data& data, const Eigen::Ref<const VectorX>& q) const {
  checkData(data, "forwardKinematics");
  checkConfiguration(q, "forwardKinematics");
  using std::cos;
  using std::sin;
  Matrix3 rotation = Matrix3::Identity();
  Vector3 position = Vector3::Zero();
  for (Index i = 0; i < dof(); ++i) {
    const Joint& j = geometry_.joints[static_cast<std::size_t>(i)];
    position += rotation * j.translation;
    j.rotation.applyTo(rotation);
    const Scalar qi = j.axis_sign < 0 ? Scalar(-q[i]) : Scalar(q[i]);
    if (j.type == JointType::kPrismatic) {
      if (j.axis_index >= 0)
        position += rotation.col(j.axis_index) * qi;
      else
        position += rotation * (j.axis * qi);
    } else if (j.axis_index >= 0) {
      // Rot(e_k, q) mixes only the two columns orthogonal to e_k.
      const int a = (j.axis_index + 1) % 3, b = (j.axis_index + 2) % 3;
      const Scalar c = cos(qi), s = sin(qi);
      const Vector3 col_a = rotation.col(a), col_b = rotation.col(b);
      rotation.col(a) = c * col_a + s * col_b;
      rotation.col(b) = c * col_b - s * col_a;
    } else {
      rotation = rotation * Eigen::AngleAxis<Scalar>(qi, j.axis).toRotationMatrix();
    }
    data.frame_rotation[static_cast<std::size_t>(i)] = rotation;
    data.frame_position.col(i) = position;
  }
  data.frame_position.col(dof()) = position + rotation * geometry_.tip_translation;
  geometry_.tip_rotation.applyTo(rotation);
  data.frame_rotation[static_cast<std::size_t>(dof())] = rotation;
}

template <class Scalar>
void SerialChain<Scalar>::controlPointPositions(Data& data, const Eigen::Ref<const VectorX>& q,
                                                Eigen::Ref<Matrix3X> points) const {
  if (points.cols() != numControlPoints())
    throw DimensionMismatch(formatMessage("SerialChain::controlPointPositions: points has ", points.cols(),
                                          " columns, the chain has ", numControlPoints(), " control points"));
  forwardKinematics(data, q);
  for (Index m = 0; m < numControlPoints(); ++m) points.col(m) = controlPoint(data, m);
}

template <class Scalar>
void SerialChain<Scalar>::tipJacobian(Data& data, const Eigen::Ref<const VectorX>& q, Eigen::Ref<MatrixX> J) const {
  if (J.rows() != 6 || J.cols() != dof())
    throw DimensionMismatch(
        formatMessage("SerialChain::tipJacobian: J is ", J.rows(), " x ", J.cols(), ", expected 6 x ", dof()));
  forwardKinematics(data, q);
  const Vector3 tip = data.frame_position.col(dof());
  for (Index i = 0; i < dof(); ++i) {
    J.template block<3, 1>(0, i) = pointVelocityColumn(data, i, tip);
    if (geometry_.joints[static_cast<std::size_t>(i)].type == JointType::kPrismatic)
      J.template block<3, 1>(3, i).setZero();
    else
      J.template block<3, 1>(3, i) = worldAxis(data, i);
  }
}

template <class Scalar>
void SerialChain<Scalar>::controlPointJacobians(Data& data, const Eigen::Ref<const VectorX>& q,
                                                Eigen::Ref<MatrixX> J) const {
  if (J.rows() != 3 * numControlPoints() || J.cols() != dof())
    throw DimensionMismatch(formatMessage("SerialChain::controlPointJacobians: J is ", J.rows(), " x ", J.cols(),
                                          ", expected ", 3 * numControlPoints(), " x ", dof()));
  forwardKinematics(data, q);
  for (Index m = 0; m < numControlPoints(); ++m) {
    const Vector3 point = controlPoint(data, m);
    const Index frame = point_frame_[static_cast<std::size_t>(m)];
    for (Index i = 0; i < dof(); ++i) {
      // Joint i moves frames i..dof (the tip is frame dof).
      if (i <= frame)
        J.template block<3, 1>(3 * m, i) = pointVelocityColumn(data, i, point);
      else
        J.template block<3, 1>(3 * m, i).setZero();
    }
  }
}

template <class Scalar>
template <class T>
SerialChain<T> SerialChain<Scalar>::cast() const {
  SerialChain<T> out(geometry_.template cast<T>());
  out.point_frame_ = point_frame_;
  out.point_offset_ = point_offset_.template cast<T>();
  out.point_weight_ = point_weight_.template cast<T>();
  return out;
}

template <class Scalar>
SerialChain<Scalar> SerialChain<Scalar>::fromJoints(std::string base_link, const std::vector<JointSpec>& joints) {
  // Built in double always: the duplicate control point test needs double's resolution.
  SerialChain<double> chain(foldJointSpecs(std::move(base_link), joints));
  chain.setDefaultControlPoints();
  if constexpr (std::is_same_v<Scalar, double>)
    return chain;
  else
    return chain.template cast<Scalar>();
}

// Instantiated only for double (fromJoints): the frame origins at a few random configurations
// decide which are distinct and moving (distinctMovingFrames).
template <class Scalar>
void SerialChain<Scalar>::setDefaultControlPoints() {
  constexpr int kSamples = 8;
  Rng rng(0x5e71a1c4a1full);
  Data data = makeData();
  std::vector<Eigen::Matrix3Xd> origins;
  for (int s = 0; s < kSamples; ++s) {
    VectorX q(dof());
    for (Index i = 0; i < dof(); ++i) {
      const double lower = lowerLimits()[i], upper = upperLimits()[i];
      const bool bounded = std::isfinite(lower) && std::isfinite(upper);
      const double span = jointType(i) == JointType::kPrismatic ? 1.0 : std::numbers::pi;
      q[i] = bounded ? rng.uniform(lower, upper) : rng.uniform(-span, span);
    }
    forwardKinematics(data, q);
    origins.push_back(data.frame_position);
  }
  std::vector<Index> frames = distinctMovingFrames(origins);
  const auto m = static_cast<Index>(frames.size());
  setControlPoints(std::move(frames), Matrix3X::Zero(3, m), Eigen::VectorXd::Ones(m), "fromJoints");
}

template <class Scalar>
void SerialChain<Scalar>::setControlPoints(std::vector<Index> frames, Matrix3X offsets,
                                           const Eigen::Ref<const Eigen::VectorXd>& weights, const char* who) {
  DSE_ASSERT(static_cast<Index>(frames.size()) == offsets.cols());
  if (weights.size() != static_cast<Index>(frames.size()))
    throw DimensionMismatch(
        formatMessage("SerialChain::", who, ": ", weights.size(), " weights for ", frames.size(), " control points"));
  const double sum = checkNonNegativeWeights(formatMessage("SerialChain::", who), "control point weights", weights);
  point_frame_ = std::move(frames);
  point_offset_ = std::move(offsets);
  point_weight_ = (weights / sum).template cast<Scalar>();
}

template <class Scalar>
SerialChain<Scalar> SerialChain<Scalar>::withControlPoints(const std::vector<ControlPoint>& points) const {
  ResolvedControlPoints<Scalar> resolved = resolveControlPoints(geometry_.anchors, dof(), points);
  SerialChain out = *this;
  out.setControlPoints(std::move(resolved.frames), std::move(resolved.offsets), resolved.weights, "withControlPoints");
  return out;
}

template <class Scalar>
SerialChain<Scalar> SerialChain<Scalar>::withControlPointWeights(
    const Eigen::Ref<const Eigen::VectorXd>& weights) const {
  SerialChain out = *this;
  out.setControlPoints(point_frame_, point_offset_, weights, "withControlPointWeights");
  return out;
}

}  // namespace dse
