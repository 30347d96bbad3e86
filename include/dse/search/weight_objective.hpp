#pragma once
// The WeightObjective concept: a scalar function of the composition weights that the weight
// search minimises over the simplex (dse/ceres/weight_search.hpp).
//
// A WeightObjective O provides
//   o.numWeights()                          -> Index    N+1
//   o.value(w)                              -> double   f(w), w: Eigen::VectorXd of N+1 entries
//   o.hasExactGradient()                    -> bool
//   o.valueAndGradient(w, g)                -> double   f(w) and g = df/dw (when exact)
//   o.numEvaluations()                      -> long     evaluations of f so far
// Evaluation may mutate the objective's buffers (it is not const); errors are exceptions.
// Without an exact gradient the search takes centralDifferenceGradient(o, w, g, h) below, the one
// fallback for every objective. ComposedMmdObjective (dse/search/composed_mmd_objective.hpp) is dse's.

#include <cmath>
#include <concepts>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"

namespace dse {

template <class O>
concept WeightObjective = requires(O& o, const O& co, const Eigen::VectorXd& w, Eigen::VectorXd& g) {
  { co.numWeights() } -> std::convertible_to<Index>;
  { co.hasExactGradient() } -> std::convertible_to<bool>;
  { co.numEvaluations() } -> std::convertible_to<long>;
  { o.value(w) } -> std::convertible_to<double>;
  { o.valueAndGradient(w, g) } -> std::convertible_to<double>;
};

// f(w) and its central-difference gradient, step h per weight: 2(N+1) + 1 evaluations of o.value.
// InvalidArgument unless h is finite and > 0; o.value's errors pass through.
template <WeightObjective O>
double centralDifferenceGradient(O& o, const Eigen::VectorXd& w, Eigen::VectorXd& gradient, double h = 1e-4) {
  if (!(h > 0.0) || !std::isfinite(h))
    throw InvalidArgument(formatMessage("centralDifferenceGradient: h = ", h, " is not > 0"));
  const double f = o.value(w);
  const Index n = o.numWeights();
  gradient.resize(n);
  Eigen::VectorXd probe = w;
  for (Index i = 0; i < n; ++i) {
    probe[i] = w[i] + h;
    const double up = o.value(probe);
    probe[i] = w[i] - h;
    const double down = o.value(probe);
    probe[i] = w[i];
    gradient[i] = (up - down) / (2.0 * h);
  }
  return f;
}

}  // namespace dse
