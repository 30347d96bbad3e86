#pragma once
// The first P waypoints of a policy's trajectories as linear equations on its model-space sample.
//
// A policy samples s (K * dof standardised basis coefficients, coefficient-major) and its
// trajectory is q = denormalise(decode(s)) (dse/data/temporal_basis.hpp, normalizer.hpp), affine in
// s. Waypoint h, joint j:
//
//   q(h, j) = a_j (sum_k Phi(h, k) (scale_kj s_kj + shift_kj)) + b_j      (a, b: the joints' scale and shift)
//
// so "the plan starts on these P waypoints" is C s = d with, rows waypoint-major (h * dof + j),
//
//   C(h dof + j, k dof + j) = Phi(h, k) scale_kj,    d(h dof + j) = (q(h, j) - b_j) / a_j - sum_k Phi(h, k) shift_kj.
//
// A replanning policy hands C to a LinearConstraint and sets d from the waypoints it has committed
// to (dse/diffusion/linear_constraint.hpp). Immutable; targets() allocates nothing.

#include <cmath>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/data/normalizer.hpp"
#include "dse/data/temporal_basis.hpp"
#include "dse/error.hpp"

namespace dse {

class PrefixEquations {
 public:
  // InvalidArgument for an empty basis or waypoints outside [1, horizon] (as exact equations, at
  // most K are independent: LinearConstraint checks); DimensionMismatch unless the normaliser is per
  // joint and a standardised basis is for that many joints.
  PrefixEquations(const TemporalBasis& basis, const Normalizer& joints, Index waypoints) {
    constexpr const char* kWho = "PrefixEquations";
    if (basis.empty()) throw InvalidArgument(formatMessage(kWho, ": the basis is empty"));
    const Index K = basis.numCoefficients(), dof = joints.dim();
    if (waypoints < 1 || waypoints > basis.horizon())
      throw InvalidArgument(formatMessage(kWho, ": ", waypoints, " waypoints of a horizon of ", basis.horizon()));
    if (dof < 1 || (basis.isStandardized() && basis.standardization().dim() != K * dof))
      throw DimensionMismatch(formatMessage(kWho, ": a normaliser of ", dof, " joints and a basis standardised on ",
                                            basis.standardization().dim(), " coefficients (", K, " per joint)"));
    const Eigen::MatrixXd& phi = basis.synthesis();
    const Index M = waypoints * dof;
    matrix_ = Eigen::MatrixXd::Zero(M, K * dof);
    offset_ = Eigen::VectorXd::Zero(M);
    for (Index h = 0; h < waypoints; ++h)
      for (Index j = 0; j < dof; ++j)
        for (Index k = 0; k < K; ++k) {
          const Index c = k * dof + j;
          const double scale = basis.isStandardized() ? basis.standardization().scale()[c] : 1.0;
          const double shift = basis.isStandardized() ? basis.standardization().shift()[c] : 0.0;
          matrix_(h * dof + j, c) = phi(h, k) * scale;
          offset_[h * dof + j] += phi(h, k) * shift;
        }
    joint_shift_ = joints.shift();
    joint_scale_ = joints.scale();
  }

  [[nodiscard]] Index waypoints() const { return matrix_.rows() / dof(); }
  [[nodiscard]] Index dof() const { return joint_shift_.size(); }
  // C, (P * dof) x (K * dof).
  [[nodiscard]] const Eigen::MatrixXd& matrix() const { return matrix_; }

  // A LinearConstraint's softness for these equations: the waypoints listed in `exact` exact (0),
  // the others tolerance^2, the tolerance in normalised joint units (the targets' units).
  // InvalidArgument for a listed waypoint outside [0, waypoints()) or a tolerance not finite and >= 0.
  [[nodiscard]] Eigen::VectorXd softness(double tolerance, const std::vector<Index>& exact) const {
    if (!(std::isfinite(tolerance) && tolerance >= 0.0))
      throw InvalidArgument(formatMessage("PrefixEquations::softness: tolerance ", tolerance, " (need >= 0)"));
    Eigen::VectorXd s = Eigen::VectorXd::Constant(matrix_.rows(), tolerance * tolerance);
    for (const Index h : exact) {
      if (h < 0 || h >= waypoints())
        throw InvalidArgument(formatMessage("PrefixEquations::softness: exact waypoint ", h, " of ", waypoints()));
      s.segment(h * dof(), dof()).setZero();
    }
    return s;
  }

  // d for each row of `waypoints` (B x P * dof joint positions, waypoint-major) into `targets`
  // (B x P * dof). DimensionMismatch on sizes.
  template <class Scalar>
  void targets(ConstBatchRef<double> waypoints, BatchRef<Scalar> targets) const {
    const Index M = matrix_.rows();
    if (waypoints.cols() != M || targets.cols() != M || targets.rows() != waypoints.rows())
      throw DimensionMismatch(formatMessage("PrefixEquations::targets: waypoints ", waypoints.rows(), " x ",
                                            waypoints.cols(), " and targets ", targets.rows(), " x ", targets.cols(),
                                            " for ", M, " equations"));
    const Index n = dof();
    for (Index b = 0; b < waypoints.rows(); ++b)
      for (Index i = 0; i < M; ++i)
        targets(b, i) = static_cast<Scalar>((waypoints(b, i) - joint_shift_[i % n]) / joint_scale_[i % n] - offset_[i]);
  }

 private:
  Eigen::MatrixXd matrix_;
  Eigen::VectorXd offset_;  // sum_k Phi(h, k) shift_kj per equation
  Eigen::VectorXd joint_shift_, joint_scale_;
};

}  // namespace dse
