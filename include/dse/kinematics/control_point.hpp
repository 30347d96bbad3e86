#pragma once
// A control point: a point fixed on one link of a chain, whose base-frame position MMD-FK compares
// between trajectories (paper Eq. 6). Weights let a user stress some links, e.g. the end-effector.

#include <string>
#include <variant>

#include <Eigen/Core>

#include "dse/batch.hpp"

namespace dse {

struct ControlPoint {
  // The link the point is fixed on: a link name on the chain's path (a movable link, a link fixed
  // to one, or the tip), or a frame index in [0, dof] (frame i = child link of joint i, frame dof =
  // the tip; see SerialChain::linkNames()).
  std::variant<std::string, Index> link;
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();  // in that link's frame, metres
  double weight = 1.0;                               // >= 0; a chain's weights are normalised to sum to one
};

}  // namespace dse
