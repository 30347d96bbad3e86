#pragma once
// Sample chains and configurations shared by the kinematics tests.

#include <algorithm>
#include <cmath>
#include <numbers>
#include <string>
#include <utility>

#include <Eigen/Core>

#include "dse/kinematics/serial_chain.hpp"
#include "dse/rng.hpp"
#include "dse/urdf/urdf_chain.hpp"

namespace dse::testing {

// max |m(r, c)| by a plain loop: Eigen's vectorised reductions over dynamic sizes trip GCC 12's false
// -Wmaybe-uninitialized in the AVX-512 intrinsics (_mm512_undefined_pd).
template <class Derived>
double maxAbs(const Eigen::MatrixBase<Derived>& m) {
  double worst = 0.0;
  for (Index c = 0; c < m.cols(); ++c)
    for (Index r = 0; r < m.rows(); ++r) worst = std::max(worst, std::abs(static_cast<double>(m(r, c))));
  return worst;
}

// Uniform within the limits; [-pi, pi] (revolute) or [-1, 1] m (prismatic) where unbounded.
template <class Scalar>
Eigen::VectorXd randomConfiguration(const SerialChain<Scalar>& chain, Rng& rng) {
  Eigen::VectorXd q(chain.dof());
  for (Index i = 0; i < chain.dof(); ++i) {
    const double lo = static_cast<double>(chain.lowerLimits()[i]);
    const double hi = static_cast<double>(chain.upperLimits()[i]);
    const double span = chain.jointType(i) == JointType::kPrismatic ? 1.0 : std::numbers::pi;
    q[i] = std::isfinite(lo) && std::isfinite(hi) ? rng.uniform(lo, hi) : rng.uniform(-span, span);
  }
  return q;
}

// An arm exercising every code path: a fixed mount before the first joint, coordinate and general
// axes of both signs, prismatic and continuous joints, a fixed joint between movable ones, a fixed
// tool at the tip, and a side branch off the path (so the tip must be named: "tool").
inline constexpr const char* kMixedArmUrdf = R"(<?xml version="1.0"?>
<robot name="mixed_arm">
  <link name="base"/> <link name="mount_link"/> <link name="l1"/> <link name="l2"/> <link name="l3"/>
  <link name="l3b"/> <link name="l4"/> <link name="l5"/> <link name="l6"/> <link name="tool"/>
  <link name="side_link"/>
  <joint name="mount" type="fixed">
    <parent link="base"/> <child link="mount_link"/> <origin xyz="0.1 0 0.05" rpy="0 0 0.3"/>
  </joint>
  <joint name="j1" type="revolute">
    <parent link="mount_link"/> <child link="l1"/> <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 0 1"/> <limit lower="-2.5" upper="2.5" effort="10" velocity="2"/>
  </joint>
  <joint name="side" type="fixed">
    <parent link="l1"/> <child link="side_link"/> <origin xyz="0 0.3 0" rpy="0 0 0"/>
  </joint>
  <joint name="j2" type="prismatic">
    <parent link="l1"/> <child link="l2"/> <origin xyz="0.05 0.01 0.1" rpy="0.1 0.2 0.3"/>
    <axis xyz="1 0 0"/> <limit lower="-0.2" upper="0.3" effort="10" velocity="0.5"/>
  </joint>
  <joint name="j3" type="continuous">
    <parent link="l2"/> <child link="l3"/> <origin xyz="0 0.1 0.3" rpy="-0.4 0.5 1.2"/>
    <axis xyz="0.3 -0.5 0.8"/>
  </joint>
  <joint name="j3_offset" type="fixed">
    <parent link="l3"/> <child link="l3b"/> <origin xyz="0.02 0 0.15" rpy="0 0.7 0"/>
  </joint>
  <joint name="j4" type="revolute">
    <parent link="l3b"/> <child link="l4"/> <origin xyz="0.2 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 -1 0"/> <limit lower="-1.5" upper="2.0" effort="10" velocity="3"/>
  </joint>
  <joint name="j5" type="prismatic">
    <parent link="l4"/> <child link="l5"/> <origin xyz="0 0.1 0.05" rpy="0 -0.3 0"/>
    <axis xyz="0.6 0.8 0"/> <limit lower="0" upper="0.25" effort="10" velocity="0.4"/>
  </joint>
  <joint name="j6" type="revolute">
    <parent link="l5"/> <child link="l6"/> <origin xyz="0.1 0 0" rpy="0 0 -0.8"/>
    <axis xyz="-2 0 0"/> <limit lower="-3" upper="3" effort="10" velocity="4"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="l6"/> <child link="tool"/> <origin xyz="0 0 0.1" rpy="0.2 -0.3 0.4"/>
  </joint>
</robot>
)";

inline UrdfChainOptions urdfOptions(std::string base_link, std::string tip_link, bool require_limits = true) {
  UrdfChainOptions options;
  options.base_link = std::move(base_link);
  options.tip_link = std::move(tip_link);
  options.require_limits = require_limits;
  return options;
}

// kMixedArmUrdf from base to tool.
inline SerialChain<double> mixedArm() { return parseUrdfChain(kMixedArmUrdf, urdfOptions("", "tool")); }

}  // namespace dse::testing
