#pragma once
// What Composition and DynamicComposition share: the checks of their weights, members and member
// calls, and the weighted sum of the members' outputs.

#include <cmath>
#include <cstddef>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/diffusion/score_model_arguments.hpp"
#include "dse/error.hpp"
#include "dse/weights.hpp"

namespace dse {

namespace detail {

inline std::string describeWeights(const Eigen::VectorXd& w) {
  std::string out = "(";
  for (Index i = 0; i < w.size(); ++i) out += formatMessage(i == 0 ? "" : ", ", w[i]);
  return out + ")";
}

// Throws unless w has n entries (DimensionMismatch), each finite and >= 0, summing to 1 within
// kSimplexTolerance (InvalidArgument).
inline void checkSimplexWeights(const char* who, const Eigen::VectorXd& w, Index n) {
  if (w.size() != n)
    throw DimensionMismatch(
        formatMessage(who, ": ", w.size(), " weights ", describeWeights(w), " for ", n, " members"));
  const double sum = checkNonNegativeWeights(formatMessage(who, ": weights ", describeWeights(w)), "weight", w);
  if (!(std::abs(sum - 1.0) <= kSimplexTolerance))
    throw InvalidArgument(formatMessage(who, ": weights ", describeWeights(w), " sum to ", sum, ", not 1 (tolerance ",
                                        kSimplexTolerance, ")"));
}

// The common T of members that declare one (0 if none does); InvalidArgument if two disagree.
inline int commonTrainSteps(const char* who, const std::vector<int>& declared) {
  int common = 0;
  for (std::size_t i = 0; i < declared.size(); ++i) {
    if (declared[i] == 0) continue;
    if (common != 0 && declared[i] != common)
      throw InvalidArgument(formatMessage(who, ": member ", i, " was trained with T = ", declared[i],
                                          " steps, an earlier member with T = ", common));
    common = declared[i];
  }
  return common;
}

inline void checkMemberDims(const char* who, std::size_t i, Index action_dim, Index observation_dim, Index action_dim0,
                            Index observation_dim0) {
  if (action_dim != action_dim0 || observation_dim != observation_dim0)
    throw DimensionMismatch(formatMessage(who, ": member ", i, " has actionDim ", action_dim, ", observationDim ",
                                          observation_dim, "; member 0 has ", action_dim0, ", ", observation_dim0));
}

// out = sum_{i: w_i != 0} w_i f_i, where eval(i, dst) writes f_i into dst; buffer is scratch.
template <class Scalar, class Eval>
void weightedSum(const Eigen::VectorXd& w, BatchRef<Scalar> out, Batch<Scalar>& buffer, Eval&& eval) {
  if ((w.array() == 0.0).all()) {
    out.setZero();
    return;
  }
  bool first = true;
  for (Index i = 0; i < w.size(); ++i) {
    if (w[i] == 0.0) continue;
    if (first) {
      eval(i, out);
      if (w[i] != 1.0) out *= Scalar(w[i]);
      first = false;
    } else {
      buffer.resize(out.rows(), out.cols());
      eval(i, BatchRef<Scalar>(buffer));
      out += Scalar(w[i]) * buffer;
    }
  }
}

inline void checkMemberIndex(const char* who, Index i, Index n) {
  if (i < 0 || i >= n) throw InvalidArgument(formatMessage(who, ": member ", i, " is outside [0, ", n, ")"));
}

// The checks of a call of member i of composition c: the index (InvalidArgument outside
// [0, numMembers())), then the arguments as the member's own call checks them.
template <class C>
void checkMemberNoiseCall(const char* who, const C& c, Index i, ConstBatchRef<typename C::Scalar> a_t, int t,
                          ConstBatchRef<typename C::Scalar> obs, BatchRef<typename C::Scalar> eps) {
  checkMemberIndex(who, i, c.numMembers());
  checkNoiseCall(who, c.actionDim(), c.observationDim(), t, c.numTrainSteps(), a_t, obs, eps);
}
template <class C>
void checkMemberVjpCall(const char* who, const C& c, Index i, ConstBatchRef<typename C::Scalar> a_t, int t,
                        ConstBatchRef<typename C::Scalar> obs, ConstBatchRef<typename C::Scalar> cotangent,
                        BatchRef<typename C::Scalar> grad) {
  checkMemberIndex(who, i, c.numMembers());
  checkVjpCall(who, c.actionDim(), c.observationDim(), t, c.numTrainSteps(), a_t, obs, cotangent, grad);
}

// Throws DimensionMismatch unless w has n entries, InvalidArgument unless each is finite.
inline void checkFiniteWeights(const char* who, const Eigen::VectorXd& w, Index n) {
  if (w.size() != n)
    throw DimensionMismatch(
        formatMessage(who, ": ", w.size(), " weights ", describeWeights(w), " for ", n, " members"));
  if (!w.allFinite()) throw InvalidArgument(formatMessage(who, ": weights ", describeWeights(w), " are not finite"));
}

}  // namespace detail

}  // namespace dse
