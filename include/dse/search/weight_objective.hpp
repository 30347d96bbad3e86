#pragma once
// The WeightObjective concept: a scalar function of the composition weights that the weight
// search minimises over the simplex (dse/ceres/weight_search.hpp).
//
// A WeightObjective O provides
//   o.numWeights()                          -> Index    N+1
//   o.value(w)                              -> double   f(w), w: Eigen::VectorXd of N+1 entries
//   o.hasExactGradient()                    -> bool
//   o.valueAndGradient(w, g)                -> double   f(w) and g = df/dw (when exact)
//   o.centralDifferenceGradient(w, g, h)    -> double   f(w) and g by central differences
//   o.numEvaluations()                      -> long     evaluations of f so far
// Evaluation may mutate the objective's buffers (it is not const); errors are exceptions.
// ComposedMmdObjective (dse/search/composed_mmd_objective.hpp) is dse's.

#include <concepts>

#include <Eigen/Core>

#include "dse/batch.hpp"

namespace dse {

template <class O>
concept WeightObjective = requires(O& o, const O& co, const Eigen::VectorXd& w, Eigen::VectorXd& g, double h) {
  { co.numWeights() } -> std::convertible_to<Index>;
  { co.hasExactGradient() } -> std::convertible_to<bool>;
  { co.numEvaluations() } -> std::convertible_to<long>;
  { o.value(w) } -> std::convertible_to<double>;
  { o.valueAndGradient(w, g) } -> std::convertible_to<double>;
  { o.centralDifferenceGradient(w, g, h) } -> std::convertible_to<double>;
};

}  // namespace dse
