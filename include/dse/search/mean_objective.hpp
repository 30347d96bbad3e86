#pragma once
// MeanObjective: the weighted mean sum_p c_p f_p(w) / sum_p c_p of several WeightObjectives over the
// same weights, itself a WeightObjective (dse/search/weight_objective.hpp).
//
// DSE's held-out search uses it: part k composes the priors with the few-shot member of fold k,
// trained without that fold's demonstrations, and scores the composition against those
// demonstrations only (dse/pipeline/few_shot_experiment.hpp); c_k is the number of demonstrations
// the fold holds out, so that every demonstration counts once.
//
// The parts are evaluated side by side on dse::currentThreadPool(), each on one thread (a part's own
// parallel loops then run inline), and summed in part order: the result does not depend on the
// number of threads.
//
// Thread-safety: as its parts (evaluation mutates them).

#include <cmath>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/search/weight_objective.hpp"
#include "dse/thread_pool.hpp"

namespace dse {

template <WeightObjective O>
class MeanObjective {
 public:
  // Equal weights when `weights` is empty. InvalidArgument for no parts, for weights that are not
  // one positive finite number per part; DimensionMismatch if the parts differ in their number of weights.
  explicit MeanObjective(std::vector<O> parts, std::vector<double> weights = {})
      : parts_(std::move(parts)), weights_(std::move(weights)) {
    if (parts_.empty()) throw InvalidArgument("MeanObjective: no parts");
    if (weights_.empty()) weights_.assign(parts_.size(), 1.0);
    if (weights_.size() != parts_.size())
      throw InvalidArgument(
          formatMessage("MeanObjective: ", weights_.size(), " part weights for ", parts_.size(), " parts"));
    double total = 0.0;
    for (std::size_t i = 0; i < parts_.size(); ++i) {
      if (parts_[i].numWeights() != parts_.front().numWeights())
        throw DimensionMismatch(formatMessage("MeanObjective: part ", i, " has ", parts_[i].numWeights(),
                                              " weights, part 0 has ", parts_.front().numWeights()));
      if (!(weights_[i] > 0.0) || !std::isfinite(weights_[i]))
        throw InvalidArgument(formatMessage("MeanObjective: part ", i, " has weight ", weights_[i]));
      total += weights_[i];
    }
    for (double& c : weights_) c /= total;
    values_.resize(parts_.size());
    gradients_.resize(parts_.size());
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
  // The normalised part weights c_p / sum c.
  [[nodiscard]] const std::vector<double>& partWeights() const { return weights_; }

  double value(const Eigen::VectorXd& w) {
    return combine(nullptr, [&](O& p, Eigen::VectorXd*) { return p.value(w); });
  }
  double valueAndGradient(const Eigen::VectorXd& w, Eigen::VectorXd& gradient) {
    return combine(&gradient, [&](O& p, Eigen::VectorXd* g) { return p.valueAndGradient(w, *g); });
  }

 private:
  template <class F>
  double combine(Eigen::VectorXd* gradient, F&& part) {
    currentThreadPool().parallelFor(static_cast<Index>(parts_.size()), [&](Index i, int) {
      const auto k = static_cast<std::size_t>(i);
      values_[k] = part(parts_[k], gradient ? &gradients_[k] : nullptr);
    });
    double sum = 0.0;
    if (gradient) gradient->setZero(numWeights());
    for (std::size_t k = 0; k < parts_.size(); ++k) {
      sum += weights_[k] * values_[k];
      if (gradient) *gradient += weights_[k] * gradients_[k];
    }
    return sum;
  }

  std::vector<O> parts_;
  std::vector<double> weights_;
  std::vector<double> values_;
  std::vector<Eigen::VectorXd> gradients_;
};

}  // namespace dse
