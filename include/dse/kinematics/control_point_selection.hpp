#pragma once
// Choosing a chain's control points (dse/kinematics/control_point.hpp): the default set, and a
// user's points resolved against the links of the chain's path.
//
// The default is the distinct frame origins in chain order, tip included: an origin that coincides
// with an earlier one for every configuration (on the FR3 link2 with link1, link6 with link5) is
// dropped, so no point is counted twice, and so is an origin that never moves (on the FR3 link1, on
// joint 1's axis): the FR3 gets link3, link4, link5, link7 and the flange, the 5 points of the
// benchmarks' pinned workload. Both are judged on the origins at a few random configurations: a
// coincidence at random configurations that is not an identity has probability zero, and 1e-9 m
// is far above rounding.

#include <algorithm>
#include <string>
#include <variant>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/kinematics/chain_geometry.hpp"
#include "dse/kinematics/control_point.hpp"

namespace dse {

// The default control-point frames given each frame's origin (3 x frames, base frame) at a few
// random configurations; the moving distinct origins, or, if no origin moves, the distinct ones.
[[nodiscard]] inline std::vector<Index> distinctMovingFrames(const std::vector<Eigen::Matrix3Xd>& origins) {
  constexpr double kCoincident = 1e-9;
  const Index frames = origins.empty() ? 0 : origins.front().cols();
  const auto select = [&](bool skip_fixed) {
    std::vector<Index> kept;
    for (Index f = 0; f < frames; ++f) {
      double travel = 0.0;
      for (const auto& o : origins) travel = std::max(travel, (o.col(f) - origins.front().col(f)).norm());
      if (skip_fixed && travel < kCoincident) continue;
      bool duplicate = false;
      for (const Index k : kept) {
        double distance = 0.0;
        for (const auto& o : origins) distance = std::max(distance, (o.col(f) - o.col(k)).norm());
        duplicate = duplicate || distance < kCoincident;
      }
      if (!duplicate) kept.push_back(f);
    }
    return kept;
  };
  std::vector<Index> kept = select(true);
  return kept.empty() ? select(false) : kept;
}

// Control points resolved to frames: frame index in [0, dof], offset in that frame, raw weight.
template <class Scalar>
struct ResolvedControlPoints {
  std::vector<Index> frames;
  Eigen::Matrix<Scalar, 3, Eigen::Dynamic> offsets;
  Eigen::VectorXd weights;  // as given; the chain checks and normalises them
};

// `points` on a chain of `dof` joints whose named links are `anchors`. Throws InvalidArgument for an
// empty list, an unknown link or frame index, a link fixed to the base (its points never move) or
// a non-finite offset, naming the point (messages start with SerialChain::withControlPoints).
template <class Scalar>
[[nodiscard]] ResolvedControlPoints<Scalar> resolveControlPoints(const std::vector<LinkAnchor<Scalar>>& anchors,
                                                                 Index dof, const std::vector<ControlPoint>& points) {
  constexpr const char* kWho = "SerialChain::withControlPoints";
  if (points.empty()) throw InvalidArgument(formatMessage(kWho, ": no control points given"));
  const auto count = static_cast<Index>(points.size());
  ResolvedControlPoints<Scalar> out{{}, Eigen::Matrix<Scalar, 3, Eigen::Dynamic>(3, count), Eigen::VectorXd(count)};
  for (std::size_t m = 0; m < points.size(); ++m) {
    const ControlPoint& p = points[m];
    if (!p.offset.allFinite())
      throw InvalidArgument(formatMessage(kWho, ": point ", m, ": offset (", p.offset.transpose(), ") is not finite"));
    const Eigen::Matrix<Scalar, 3, 1> offset = p.offset.template cast<Scalar>();
    if (const Index* index = std::get_if<Index>(&p.link)) {
      if (*index < 0 || *index > dof)
        throw InvalidArgument(formatMessage(kWho, ": point ", m, ": frame ", *index, " is not in [0, ", dof, "]"));
      out.frames.push_back(*index);
      out.offsets.col(Index(m)) = offset;
    } else {
      const std::string& name = std::get<std::string>(p.link);
      const auto anchor = std::find_if(anchors.begin(), anchors.end(), [&](const auto& a) { return a.name == name; });
      if (anchor == anchors.end()) {
        std::string known;
        for (const LinkAnchor<Scalar>& a : anchors) known += (known.empty() ? "" : ", ") + a.name;
        throw InvalidArgument(
            formatMessage(kWho, ": point ", m, ": link '", name, "' is not on the chain (links: ", known, ")"));
      }
      if (anchor->frame < 0)
        throw InvalidArgument(
            formatMessage(kWho, ": point ", m, ": link '", name, "' is fixed to the base, its points never move"));
      out.frames.push_back(anchor->frame);
      out.offsets.col(Index(m)) = anchor->translation + anchor->rotation * offset;
    }
    out.weights[Index(m)] = p.weight;
  }
  return out;
}

}  // namespace dse
