#pragma once
// The description of one joint of a serial chain, as the URDF parser and in-code robot models give
// it to SerialChain::fromJoints (dse/kinematics/serial_chain.hpp).
//
// A joint connects its parent link (the previous joint's child, or the chain's base link for the
// first joint) to `child_link`. Its frame sits at `parent_from_joint` in the parent link; the child
// link frame is the joint frame moved by the joint position q along or about `axis` (given in the
// joint frame, as URDF does):
//   revolute, continuous   parent_from_child = parent_from_joint * Rot(axis, q)
//   prismatic              parent_from_child = parent_from_joint * Trans(axis * q)
//   fixed                  parent_from_child = parent_from_joint
// Specs are plain double data; the chain converts them to its scalar once.

#include <cmath>
#include <limits>
#include <string>

#include <Eigen/Geometry>

namespace dse {

enum class JointType : int {
  kRevolute = 0,    // rotation about `axis`, q in [lower, upper] rad
  kContinuous = 1,  // rotation about `axis` without position limits (lower, upper are ignored)
  kPrismatic = 2,   // translation along `axis`, q in [lower, upper] m
  kFixed = 3,       // no motion: folded into the neighbouring joints' constant transforms
};

struct JointSpec {
  std::string name;
  JointType type = JointType::kRevolute;
  std::string child_link;
  Eigen::Isometry3d parent_from_joint = Eigen::Isometry3d::Identity();
  Eigen::Vector3d axis = Eigen::Vector3d::UnitZ();  // any non-zero length; normalised by the chain
  double lower = -std::numeric_limits<double>::infinity();
  double upper = std::numeric_limits<double>::infinity();
  double velocity = std::numeric_limits<double>::infinity();  // |qdot| limit, rad/s or m/s
};

// The pose of a URDF <origin xyz rpy>: translation xyz and rotation R = Rz(yaw) Ry(pitch) Rx(roll),
// i.e. roll about x, then pitch about the fixed y, then yaw about the fixed z.
inline Eigen::Isometry3d originFromXyzRpy(const Eigen::Vector3d& xyz, const Eigen::Vector3d& rpy) {
  Eigen::Isometry3d origin = Eigen::Isometry3d::Identity();
  origin.linear() =
      (Eigen::AngleAxisd(rpy.z(), Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(rpy.y(), Eigen::Vector3d::UnitY()) *
       Eigen::AngleAxisd(rpy.x(), Eigen::Vector3d::UnitX()))
          .toRotationMatrix();
  origin.translation() = xyz;
  return origin;
}

}  // namespace dse
