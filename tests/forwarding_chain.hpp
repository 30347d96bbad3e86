#pragma once
// Chains of a user's own types, for the tests that the algorithms taking a chain concept do not
// depend on SerialChain: each forwards to a SerialChain<double> through the concept's members alone
// (no joint names, no frames), so any difference in results would come from code that reaches past
// the concept.

#include <utility>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "dse/kinematics/kinematic_chain.hpp"
#include "dse/kinematics/serial_chain.hpp"

namespace dse::testing {

// Exactly the ManipulatorChain members.
class ForwardingChain {
 public:
  using Scalar = double;
  using Data = SerialChain<double>::Data;
  using VectorX = Eigen::VectorXd;
  using Pose = Eigen::Isometry3d;

  explicit ForwardingChain(SerialChain<double> chain) : chain_(std::move(chain)) {}

  [[nodiscard]] Index dof() const { return chain_.dof(); }
  [[nodiscard]] Index numControlPoints() const { return chain_.numControlPoints(); }
  [[nodiscard]] const auto& controlPointWeights() const { return chain_.controlPointWeights(); }
  [[nodiscard]] const auto& lowerLimits() const { return chain_.lowerLimits(); }
  [[nodiscard]] const auto& upperLimits() const { return chain_.upperLimits(); }
  [[nodiscard]] Data makeData() const { return chain_.makeData(); }
  void controlPointPositions(Data& data, const Eigen::Ref<const VectorX>& q,
                             Eigen::Ref<Eigen::Matrix3Xd> points) const {
    chain_.controlPointPositions(data, q, points);
  }
  [[nodiscard]] Pose tipPose(Data& data, const Eigen::Ref<const VectorX>& q) const { return chain_.tipPose(data, q); }
  Pose tipPoseAndJacobian(Data& data, const Eigen::Ref<const VectorX>& q, Eigen::Ref<Eigen::MatrixXd> J) const {
    return chain_.tipPoseAndJacobian(data, q, J);
  }

 protected:
  SerialChain<double> chain_;
};

// ForwardingChain with the control points' Jacobians: what the weight search and the few-shot
// pipeline need; and the batched control points (BatchedKinematicChain), so that computeFkFeatures
// takes the same path as for the SerialChain.
class DifferentiableForwardingChain : public ForwardingChain {
 public:
  using ForwardingChain::ForwardingChain;
  void controlPointJacobians(Data& data, const Eigen::Ref<const VectorX>& q, Eigen::Ref<Eigen::MatrixXd> J) const {
    chain_.controlPointJacobians(data, q, J);
  }
  using ForwardingChain::controlPointPositions;
  void controlPointPositions(const Eigen::Ref<const Batch<double>>& q, Eigen::Ref<Batch<double>> points) const {
    chain_.controlPointPositions(q, points);
  }
};

static_assert(ManipulatorChain<ForwardingChain>);
static_assert(!DifferentiableKinematicChain<ForwardingChain>);
static_assert(ManipulatorChain<DifferentiableForwardingChain>);
static_assert(DifferentiableKinematicChain<DifferentiableForwardingChain>);
static_assert(!BatchedKinematicChain<ForwardingChain>);
static_assert(BatchedKinematicChain<DifferentiableForwardingChain>);

}  // namespace dse::testing
