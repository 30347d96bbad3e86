#pragma once
// The Franka Research 3 arm: its kinematic chain built in code, its bundled URDF and its ready pose.
//
// Constants from Franka's published parameters (franka_description robots/fr3/kinematics.yaml and
// joint_limits.yaml, FCI "Robot and interface specifications"); data/robots/fr3.urdf holds the same
// numbers, and the tests check that both give the same chain frame by frame. Base frame fr3_link0,
// tip the flange fr3_link8, 0.107 m beyond joint 7 along its axis.

#include <array>
#include <cstdlib>
#include <filesystem>
#include <numbers>
#include <string>
#include <system_error>
#include <vector>

#include <Eigen/Core>

#include "dse/error.hpp"
#include "dse/kinematics/joint_spec.hpp"
#include "dse/kinematics/serial_chain.hpp"

namespace dse {

inline constexpr int kFr3Dof = 7;

namespace detail {

// The directories searched for dse's bundled data, in order: $DSE_DATA_DIR if set and non-empty,
// then the compiled-in DSE_DATA_DIR (the source tree's data/ or the installed package's).
inline std::vector<std::filesystem::path> dataDirectories() {
  std::vector<std::filesystem::path> dirs;
  if (const char* env = std::getenv("DSE_DATA_DIR"); env != nullptr && *env != '\0') dirs.emplace_back(env);
#ifdef DSE_DATA_DIR
  dirs.emplace_back(DSE_DATA_DIR);
#endif
  return dirs;
}

// The first dirs[k] / relative that is a regular file; IoError naming every path tried.
inline std::filesystem::path findDataFile(const std::filesystem::path& relative,
                                          const std::vector<std::filesystem::path>& dirs) {
  std::string tried;
  for (const auto& dir : dirs) {
    const std::filesystem::path candidate = dir / relative;
    std::error_code error;
    if (std::filesystem::is_regular_file(candidate, error)) return candidate;
    tried += (tried.empty() ? "" : ", ") + candidate.string();
  }
  if (tried.empty()) tried = "none: neither $DSE_DATA_DIR nor the compile definition DSE_DATA_DIR is set";
  throw IoError(formatMessage("dse data file '", relative.string(), "' not found; tried ", tried));
}

}  // namespace detail

// The bundled FR3 URDF, data/robots/fr3.urdf, searched as detail::dataDirectories() says. IoError
// naming the paths tried if it is in none of them.
inline std::filesystem::path fr3UrdfPath() {
  return detail::findDataFile("robots/fr3.urdf", detail::dataDirectories());
}

// The joints of the FR3 from fr3_link0 to the flange fr3_link8 (7 revolute joints about their z
// axes, then the fixed flange joint).
inline std::vector<JointSpec> fr3JointSpecs() {
  constexpr double kHalfPi = std::numbers::pi / 2;
  struct Row {
    double x, y, z, roll, lower, upper, velocity;
  };
  constexpr std::array<Row, kFr3Dof> kRows{{
      {0.0, 0.0, 0.333, 0.0, -2.7437, 2.7437, 2.62},
      {0.0, 0.0, 0.0, -kHalfPi, -1.7837, 1.7837, 2.62},
      {0.0, -0.316, 0.0, kHalfPi, -2.9007, 2.9007, 2.62},
      {0.0825, 0.0, 0.0, kHalfPi, -3.0421, -0.1518, 2.62},
      {-0.0825, 0.384, 0.0, -kHalfPi, -2.8065, 2.8065, 5.26},
      {0.0, 0.0, 0.0, kHalfPi, 0.5445, 4.5169, 4.18},
      {0.088, 0.0, 0.0, kHalfPi, -3.0159, 3.0159, 5.26},
  }};
  std::vector<JointSpec> joints;
  for (std::size_t i = 0; i < kRows.size(); ++i) {
    const Row& r = kRows[i];
    const std::string k = std::to_string(i + 1);
    joints.push_back({"fr3_joint" + k, JointType::kRevolute, "fr3_link" + k,
                      originFromXyzRpy({r.x, r.y, r.z}, {r.roll, 0.0, 0.0}), Eigen::Vector3d::UnitZ(), r.lower, r.upper,
                      r.velocity});
  }
  JointSpec flange;
  flange.name = "fr3_joint8";
  flange.type = JointType::kFixed;
  flange.child_link = "fr3_link8";
  flange.parent_from_joint = originFromXyzRpy({0.0, 0.0, 0.107}, Eigen::Vector3d::Zero());
  joints.push_back(flange);
  return joints;
}

// The FR3 chain, base fr3_link0, tip fr3_link8, default control points: the origins of fr3_link3,
// link4, link5, link7 and the flange (link2 and link6 coincide with link1 and link5, and link1's
// origin lies on joint 1's axis and never moves; dse/kinematics/serial_chain.hpp).
template <class Scalar = double>
SerialChain<Scalar> fr3Chain() {
  return SerialChain<Scalar>::fromJoints("fr3_link0", fr3JointSpecs());
}

// The ready pose [0, -pi/4, 0, -3pi/4, 0, pi/2, pi/4] (libfranka's and MoveIt's home).
// A dynamic vector, as every chain's configurations are: a fixed-size one converted to it at the
// call sites made GCC 12 warn of a 64-byte packet copy that Eigen never executes on 7 entries.
inline Eigen::VectorXd fr3ReadyPose() {
  constexpr double kPi = std::numbers::pi;
  Eigen::VectorXd q(kFr3Dof);
  q << 0.0, -kPi / 4, 0.0, -3 * kPi / 4, 0.0, kPi / 2, kPi / 4;
  return q;
}

}  // namespace dse
