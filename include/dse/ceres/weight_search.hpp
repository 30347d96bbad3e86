#pragma once
// DSE's compositional-weight search (paper Algorithm 1), on Ceres.
//
// Minimises a WeightObjective f(w) (for DSE: MMD-FK between composed samples and the
// demonstrations) over the simplex with ceres::GradientProblemSolver and the SimplexManifold,
// from several starts, and keeps the best:
//   start 0      the "prior" start: w_i proportional to 1 / max(f(e_i), floor), i.e. to the
//                inverse MMD-FK between each member's own samples and the demonstrations (the
//                paper initialises with the normalised MMD-FK of each prior's data), unless
//                explicit initial weights are given; floor = 1e-6 keeps a member that already
//                matches (MMD^2_u can be <= 0) finite and dominant
//   starts 1..   uniform on the simplex (Dirichlet(1), seeded)
// Each start runs L-BFGS (by default) and is restarted from its own result up to `restarts`
// times while that still lowers the cost: L-BFGS's curvature pairs go stale when weights land on
// a face of the simplex, and a restart recovers the KKT point (see SimplexManifold).
//
// The same function serves DSE (N base policies + the few-shot policy) and vanilla composition
// (the N base policies only): the objective's members decide.
//
// Errors: InvalidArgument for bad options or initial weights off the simplex; an exception from
// the objective is rethrown after the solve it interrupted.

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include <ceres/gradient_problem.h>
#include <ceres/gradient_problem_solver.h>

#include "dse/ceres/simplex_manifold.hpp"
#include "dse/ceres/weight_cost.hpp"
#include "dse/error.hpp"
#include "dse/rng.hpp"
#include "dse/search/weight_objective.hpp"

namespace dse {

struct WeightSearchProgress {
  int start = 0;      // which start
  int restart = 0;    // which restart of it
  int iteration = 0;  // Ceres' iteration within the solve
  double cost = 0.0;
  double gradient_norm = 0.0;
};

struct WeightSearchOptions {
  int starts = 4;                    // >= 1: the prior start plus starts - 1 random ones
  int restarts = 3;                  // >= 0
  int max_iterations = 50;           // per solve
  double function_tolerance = 1e-6;  // Ceres' relative cost change
  double gradient_tolerance = 1e-10;
  double parameter_tolerance = 1e-8;
  ceres::LineSearchDirectionType direction = ceres::LBFGS;
  WeightGradient gradient = WeightGradient::kAuto;
  double difference_step = 1e-4;  // for central differences
  std::uint64_t seed = 0;         // of the random starts
  // Replace the prior start: each a point of the simplex (N+1 entries).
  std::vector<Eigen::VectorXd> initial_weights;
  std::function<void(const WeightSearchProgress&)> progress;  // per iteration, when set
};

struct WeightSearchStart {
  Eigen::VectorXd initial;
  Eigen::VectorXd weights;
  double initial_cost = 0.0;
  double cost = 0.0;
  int iterations = 0;           // over all restarts
  long evaluations = 0;         // of f, including those of central differences
  std::vector<double> history;  // the cost of every evaluation Ceres asked for
  std::string termination;      // Ceres' message of the last solve
};

struct WeightSearchResult {
  Eigen::VectorXd weights;  // of the best start
  double cost = 0.0;
  std::size_t best_start = 0;
  std::vector<WeightSearchStart> starts;
  long evaluations = 0;  // of f over the whole search
  double seconds = 0.0;  // wall time
  bool exact_gradient = false;
};

namespace detail {

inline void checkWeightSearchOptions(const WeightSearchOptions& o) {
  const auto fail = [](const char* field, double value, const char* domain) {
    return InvalidArgument(
        formatMessage("searchWeights: WeightSearchOptions::", field, " = ", value, " is not ", domain));
  };
  if (o.starts < 1) throw fail("starts", o.starts, ">= 1");
  if (o.restarts < 0) throw fail("restarts", o.restarts, ">= 0");
  if (o.max_iterations < 1) throw fail("max_iterations", o.max_iterations, ">= 1");
  if (!(o.function_tolerance >= 0.0)) throw fail("function_tolerance", o.function_tolerance, ">= 0");
  if (!(o.gradient_tolerance >= 0.0)) throw fail("gradient_tolerance", o.gradient_tolerance, ">= 0");
  if (!(o.parameter_tolerance >= 0.0)) throw fail("parameter_tolerance", o.parameter_tolerance, ">= 0");
}

class ProgressCallback final : public ceres::IterationCallback {
 public:
  ProgressCallback(const std::function<void(const WeightSearchProgress&)>& report, int start, int restart)
      : report_(report), start_(start), restart_(restart) {}
  ceres::CallbackReturnType operator()(const ceres::IterationSummary& s) override {
    report_({start_, restart_, s.iteration, s.cost, s.gradient_norm});
    return ceres::SOLVER_CONTINUE;
  }

