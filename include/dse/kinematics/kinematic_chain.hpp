#pragma once
// The KinematicChain concept: a robot arm seen through the task-space positions of its control
// points, which is all MMD-FK needs (paper Eq. 6) and what the IK and the datasets build on.
//
// A KinematicChain C with scalar type C::Scalar (float, double or ceres::Jet) provides
//   c.dof()                 -> Index   number of joints n
//   c.numControlPoints()    -> Index   number of control points M
//   c.controlPointWeights() -> Eigen vector of M non-negative weights (the paper's 1/M each by
//                                      default; re-weight to stress the end-effector)
//   c.lowerLimits(), c.upperLimits() -> Eigen vectors of n joint limits
//   c.makeData()            -> C::Data scratch for one thread
//   c.controlPointPositions(data, q, points)
//        q: n-vector of joint positions; points: 3 x M, column m = position of control point m in
//        the base frame.
// The chain is immutable and shared; C::Data holds all per-call scratch, so several threads may
// evaluate one chain at once, each with its own Data (Pinocchio's Model/Data split).
//
// DifferentiableKinematicChain refines it with the control points' position Jacobians
//   c.controlPointJacobians(data, q, J)    J: 3M x n, rows 3m..3m+2 = d p_m / d q
// which the weight search needs to back-propagate MMD-FK into joint space.
//
// ManipulatorChain refines it with the tip (end effector), what the IK and the demonstration
// generator need (dse/kinematics/dls_ik.hpp, dse/motion/demonstration_generator.hpp):
//   c.tipPose(data, q)                  -> Eigen::Transform<Scalar, 3, Eigen::Isometry> base_from_tip
//   c.tipPoseAndJacobian(data, q, J)    -> the same pose, and J (6 x n) the tip's geometric
//                                          Jacobian: rows 0-2 the linear velocity of the tip
//                                          origin, rows 3-5 the angular velocity, base frame
// One call gives both because the IK needs both at every step and one forward pass computes them.
//
// BatchedKinematicChain refines it with the control points of many configurations in one call
//   c.controlPointPositions(q, points)   q: count x n (row-major, one configuration a row);
//                                        points: count x 3M, row c = [x_0 y_0 z_0 x_1 ...]
// which computeFkFeatures (dse/mmd/fk_features.hpp) uses when a chain has it; SerialChain's runs
// the configurations side by side in SIMD lanes (dse/kinematics/batched_control_points.hpp).
//
// BatchedDifferentiableKinematicChain refines both with the vector-Jacobian product of the batched
// control points
//   c.controlPointVjp(q, cotangent, grad) cotangent: count x 3M (the points' layout); grad: count x n,
//                                         row c = cotangent.row(c) d points / d q at q.row(c)
// which pullBackFkGradient (dse/mmd/fk_features.hpp) uses when a chain has it.

#include <concepts>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "dse/batch.hpp"

namespace dse {

template <class C>
concept KinematicChain = requires(const C& c, typename C::Data& data,
                                  const Eigen::Matrix<typename C::Scalar, Eigen::Dynamic, 1>& q,
                                  Eigen::Matrix<typename C::Scalar, 3, Eigen::Dynamic>& points) {
  typename C::Scalar;
  typename C::Data;
  { c.dof() } -> std::convertible_to<Index>;
  { c.numControlPoints() } -> std::convertible_to<Index>;
  {c.controlPointWeights()};
  {c.lowerLimits()};
  {c.upperLimits()};
  { c.makeData() } -> std::same_as<typename C::Data>;
  c.controlPointPositions(data, q, points);
};

template <class C>
concept DifferentiableKinematicChain = KinematicChain<C> &&
    requires(const C& c, typename C::Data& data, const Eigen::Matrix<typename C::Scalar, Eigen::Dynamic, 1>& q,
             Eigen::Matrix<typename C::Scalar, Eigen::Dynamic, Eigen::Dynamic>& J) {
  c.controlPointJacobians(data, q, J);
};

template <class C>
concept ManipulatorChain = KinematicChain<C> &&
    requires(const C& c, typename C::Data& data, const Eigen::Matrix<typename C::Scalar, Eigen::Dynamic, 1>& q,
             Eigen::Matrix<typename C::Scalar, 6, Eigen::Dynamic>& J) {
  { c.tipPose(data, q) } -> std::convertible_to<Eigen::Transform<typename C::Scalar, 3, Eigen::Isometry>>;
  { c.tipPoseAndJacobian(data, q, J) } -> std::convertible_to<Eigen::Transform<typename C::Scalar, 3, Eigen::Isometry>>;
};

template <class C>
concept BatchedKinematicChain = KinematicChain<C> &&
    requires(const C& c, const Batch<typename C::Scalar>& q, Batch<typename C::Scalar>& points) {
  c.controlPointPositions(q, points);
};

template <class C>
concept BatchedDifferentiableKinematicChain = BatchedKinematicChain<C> && DifferentiableKinematicChain<C> &&
    requires(const C& c, const Batch<typename C::Scalar>& q, const Batch<typename C::Scalar>& cotangent,
             Batch<typename C::Scalar>& grad) {
  c.controlPointVjp(q, cotangent, grad);
};

}  // namespace dse
