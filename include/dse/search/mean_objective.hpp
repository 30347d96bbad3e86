#pragma once
// MeanObjective: the mean of several WeightObjectives over the same weights, itself a
// WeightObjective (dse/search/weight_objective.hpp).
//
// DSE's cross-fitted search uses it: each part composes the priors with a few-shot policy trained
// without some of the demos and scores the composition against those demos, so no part rewards a
// member for reproducing the very demos it was trained on (dse/pipeline/few_shot_experiment.hpp).
//
// Thread-safety: as its parts (evaluation mutates them).

#include <utility>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/search/weight_objective.hpp"

namespace dse {

template <WeightObjective O>
class MeanObjective {
 public:
  // InvalidArgument for no parts, DimensionMismatch if they differ in their number of weights.
  explicit MeanObjective(std::vector<O> parts) : parts_(std::move(parts)) {
    if (parts_.empty()) throw InvalidArgument("MeanObjective: no parts");
    for (std::size_t i = 0; i < parts_.size(); ++i)
      if (parts_[i].numWeights() != parts_.front().numWeights())
        throw DimensionMismatch(formatMessage("MeanObjective: part ", i, " has ", parts_[i].numWeights(),
                                              " weights, part 0 has ", parts_.front().numWeights()));
  }

  [[nodiscard]] Index numWeights() const { return parts_.front().numWeights(); }
  [[nodiscard]] bool hasExactGradient() const {
    for (const O& p : parts_)
      if (!p.hasExactGradient()) return false;
    return true;
  }
  // Evaluations of the mean (each evaluates every part once).
  [[nodiscard]] long numEvaluations() const { return parts_.front().numEvaluations(); }
  [[nodiscard]] const std::vector<O>& parts() const { return parts_; }
  [[nodiscard]] std::vector<O>& parts() { return parts_; }

  double value(const Eigen::VectorXd& w) {
    double sum = 0.0;
    for (O& p : parts_) sum += p.value(w);
    return sum / static_cast<double>(parts_.size());
  }
  double valueAndGradient(const Eigen::VectorXd& w, Eigen::VectorXd& gradient) {
    return combine(gradient, [&](O& p, Eigen::VectorXd& g) { return p.valueAndGradient(w, g); });
  }
  double centralDifferenceGradient(const Eigen::VectorXd& w, Eigen::VectorXd& gradient, double h = 1e-4) {
    return combine(gradient, [&](O& p, Eigen::VectorXd& g) { return p.centralDifferenceGradient(w, g, h); });
  }

 private:
  template <class F>
  double combine(Eigen::VectorXd& gradient, F&& part_gradient) {
    gradient.setZero(numWeights());
    double sum = 0.0;
    for (O& p : parts_) {
      sum += part_gradient(p, part_gradient_);
      gradient += part_gradient_;
    }
    const auto n = static_cast<double>(parts_.size());
    gradient /= n;
    return sum / n;
  }

  std::vector<O> parts_;
  Eigen::VectorXd part_gradient_;
};

}  // namespace dse