 private:
  const std::function<void(const WeightSearchProgress&)>& report_;
  int start_, restart_;
};

}  // namespace detail

// The starting points searchWeights uses, in order (see the header comment).
template <WeightObjective O>
std::vector<Eigen::VectorXd> weightSearchStarts(O& objective, const WeightSearchOptions& options) {
  detail::checkWeightSearchOptions(options);
  const Index n = objective.numWeights();
  const SimplexManifold simplex(static_cast<int>(n));
  std::vector<Eigen::VectorXd> starts;
  for (std::size_t s = 0; s < options.initial_weights.size(); ++s) {
    const Eigen::VectorXd& w = options.initial_weights[s];
    if (w.size() != n || !simplex.contains(w.data()))
      throw InvalidArgument(formatMessage("searchWeights: initial_weights[", s, "] = (", w.transpose(),
                                          ") is not a point of the ", n, "-weight simplex"));
    starts.push_back(w);
  }
  if (starts.empty()) {
    Eigen::VectorXd inverse(n);
    for (Index i = 0; i < n; ++i) inverse[i] = 1.0 / std::max(objective.value(Eigen::VectorXd::Unit(n, i)), 1e-6);
    starts.push_back(inverse / inverse.sum());
  }
  Rng rng(options.seed, 0x5ea4c4);
  while (static_cast<int>(starts.size()) < options.starts) {
    Eigen::VectorXd w(n);
    for (Index i = 0; i < n; ++i) w[i] = -std::log(1.0 - rng.uniform());  // Exp(1): Dirichlet(1) once normalised
    starts.push_back(w / w.sum());
  }
  for (auto& w : starts) simplex.project(w.data(), w.data());  // onto the exact simplex
  return starts;
}

template <WeightObjective O>
WeightSearchResult searchWeights(O& objective, const WeightSearchOptions& options = {}) {
  const auto clock_start = std::chrono::steady_clock::now();
  const long evaluations_before = objective.numEvaluations();
  const Index n = objective.numWeights();
  if (n < 2) throw InvalidArgument(formatMessage("searchWeights: need at least 2 weights, got ", n));
  WeightSearchResult result;
  const std::vector<Eigen::VectorXd> starts = weightSearchStarts(objective, options);

  ceres::GradientProblemSolver::Options solver;
  solver.line_search_direction_type = options.direction;
  solver.max_num_iterations = options.max_iterations;
  solver.function_tolerance = options.function_tolerance;
  solver.gradient_tolerance = options.gradient_tolerance;
  solver.parameter_tolerance = options.parameter_tolerance;
  solver.logging_type = ceres::SILENT;
  std::string invalid;
  if (!solver.IsValid(&invalid)) throw InvalidArgument("searchWeights: " + invalid);

  result.cost = std::numeric_limits<double>::infinity();
  for (std::size_t s = 0; s < starts.size(); ++s) {
    WeightSearchStart start;
    start.initial = starts[s];
    start.weights = starts[s];
    start.cost = std::numeric_limits<double>::infinity();
    const long evaluations_at_start = objective.numEvaluations();
    for (int r = 0; r <= options.restarts; ++r) {
      // GradientProblem owns its function and manifold, so each solve gets fresh ones; sizes agree
      // by construction (a mismatch would abort inside Ceres).
      auto* cost = new WeightCost<O>(objective, options.gradient, options.difference_step);
      result.exact_gradient = cost->usesExactGradient();
      ceres::GradientProblem problem(cost, new SimplexManifold(static_cast<int>(n)));
      std::unique_ptr<detail::ProgressCallback> callback;
      solver.callbacks.clear();
      if (options.progress) {
        callback = std::make_unique<detail::ProgressCallback>(options.progress, static_cast<int>(s), r);
        solver.callbacks.push_back(callback.get());
      }
      Eigen::VectorXd w = start.weights;
      ceres::GradientProblemSolver::Summary summary;
      ceres::Solve(solver, problem, w.data(), &summary);
      cost->rethrowIfFailed();
      if (r == 0) start.initial_cost = summary.initial_cost;
      start.history.insert(start.history.end(), cost->history().begin(), cost->history().end());
      start.iterations += static_cast<int>(summary.iterations.size()) - 1;
      start.termination = summary.message;
      if (!summary.IsSolutionUsable()) break;
      const bool improved = summary.final_cost < start.cost;
      if (improved) {
        start.cost = summary.final_cost;
        start.weights = w;
      }
      if (!improved || summary.final_cost >= summary.initial_cost) break;
    }
    start.evaluations = objective.numEvaluations() - evaluations_at_start;
    if (start.cost < result.cost) {
      result.cost = start.cost;
      result.weights = start.weights;
      result.best_start = s;
    }
    result.starts.push_back(std::move(start));
  }
  if (!std::isfinite(result.cost))
    throw NumericalError(
        formatMessage("searchWeights: no start produced a usable solution (", result.starts.back().termination, ")"));
  result.evaluations = objective.numEvaluations() - evaluations_before;
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - clock_start).count();
  return result;
}

}  // namespace dse
