#pragma once
// A WeightObjective as a ceres::FirstOrderFunction: the MMD-FK cost Ceres minimises.
//
// The gradient is the objective's exact one (reverse mode through the sampler) when it has one,
// otherwise central differences with step `difference_step` per weight (Ceres 2.1's
// NumericDiffFirstOrderFunction is fixed-size only, so dse differentiates itself). Ceres turns the
// ambient gradient into a tangent one through the SimplexManifold.
//
// No exception crosses Ceres: Evaluate catches it, returns false (Ceres then shortens its step or
// stops) and keeps the first one; rethrowIfFailed() rethrows it after Solve. Every evaluation is
// recorded (cost, and whether a gradient was taken) for the search's history.

#include <cmath>
#include <exception>
#include <utility>
#include <vector>

#include <ceres/first_order_function.h>

#include "dse/error.hpp"
#include "dse/search/weight_objective.hpp"

namespace dse {

enum class WeightGradient { kAuto, kExact, kCentralDifference };

template <WeightObjective O>
class WeightCost final : public ceres::FirstOrderFunction {
 public:
  // Throws InvalidArgument for kExact on an objective without an exact gradient or a step <= 0.
  WeightCost(O& objective, WeightGradient mode = WeightGradient::kAuto, double difference_step = 1e-4)
      : objective_(&objective), difference_step_(difference_step) {
    if (!(difference_step > 0.0))
      throw InvalidArgument(formatMessage("WeightCost: difference_step = ", difference_step, " is not > 0"));
    if (mode == WeightGradient::kExact && !objective.hasExactGradient())
      throw InvalidArgument("WeightCost: exact gradients requested, but the objective has none");
    exact_ = mode == WeightGradient::kExact || (mode == WeightGradient::kAuto && objective.hasExactGradient());
  }

  bool Evaluate(const double* parameters, double* cost, double* gradient) const override {
    try {
      w_ = Eigen::Map<const Eigen::VectorXd>(parameters, objective_->numWeights());
      if (gradient == nullptr) {
        *cost = objective_->value(w_);
      } else {
        *cost = exact_ ? objective_->valueAndGradient(w_, g_)
                       : centralDifferenceGradient(*objective_, w_, g_, difference_step_);
        Eigen::Map<Eigen::VectorXd>(gradient, objective_->numWeights()) = g_;
      }
      history_.push_back(*cost);
      return std::isfinite(*cost);
    } catch (...) {
      if (!error_) error_ = std::current_exception();
      return false;
    }
  }

  int NumParameters() const override { return static_cast<int>(objective_->numWeights()); }

  [[nodiscard]] bool usesExactGradient() const { return exact_; }
  // The cost of every evaluation, in order.
  [[nodiscard]] const std::vector<double>& history() const { return history_; }
  void rethrowIfFailed() const {
    if (error_) std::rethrow_exception(error_);
  }

 private:
  O* objective_;
  double difference_step_;
  bool exact_ = false;
  mutable Eigen::VectorXd w_, g_;
  mutable std::vector<double> history_;
  mutable std::exception_ptr error_;
};

}  // namespace dse
