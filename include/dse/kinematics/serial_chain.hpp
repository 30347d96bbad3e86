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
// frames. The default is the distinct frame origins in chain order, tip included: an origin that
// coincides with an earlier one for every configuration (on the FR3 link2 with link1, link6 with
// link5) is dropped, so no point is counted twice, and so is an origin that never moves (on the FR3
// link1, on joint 1's axis): the FR3 gets link3, link4, link5, link7 and the flange, the 5 points
// of the benchmarks' pinned workload. Weights are 1/M each, or user-given and
// normalised to sum to one (withControlPoints, withControlPointWeights).
//
// Scalar is float, double or ceres::Jet<double, N>; the same code runs for all of them, so a Jet
// chain (cast<Jet>()) differentiates any of the functions below by forward-mode autodiff.
//
// Thread-safety: a chain is immutable after construction and may be shared between threads. All
// per-call state lives in Data (make one per thread with makeData()); no function allocates after
// makeData().

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numbers>
#include <string>
#include <string_view>
#include <type_traits>
#include <utility>
#include <variant>
#include <vector>

#include <Eigen/Geometry>

#include "dse/assert.hpp"
#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/finite_scan.hpp"
#include "dse/kinematics/control_point.hpp"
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

  [[nodiscard]] Index dof() const { return static_cast<Index>(joints_.size()); }
  [[nodiscard]] Index numFrames() const { return dof() + 1; }
  [[nodiscard]] Index numControlPoints() const { return static_cast<Index>(point_frame_.size()); }

  // M weights, >= 0, summing to one.
  [[nodiscard]] const VectorX& controlPointWeights() const { return point_weight_; }
  // Frame index in [0, dof] of each control point, and its offset (3 x M) in that frame.
  [[nodiscard]] const std::vector<Index>& controlPointFrames() const { return point_frame_; }
  [[nodiscard]] const Matrix3X& controlPointOffsets() const { return point_offset_; }

  // Position limits (rad or m; -inf / +inf for continuous joints) and |qdot| limits, n entries each.
  [[nodiscard]] const VectorX& lowerLimits() const { return lower_; }
  [[nodiscard]] const VectorX& upperLimits() const { return upper_; }
  [[nodiscard]] const VectorX& velocityLimits() const { return velocity_; }

  // n movable joint names; n + 1 frame names (frame i's link, the tip last).
  [[nodiscard]] const std::vector<std::string>& jointNames() const { return joint_names_; }
  [[nodiscard]] const std::vector<std::string>& linkNames() const { return link_names_; }
  [[nodiscard]] const std::string& baseLink() const { return base_link_; }

  // The first frame whose link is `link`; InvalidArgument if it names no frame.
  [[nodiscard]] Index frameIndex(std::string_view link) const {
    for (Index i = 0; i < numFrames(); ++i)
      if (link_names_[static_cast<std::size_t>(i)] == link) return i;
    throw InvalidArgument(formatMessage("SerialChain::frameIndex: '", link, "' is not a frame of the chain ",
                                        base_link_, " -> ", link_names_.back()));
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
  [[nodiscard]] Pose parentFromTip() const { return makePose(tip_rotation_.matrix, tip_translation_); }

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

  // A constant rotation, applied on the right (r <- r * matrix). One within 1e-14 of a signed
  // permutation (URDF rpy in multiples of pi/2, the common case) is stored as that permutation
  // exactly and only moves columns: column c of r * matrix is sign[c] * r.col(source[c]).
  struct ConstantRotation {
    enum class Kind : int { kGeneral, kPermutation, kIdentity };
    Matrix3 matrix;
    Kind kind = Kind::kGeneral;
    std::array<int, 3> source{0, 1, 2};
    std::array<int, 3> sign{1, 1, 1};

    // Used on double chains only (buildFromJoints); cast() carries the result to other scalars.
    static ConstantRotation classify(const Matrix3& m) {
      using std::abs;
      ConstantRotation out{m};
      constexpr double kSnap = 1e-14;
      for (int c = 0; c < 3; ++c) {
        int found = -1;
        for (int r = 0; r < 3; ++r) {
          if (abs(abs(m(r, c)) - Scalar(1)) < Scalar(kSnap) && found < 0)
            found = r;
          else if (!(abs(m(r, c)) < Scalar(kSnap)))
            return out;
        }
        if (found < 0) return out;
        out.source[std::size_t(c)] = found;
        out.sign[std::size_t(c)] = m(found, c) > Scalar(0) ? 1 : -1;
      }
      out.matrix.setZero();
      for (int c = 0; c < 3; ++c) out.matrix(out.source[std::size_t(c)], c) = Scalar(out.sign[std::size_t(c)]);
      out.kind = out.matrix == Matrix3::Identity() ? Kind::kIdentity : Kind::kPermutation;
      return out;
    }

    void applyTo(Matrix3& r) const {
      if (kind == Kind::kIdentity) return;
      if (kind == Kind::kGeneral) {
        r = r * matrix;
        return;
      }
      const Matrix3 copy = r;
      for (int c = 0; c < 3; ++c) {
        if (sign[std::size_t(c)] > 0)
          r.col(c) = copy.col(source[std::size_t(c)]);
        else
          r.col(c) = -copy.col(source[std::size_t(c)]);
      }
    }

    template <class T>
    typename SerialChain<T>::ConstantRotation cast() const {
      return {matrix.template cast<T>(), typename SerialChain<T>::ConstantRotation::Kind(int(kind)), source, sign};
    }
  };

  struct Joint {
    JointType type;
    ConstantRotation rotation;  // parent_R_joint
    Vector3 translation;        // parent_p_joint
    Vector3 axis;               // unit, joint frame
    int axis_index;             // 0, 1, 2 when axis = +-unit vector of that coordinate (fast path), else -1
    int axis_sign;              // +1 or -1 on the fast path
  };

  // Where a named link of the path sits: frame index (-1 = fixed to the base) and frame_from_link.
  struct LinkAnchor {
    std::string name;
    Index frame;
    Matrix3 rotation;
    Vector3 translation;
  };

  SerialChain() = default;

  static Pose makePose(const Matrix3& rotation, const Vector3& translation) {
    Pose pose = Pose::Identity();
    pose.linear() = rotation;
    pose.translation() = translation;
    return pose;
  }

  const Joint& joint(Index i, const char* who) const {
    if (i < 0 || i >= dof())
      throw InvalidArgument(formatMessage("SerialChain::", who, ": joint ", i, " is not in [0, ", dof(), ")"));
    return joints_[static_cast<std::size_t>(i)];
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
    const Joint& j = joints_[static_cast<std::size_t>(i)];
    const Matrix3& rotation = data.frame_rotation[static_cast<std::size_t>(i)];
    if (j.axis_index < 0) return rotation * j.axis;
    return j.axis_sign > 0 ? Vector3(rotation.col(j.axis_index)) : Vector3(-rotation.col(j.axis_index));
  }

  // d p / d q_i for a point p moved by joint i (base frame), valid after forwardKinematics.
  Vector3 pointVelocityColumn(const Data& data, Index i, const Vector3& point) const {
    const Vector3 z = worldAxis(data, i);
    if (joints_[static_cast<std::size_t>(i)].type == JointType::kPrismatic) return z;
    return z.cross(point - data.frame_position.col(i));
  }

  Vector3 controlPoint(const Data& data, Index m) const {
    const auto frame = static_cast<std::size_t>(point_frame_[static_cast<std::size_t>(m)]);
    return data.frame_position.col(Index(frame)) + data.frame_rotation[frame] * point_offset_.col(m);
  }

  void setControlPoints(std::vector<Index> frames, Matrix3X offsets, const Eigen::Ref<const Eigen::VectorXd>& weights,
                        const char* who);
  static SerialChain<double> buildFromJoints(std::string base_link, const std::vector<JointSpec>& specs);
  void setDefaultControlPoints();

  std::string base_link_;
  std::vector<Joint> joints_;
  ConstantRotation tip_rotation_{Matrix3::Identity(), ConstantRotation::Kind::kIdentity};
  Vector3 tip_translation_ = Vector3::Zero();
  VectorX lower_, upper_, velocity_;
  std::vector<std::string> joint_names_;
  std::vector<std::string> link_names_;
  std::vector<LinkAnchor> anchors_;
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
    const Joint& j = joints_[static_cast<std::size_t>(i)];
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
  data.frame_position.col(dof()) = position + rotation * tip_translation_;
  tip_rotation_.applyTo(rotation);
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
    if (joints_[static_cast<std::size_t>(i)].type == JointType::kPrismatic)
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
  SerialChain<T> out;
  out.base_link_ = base_link_;
  out.joints_.reserve(joints_.size());
  for (const Joint& j : joints_)
    out.joints_.push_back({j.type, j.rotation.template cast<T>(), j.translation.template cast<T>(),
                           j.axis.template cast<T>(), j.axis_index, j.axis_sign});
  out.tip_rotation_ = tip_rotation_.template cast<T>();
  out.tip_translation_ = tip_translation_.template cast<T>();
  out.lower_ = lower_.template cast<T>();
  out.upper_ = upper_.template cast<T>();
  out.velocity_ = velocity_.template cast<T>();
  out.joint_names_ = joint_names_;
  out.link_names_ = link_names_;
  out.anchors_.reserve(anchors_.size());
  for (const LinkAnchor& a : anchors_)
    out.anchors_.push_back({a.name, a.frame, a.rotation.template cast<T>(), a.translation.template cast<T>()});
  out.point_frame_ = point_frame_;
  out.point_offset_ = point_offset_.template cast<T>();
  out.point_weight_ = point_weight_.template cast<T>();
  return out;
}

