#pragma once
// ChainGeometry: the constants of a serial chain once its fixed joints are folded away, what
// SerialChain (dse/kinematics/serial_chain.hpp) evaluates and foldJointSpecs builds from the
// JointSpecs of a URDF or an in-code model (dse/kinematics/joint_spec.hpp).
//
// Movable joint i in [0, n) sits at (rotation, translation) from frame i - 1 (the base for i = 0)
// with every fixed joint since joint i - 1 composed in; the tip sits at (tip_rotation,
// tip_translation) from frame n - 1. Each named link of the path keeps an anchor: the frame it
// moves with (-1 for links fixed to the base) and its placement in that frame, for control points
// given by link name.

#include <cmath>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Geometry>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/kinematics/constant_rotation.hpp"
#include "dse/kinematics/joint_spec.hpp"

namespace dse {

template <class Scalar>
struct ChainJoint {
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;
  JointType type;
  ConstantRotation<Scalar> rotation;  // parent_R_joint
  Vector3 translation;                // parent_p_joint
  Vector3 axis;                       // unit, joint frame
  int axis_index;                     // 0, 1, 2 when axis = +-unit vector of that coordinate (fast path), else -1
  int axis_sign;                      // +1 or -1 on the fast path
};

// Where a named link of the path sits: frame index (-1 = fixed to the base) and frame_from_link.
template <class Scalar>
struct LinkAnchor {
  std::string name;
  Index frame;
  Eigen::Matrix<Scalar, 3, 3> rotation;
  Eigen::Matrix<Scalar, 3, 1> translation;
};

template <class Scalar>
struct ChainGeometry {
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;
  using VectorX = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;

  std::string base_link;
  std::vector<ChainJoint<Scalar>> joints;
  ConstantRotation<Scalar> tip_rotation{};
  Vector3 tip_translation = Vector3::Zero();
  VectorX lower, upper, velocity;        // n position limits (+-inf for continuous joints), |qdot| limits
  std::vector<std::string> joint_names;  // n
  std::vector<std::string> link_names;   // n + 1: frame i's link, the tip last
  std::vector<LinkAnchor<Scalar>> anchors;

