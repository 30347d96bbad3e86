#pragma once
// Linear equations a sample should satisfy, imposed during sampling (inpainting by projection):
//
//   C x = d_i   for row i,   C: M x D, one d_i per row
//
// At every step of the plan the sampler moves the denoised estimate x0_hat, after clipping, to
//
//   x0' = argmin |x0' - x0|^2 + sum_m (C x0' - d_i)_m^2 / s_m  =  x0 - C^T (C C^T + S)^-1 (C x0 - d_i)
//
// (S = diag(s), Euclidean in the model's space) and updates x with that x0. An equation of
// softness s_m = 0 is exact: the last step writes its x0 (coef_x0 = 1, no eps or noise term), so
// the sample satisfies it to rounding. A soft equation (s_m > 0, in squared units of d) pulls the
// sample towards it as far as the change it costs allows: where C has nearly dependent rows
// (neighbouring waypoints of a smooth basis), exact equations would buy the last few digits of d
// with large, rough changes of x, and softness caps them. Earlier steps let the model's noise
// prediction adapt the unconstrained part to the constrained one. A replanning policy starts each
// plan on the waypoints it has already committed to (dse/data/prefix_equations.hpp).
//
// The targets d are the caller's to set before each Sampler::sample call (targets(), B x M); the
// matrices are computed once, in double, and kept in the sampler's scalar. Projecting allocates
// nothing once its scratch has the chunk's rows.

#include <cmath>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/LU>

#include "dse/batch.hpp"
#include "dse/error.hpp"

namespace dse {

template <class Scalar>
class LinearConstraint {
 public:
  // InvalidArgument unless C has at least one row, finite entries and exact rows (softness 0) of
  // full row rank (no more of them than columns); softness empty (every equation exact) or one
  // finite s_m >= 0 per row of C; rows (the batch size B) >= 1. The targets start at zero.
  LinearConstraint(const Eigen::MatrixXd& C, Index rows, const Eigen::VectorXd& softness = {}) {
    constexpr const char* kWho = "LinearConstraint";
    if (C.rows() < 1 || C.cols() < 1)
      throw InvalidArgument(formatMessage(kWho, ": ", C.rows(), " equations on ", C.cols(), " unknowns"));
    if (!C.allFinite()) throw InvalidArgument(formatMessage(kWho, ": the matrix has a non-finite entry"));
    if (rows < 1) throw InvalidArgument(formatMessage(kWho, ": rows = ", rows, " < 1"));
    if (softness.size() != 0 && softness.size() != C.rows())
      throw InvalidArgument(formatMessage(kWho, ": ", softness.size(), " softnesses for ", C.rows(), " equations"));
    std::vector<Index> exact;
    for (Index m = 0; m < C.rows(); ++m) {
      const double s = softness.size() == 0 ? 0.0 : softness[m];
      if (!(std::isfinite(s) && s >= 0.0))
        throw InvalidArgument(formatMessage(kWho, ": softness[", m, "] = ", s, " (must be finite and >= 0)"));
      if (s == 0.0) exact.push_back(m);
    }
    const auto n_exact = static_cast<Index>(exact.size());
    if (n_exact > 0) {
      Eigen::MatrixXd exact_rows(n_exact, C.cols());
      for (Index e = 0; e < n_exact; ++e) exact_rows.row(e) = C.row(exact[static_cast<std::size_t>(e)]);
      const Eigen::FullPivLU<Eigen::MatrixXd> lu(exact_rows);
      if (lu.rank() < n_exact)
        throw InvalidArgument(
            formatMessage(kWho, ": the ", n_exact, " exact equations have rank ", lu.rank(), " (they are dependent)"));
    }
    Eigen::MatrixXd gram = C * C.transpose();
    if (softness.size() != 0) gram.diagonal() += softness;
    transpose_ = C.transpose().cast<Scalar>();
    gain_ = gram.ldlt().solve(C).template cast<Scalar>();
    targets_ = Batch<Scalar>::Zero(rows, C.rows());
  }

  [[nodiscard]] Index numEquations() const { return gain_.rows(); }
  [[nodiscard]] Index dim() const { return gain_.cols(); }
  [[nodiscard]] Index rows() const { return targets_.rows(); }

  // d, one row per sample (B x M).
  [[nodiscard]] BatchRef<Scalar> targets() { return targets_; }
  [[nodiscard]] ConstBatchRef<Scalar> targets() const { return targets_; }

  // Moves x (n x D, samples begin .. begin + n - 1 of the batch) as the header comment says;
  // `scratch` is grown to n * M entries, never shrunk (one buffer serves constraints of any size).
  // Throws DimensionMismatch on sizes.
  void project(Index begin, BatchRef<Scalar> x, Vector<Scalar>& scratch) const {
    if (x.cols() != dim() || begin < 0 || begin + x.rows() > rows())
      throw DimensionMismatch(formatMessage("LinearConstraint::project: rows ", begin, " .. ", begin + x.rows(), " x ",
                                            x.cols(), " of a constraint on ", rows(), " x ", dim()));
    const Index n = x.rows(), M = numEquations();
    if (scratch.size() < n * M) scratch.resize(n * M);
    Eigen::Map<Batch<Scalar>> r(scratch.data(), n, M);
    r.noalias() = x * transpose_;
    r -= targets_.middleRows(begin, n);
    x.noalias() -= r * gain_;
  }

 private:
  Batch<Scalar> transpose_;  // C^T, D x M
  Batch<Scalar> gain_;       // (C C^T + S)^-1 C, M x D
  Batch<Scalar> targets_;    // B x M
};

}  // namespace dse