template <class Scalar>
SerialChain<Scalar> SerialChain<Scalar>::fromJoints(std::string base_link, const std::vector<JointSpec>& joints) {
  // Built in double always: the duplicate control point test needs double's resolution.
  SerialChain<double> chain = SerialChain<double>::buildFromJoints(std::move(base_link), joints);
  if constexpr (std::is_same_v<Scalar, double>)
    return chain;
  else
    return chain.template cast<Scalar>();
}

template <class Scalar>
SerialChain<double> SerialChain<Scalar>::buildFromJoints(std::string base_link, const std::vector<JointSpec>& specs) {
  constexpr double kInf = std::numeric_limits<double>::infinity();
  const auto fail = [](auto&&... args) {
    return InvalidArgument(formatMessage("SerialChain::fromJoints: ", std::forward<decltype(args)>(args)...));
  };
  if (base_link.empty()) throw fail("the base link has no name");

  SerialChain<double> chain;
  chain.base_link_ = base_link;
  std::vector<std::string> seen_links{base_link};
  std::vector<std::string> seen_joints;
  std::vector<double> lower, upper, velocity;
  // The fixed joints since the last movable one, composed; frame -1 is the base.
  Eigen::Isometry3d pending = Eigen::Isometry3d::Identity();
  Index frame = -1;
  chain.anchors_.push_back({base_link, -1, Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero()});

  for (const JointSpec& spec : specs) {
    if (spec.name.empty()) throw fail("a joint has no name (child link '", spec.child_link, "')");
    const std::string& who = spec.name;
    if (spec.child_link.empty()) throw fail("joint '", who, "': the child link has no name");
    for (const auto& name : seen_joints)
      if (name == spec.name) throw fail("joint '", who, "' appears twice");
    for (const auto& name : seen_links)
      if (name == spec.child_link) throw fail("joint '", who, "': link '", spec.child_link, "' appears twice");
    seen_joints.push_back(spec.name);
    seen_links.push_back(spec.child_link);

    const Eigen::Matrix3d r = spec.parent_from_joint.linear();
    if (!r.allFinite() || !spec.parent_from_joint.translation().allFinite())
      throw fail("joint '", who, "': parent_from_joint is not finite");
    if (!((r.transpose() * r - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() < 1e-9) || !(r.determinant() > 0.0))
      throw fail("joint '", who, "': parent_from_joint's rotation is not a rotation matrix");
    pending = pending * spec.parent_from_joint;

    if (spec.type == JointType::kFixed) {
      chain.anchors_.push_back({spec.child_link, frame, pending.linear(), pending.translation()});
      continue;
    }
    if (spec.type != JointType::kRevolute && spec.type != JointType::kContinuous && spec.type != JointType::kPrismatic)
      throw fail("joint '", who, "': unknown joint type ", static_cast<int>(spec.type));
    const double norm = spec.axis.norm();
    if (!std::isfinite(norm) || !(norm > 1e-12))
      throw fail("joint '", who, "': axis (", spec.axis.transpose(), ") is zero or not finite");
    double lo = spec.lower, hi = spec.upper;
    if (spec.type == JointType::kContinuous) {
      lo = -kInf, hi = kInf;
    } else if (std::isnan(lo) || std::isnan(hi) || !(lo < hi)) {
      throw fail("joint '", who, "': limits [", lo, ", ", hi, "] are not an interval lower < upper");
    }
    if (!(spec.velocity > 0.0)) throw fail("joint '", who, "': velocity limit ", spec.velocity, " is not > 0");

    typename SerialChain<double>::Joint j{spec.type,
                                          SerialChain<double>::ConstantRotation::classify(pending.linear()),
                                          pending.translation(),
                                          spec.axis / norm,
                                          -1,
                                          1};
    for (int k = 0; k < 3; ++k)
      if (j.axis[(k + 1) % 3] == 0.0 && j.axis[(k + 2) % 3] == 0.0) {
        j.axis_index = k;
        j.axis_sign = j.axis[k] > 0.0 ? 1 : -1;
        j.axis = Eigen::Vector3d::Unit(k) * j.axis_sign;
      }
    chain.joints_.push_back(j);
    chain.joint_names_.push_back(spec.name);
    chain.link_names_.push_back(spec.child_link);
    lower.push_back(lo), upper.push_back(hi), velocity.push_back(spec.velocity);
    ++frame;
    chain.anchors_.push_back({spec.child_link, frame, Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero()});
    pending = Eigen::Isometry3d::Identity();
  }
  if (chain.joints_.empty()) throw fail("the chain from '", base_link, "' has no movable joint");

  chain.tip_rotation_ = SerialChain<double>::ConstantRotation::classify(pending.linear());
  chain.tip_translation_ = pending.translation();
  chain.link_names_.push_back(specs.back().child_link);
  chain.anchors_.back() = {specs.back().child_link, frame + 1, Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero()};
  chain.lower_ = Eigen::Map<const Eigen::VectorXd>(lower.data(), Index(lower.size()));
  chain.upper_ = Eigen::Map<const Eigen::VectorXd>(upper.data(), Index(upper.size()));
  chain.velocity_ = Eigen::Map<const Eigen::VectorXd>(velocity.data(), Index(velocity.size()));
  chain.setDefaultControlPoints();
  return chain;
}

// Instantiated only for double (buildFromJoints).
template <class Scalar>
void SerialChain<Scalar>::setDefaultControlPoints() {
  // Two origins coincide for every q iff they coincide at a few random q (a coincidence at random
  // configurations that is not an identity has probability zero); 1e-9 m is far above rounding.
  constexpr int kSamples = 8;
  constexpr double kCoincident = 1e-9;
  Rng rng(0x5e71a1c4a1full);
  Data data = makeData();
  std::vector<Matrix3X> origins;
  for (int s = 0; s < kSamples; ++s) {
    VectorX q(dof());
    for (Index i = 0; i < dof(); ++i) {
      const bool bounded = std::isfinite(lower_[i]) && std::isfinite(upper_[i]);
      const double span = jointType(i) == JointType::kPrismatic ? 1.0 : std::numbers::pi;
      q[i] = bounded ? rng.uniform(lower_[i], upper_[i]) : rng.uniform(-span, span);
    }
    forwardKinematics(data, q);
    origins.push_back(data.frame_position);
  }
  // An origin that never moves (the FR3's link1 lies on joint 1's axis) only adds a constant to
  // the FK kernel and zeros to the median heuristic; it is kept only if no origin moves at all.
  const auto select = [&](bool skip_fixed) {
    std::vector<Index> frames;
    for (Index f = 0; f < numFrames(); ++f) {
      double travel = 0.0;
      for (const auto& o : origins) travel = std::max(travel, (o.col(f) - origins.front().col(f)).norm());
      if (skip_fixed && travel < kCoincident) continue;
      bool duplicate = false;
      for (const Index kept : frames) {
        double distance = 0.0;
        for (const auto& o : origins) distance = std::max(distance, (o.col(f) - o.col(kept)).norm());
        duplicate = duplicate || distance < kCoincident;
      }
      if (!duplicate) frames.push_back(f);
    }
    return frames;
  };
  std::vector<Index> frames = select(true);
  if (frames.empty()) frames = select(false);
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
  if (points.empty()) throw InvalidArgument("SerialChain::withControlPoints: no control points given");
  std::vector<Index> frames;
  Matrix3X offsets(3, static_cast<Index>(points.size()));
  Eigen::VectorXd weights(static_cast<Index>(points.size()));
  for (std::size_t m = 0; m < points.size(); ++m) {
    const ControlPoint& p = points[m];
    if (!p.offset.allFinite())
      throw InvalidArgument(formatMessage("SerialChain::withControlPoints: point ", m, ": offset (",
                                          p.offset.transpose(), ") is not finite"));
    const Vector3 offset = p.offset.template cast<Scalar>();
    if (const Index* index = std::get_if<Index>(&p.link)) {
      if (*index < 0 || *index > dof())
        throw InvalidArgument(formatMessage("SerialChain::withControlPoints: point ", m, ": frame ", *index,
                                            " is not in [0, ", dof(), "]"));
      frames.push_back(*index);
      offsets.col(Index(m)) = offset;
    } else {
      const std::string& name = std::get<std::string>(p.link);
      const LinkAnchor* anchor = nullptr;
      for (const LinkAnchor& a : anchors_)
        if (a.name == name) {
          anchor = &a;
          break;
        }
      if (anchor == nullptr) {
        std::string known;
        for (const LinkAnchor& a : anchors_) known += (known.empty() ? "" : ", ") + a.name;
        throw InvalidArgument(formatMessage("SerialChain::withControlPoints: point ", m, ": link '", name,
                                            "' is not on the chain (links: ", known, ")"));
      }
      if (anchor->frame < 0)
        throw InvalidArgument(formatMessage("SerialChain::withControlPoints: point ", m, ": link '", name,
                                            "' is fixed to the base, its points never move"));
      frames.push_back(anchor->frame);
      offsets.col(Index(m)) = anchor->translation + anchor->rotation * offset;
    }
    weights[Index(m)] = p.weight;
  }
  SerialChain out = *this;
  out.setControlPoints(std::move(frames), std::move(offsets), weights, "withControlPoints");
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