  template <class T>
  [[nodiscard]] ChainGeometry<T> cast() const {
    ChainGeometry<T> out;
    out.base_link = base_link;
    out.joints.reserve(joints.size());
    for (const ChainJoint<Scalar>& j : joints)
      out.joints.push_back({j.type, j.rotation.template cast<T>(), j.translation.template cast<T>(),
                            j.axis.template cast<T>(), j.axis_index, j.axis_sign});
    out.tip_rotation = tip_rotation.template cast<T>();
    out.tip_translation = tip_translation.template cast<T>();
    out.lower = lower.template cast<T>();
    out.upper = upper.template cast<T>();
    out.velocity = velocity.template cast<T>();
    out.joint_names = joint_names;
    out.link_names = link_names;
    out.anchors.reserve(anchors.size());
    for (const LinkAnchor<Scalar>& a : anchors)
      out.anchors.push_back({a.name, a.frame, a.rotation.template cast<T>(), a.translation.template cast<T>()});
    return out;
  }
};

// The geometry of the chain whose joints are `specs`, in order from `base_link` to the tip (the
// last joint's child link); fixed joints may appear anywhere. Throws InvalidArgument naming the
// joint and field for: an empty base or link name, a repeated link or joint name, a non-finite or
// non-rigid parent_from_joint, a zero or non-finite axis, lower >= upper or NaN limits (revolute,
// prismatic), a velocity limit that is not > 0, no movable joint at all. Messages start with
// `who` (the public entry point, SerialChain::fromJoints).
inline ChainGeometry<double> foldJointSpecs(std::string base_link, const std::vector<JointSpec>& specs,
                                            const char* who = "SerialChain::fromJoints") {
  constexpr double kInf = std::numeric_limits<double>::infinity();
  const auto fail = [who](auto&&... args) {
    return InvalidArgument(formatMessage(who, ": ", std::forward<decltype(args)>(args)...));
  };
  if (base_link.empty()) throw fail("the base link has no name");

  ChainGeometry<double> g;
  g.base_link = base_link;
  std::vector<std::string> seen_links{base_link};
  std::vector<std::string> seen_joints;
  std::vector<double> lower, upper, velocity;
  // The fixed joints since the last movable one, composed; frame -1 is the base.
  Eigen::Isometry3d pending = Eigen::Isometry3d::Identity();
  Index frame = -1;
  g.anchors.push_back({base_link, -1, Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero()});

  for (const JointSpec& spec : specs) {
    if (spec.name.empty()) throw fail("a joint has no name (child link '", spec.child_link, "')");
    const std::string& joint = spec.name;
    if (spec.child_link.empty()) throw fail("joint '", joint, "': the child link has no name");
    for (const auto& name : seen_joints)
      if (name == spec.name) throw fail("joint '", joint, "' appears twice");
    for (const auto& name : seen_links)
      if (name == spec.child_link) throw fail("joint '", joint, "': link '", spec.child_link, "' appears twice");
    seen_joints.push_back(spec.name);
    seen_links.push_back(spec.child_link);

    const Eigen::Matrix3d r = spec.parent_from_joint.linear();
    if (!r.allFinite() || !spec.parent_from_joint.translation().allFinite())
      throw fail("joint '", joint, "': parent_from_joint is not finite");
    if (!((r.transpose() * r - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() < 1e-9) || !(r.determinant() > 0.0))
      throw fail("joint '", joint, "': parent_from_joint's rotation is not a rotation matrix");
    pending = pending * spec.parent_from_joint;

    if (spec.type == JointType::kFixed) {
      g.anchors.push_back({spec.child_link, frame, pending.linear(), pending.translation()});
      continue;
    }
    if (spec.type != JointType::kRevolute && spec.type != JointType::kContinuous && spec.type != JointType::kPrismatic)
      throw fail("joint '", joint, "': unknown joint type ", static_cast<int>(spec.type));
    const double norm = spec.axis.norm();
    if (!std::isfinite(norm) || !(norm > 1e-12))
      throw fail("joint '", joint, "': axis (", spec.axis.transpose(), ") is zero or not finite");
    double lo = spec.lower, hi = spec.upper;
    if (spec.type == JointType::kContinuous) {
      lo = -kInf, hi = kInf;
    } else if (std::isnan(lo) || std::isnan(hi) || !(lo < hi)) {
      throw fail("joint '", joint, "': limits [", lo, ", ", hi, "] are not an interval lower < upper");
    }
    if (!(spec.velocity > 0.0)) throw fail("joint '", joint, "': velocity limit ", spec.velocity, " is not > 0");

    ChainJoint<double> j{
        spec.type, ConstantRotation<double>::classify(pending.linear()), pending.translation(), spec.axis / norm, -1,
        1};
    for (int k = 0; k < 3; ++k)
      if (j.axis[(k + 1) % 3] == 0.0 && j.axis[(k + 2) % 3] == 0.0) {
        j.axis_index = k;
        j.axis_sign = j.axis[k] > 0.0 ? 1 : -1;
        j.axis = Eigen::Vector3d::Unit(k) * j.axis_sign;
      }
    g.joints.push_back(j);
    g.joint_names.push_back(spec.name);
    g.link_names.push_back(spec.child_link);
    lower.push_back(lo), upper.push_back(hi), velocity.push_back(spec.velocity);
    ++frame;
    g.anchors.push_back({spec.child_link, frame, Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero()});
    pending = Eigen::Isometry3d::Identity();
  }
  if (g.joints.empty()) throw fail("the chain from '", base_link, "' has no movable joint");

  g.tip_rotation = ConstantRotation<double>::classify(pending.linear());
  g.tip_translation = pending.translation();
  g.link_names.push_back(specs.back().child_link);
  g.anchors.back() = {specs.back().child_link, frame + 1, Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero()};
  g.lower = Eigen::Map<const Eigen::VectorXd>(lower.data(), Index(lower.size()));
  g.upper = Eigen::Map<const Eigen::VectorXd>(upper.data(), Index(upper.size()));
  g.velocity = Eigen::Map<const Eigen::VectorXd>(velocity.data(), Index(velocity.size()));
  return g;
}

}  // namespace dse
