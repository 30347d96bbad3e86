// The weight search in Python: MMD-FK of composed samples as a function of the weights (with its
// exact adjoint gradient), and the multi-start L-BFGS search on the simplex. DSE and vanilla
// composition are the same search; the members decide (priors + few-shot policy, or priors only).
//
// The objective is built as the pipeline builds it (dse/pipeline/few_shot_sampling.hpp): the
// rollouts are conditioned on the initial configurations of `starts` (the demos by default,
// cycled), normalised by the members' normaliser; the RQ kernel's gamma defaults to the median
// heuristic over the distinct pairs of the demos.
#include <pybind11/eigen.h>
#include <pybind11/functional.h>
#include <pybind11/stl.h>

#include <exception>
#include <memory>
#include <optional>
#include <sstream>

#include "bindings.hpp"
#include "dse/ceres.hpp"
#include "dse/core.hpp"
#include "numpy_batch.hpp"

namespace dse_python {
namespace {

using dse::Batch;
using dse::Index;
using Kernel = dse::RationalQuadraticKernel<double>;
using Objective = dse::ComposedMmdObjective<float, Chain, Kernel>;

// The objective together with what it refers to: the chain must outlive it.
class ComposedMmd {
 public:
  ComposedMmd(const std::vector<Policy>& members, ChainPtr chain, const dse::TrajectoryDataset& demos,
              std::optional<double> gamma, Index rollouts, std::uint64_t seed, int inference_steps, double clip,
              const std::optional<dse::TrajectoryDataset>& starts)
      : chain_(std::move(chain)) {
    constexpr const char* kWho = "ComposedMmdObjective";
    if (members.empty()) throw dse::InvalidArgument(dse::formatMessage(kWho, ": no members"));
    if (demos.dof() != chain_->dof())
      throw dse::DimensionMismatch(
          dse::formatMessage(kWho, ": the demos have ", demos.dof(), " joints, the chain ", chain_->dof()));
    if (rollouts < 2) throw dse::InvalidArgument(dse::formatMessage(kWho, ": rollouts = ", rollouts, " < 2"));
    if (!(clip >= 0.0) || !std::isfinite(clip))
      throw dse::InvalidArgument(dse::formatMessage(kWho, ": clip = ", clip, " is not >= 0"));
    const Policy& first = members.front();
    const dse::FkFeatures target = dse::computeFkFeatures(*chain_, demos.trajectories(), demos.horizon());
    gamma_ = gamma ? *gamma : dse::medianHeuristicGamma(target);
    const dse::FkKernel<Kernel> kernel(Kernel(gamma_), target);

    dse::ComposedSamplingSetup<float> setup;
    setup.members.assign(members.begin(), members.end());
    const dse::SampleClipping clipping{.enabled = clip > 0.0, .lower = -clip, .upper = clip};
    setup.plan = inference_steps == 0 ? dse::makeDdpmPlan(first.schedule(), {.clip = clipping})
                                      : dse::makeDdimPlan(first.schedule(), {.num_inference_steps = inference_steps,
                                                                             .spacing = dse::TimestepSpacing::kTrailing,
                                                                             .clip = clipping});
    setup.normalizer = first.normalizer();
    setup.basis = first.basis();
    setup.horizon = demos.horizon();
    const dse::TrajectoryDataset& from = starts ? *starts : demos;
    Batch<double> obs(rollouts, chain_->dof());
    for (Index i = 0; i < rollouts; ++i) obs.row(i) = from.trajectories().row(i % from.count()).leftCols(chain_->dof());
    setup.normalizer.normalize<double>(obs);
    setup.observations = obs.cast<float>();
    setup.seed = seed;
    objective_ =
        std::make_unique<Objective>(std::move(setup), *chain_, dse::MmdFkObjective<Kernel>(kernel, target.positions));
    horizon_ = demos.horizon();
  }

  [[nodiscard]] Objective& objective() { return *objective_; }
  [[nodiscard]] double gamma() const { return gamma_; }
  [[nodiscard]] Index horizon() const { return horizon_; }
  [[nodiscard]] Index dof() const { return chain_->dof(); }

 private:
  ChainPtr chain_;
  std::unique_ptr<Objective> objective_;
  double gamma_ = 0.0;
  Index horizon_ = 0;
};

dse::WeightGradient gradientMode(const std::string& name) {
  if (name == "auto") return dse::WeightGradient::kAuto;
  if (name == "exact") return dse::WeightGradient::kExact;
  if (name == "central") return dse::WeightGradient::kCentralDifference;
  throw dse::InvalidArgument(dse::formatMessage("gradient '", name, "' is not one of 'auto', 'exact', 'central'"));
}

ceres::LineSearchDirectionType directionType(const std::string& name) {
  if (name == "lbfgs") return ceres::LBFGS;
  if (name == "bfgs") return ceres::BFGS;
  if (name == "steepest_descent") return ceres::STEEPEST_DESCENT;
  if (name == "nonlinear_conjugate_gradient") return ceres::NONLINEAR_CONJUGATE_GRADIENT;
  throw dse::InvalidArgument(dse::formatMessage(
      "direction '", name, "' is not one of 'lbfgs', 'bfgs', 'steepest_descent', 'nonlinear_conjugate_gradient'"));
}

dse::WeightSearchOptions searchOptions(int starts, int restarts, int max_iterations, double function_tolerance,
                                       double gradient_tolerance, double parameter_tolerance,
                                       const std::string& direction, const std::string& gradient,
                                       double difference_step, std::uint64_t seed,
                                       const std::optional<std::vector<Eigen::VectorXd>>& initial_weights) {
  dse::WeightSearchOptions o;
  o.starts = starts;
  o.restarts = restarts;
  o.max_iterations = max_iterations;
  o.function_tolerance = function_tolerance;
  o.gradient_tolerance = gradient_tolerance;
  o.parameter_tolerance = parameter_tolerance;
  o.direction = directionType(direction);
  o.gradient = gradientMode(gradient);
  o.difference_step = difference_step;
  o.seed = seed;
  if (initial_weights) o.initial_weights = *initial_weights;
  return o;
}

Eigen::VectorXd weightsOf(const Array<double>& w) { return toVector(w, "weights"); }

}  // namespace

void bindSearch(py::module_& m) {
  py::class_<ComposedMmd>(m, "ComposedMmdObjective",
                          "f(w) = MMD^2_u-FK between `rollouts` samples of sum_i w_i members_i and the demos, drawn "
                          "with a fixed noise tape (deterministic in seed), and its exact gradient in w.")
      .def(py::init<const std::vector<Policy>&, ChainPtr, const dse::TrajectoryDataset&, std::optional<double>, Index,
                    std::uint64_t, int, double, const std::optional<dse::TrajectoryDataset>&>(),
           py::arg("members"), py::arg("chain"), py::arg("demos"), py::kw_only(), py::arg("gamma") = py::none(),
           py::arg("rollouts") = 50, py::arg("seed") = 21, py::arg("inference_steps") = 10, py::arg("clip") = 4.0,
           py::arg("starts") = py::none(),
           "members: the policies composed (DSE: priors + the few-shot policy; vanilla: the priors). gamma: the RQ "
           "kernel's width [1/m^2], default the median heuristic over the demos' pairs. Rollouts start from the "
           "initial configurations of `starts` (default: the demos), cycled. seed 21 and the other defaults are the "
           "pipeline's search.")
      .def(
          "value",
          [](ComposedMmd& o, const Array<double>& w) {
            const Eigen::VectorXd weights = weightsOf(w);
            py::gil_scoped_release release;
            return o.objective().value(weights);
          },
          py::arg("weights"), "f(w).")
      .def(
          "value_and_gradient",
          [](ComposedMmd& o, const Array<double>& w) {
            const Eigen::VectorXd weights = weightsOf(w);
            Eigen::VectorXd gradient;
            double value = 0.0;
            {
              py::gil_scoped_release release;
              value = o.objective().valueAndGradient(weights, gradient);
            }
            return py::make_tuple(value, ownedVector(std::move(gradient)));
          },
          py::arg("weights"), "(f(w), df/dw) by one adjoint pass back through the sampling chain.")
      .def(
          "central_difference_gradient",
          [](ComposedMmd& o, const Array<double>& w, double h) {
            const Eigen::VectorXd weights = weightsOf(w);
            Eigen::VectorXd gradient;
            double value = 0.0;
            {
              py::gil_scoped_release release;
              value = centralDifferenceGradient(o.objective(), weights, gradient, h);
            }
            return py::make_tuple(value, ownedVector(std::move(gradient)));
          },
          py::arg("weights"), py::arg("h") = 1e-4, "(f(w), central differences of step h): 2N + 1 evaluations.")
      .def_property_readonly("num_weights", [](ComposedMmd& o) { return o.objective().numWeights(); })
      .def_property_readonly("num_samples", [](ComposedMmd& o) { return o.objective().numSamples(); })
      .def_property_readonly(
          "num_evaluations", [](ComposedMmd& o) { return o.objective().numEvaluations(); },
          "Evaluations of f so far (a gradient counts as one, a central difference as 2N).")
      .def_property_readonly("has_exact_gradient", [](ComposedMmd& o) { return o.objective().hasExactGradient(); })
      .def_property_readonly("gamma", &ComposedMmd::gamma)
      .def_property_readonly(
          "last_samples",
          [](ComposedMmd& o) {
            Batch<double> s = o.objective().lastSamples();
            const py::ssize_t count = s.rows();
            return ownedArray(std::move(s), {count, o.horizon(), o.dof()});
          },
          "The composed samples of the last evaluation (count, horizon, dof) [rad], a copy.");

  py::class_<dse::WeightSearchProgress>(m, "WeightSearchProgress", "What search_weights reports per iteration.")
      .def_readonly("start", &dse::WeightSearchProgress::start)
      .def_readonly("restart", &dse::WeightSearchProgress::restart)
      .def_readonly("iteration", &dse::WeightSearchProgress::iteration)
      .def_readonly("cost", &dse::WeightSearchProgress::cost)
      .def_readonly("gradient_norm", &dse::WeightSearchProgress::gradient_norm);
  py::class_<dse::WeightSearchStart>(m, "WeightSearchStart", "One start of the search.")
      .def_readonly("initial", &dse::WeightSearchStart::initial)
      .def_readonly("weights", &dse::WeightSearchStart::weights)
      .def_readonly("initial_cost", &dse::WeightSearchStart::initial_cost)
      .def_readonly("cost", &dse::WeightSearchStart::cost)
      .def_readonly("iterations", &dse::WeightSearchStart::iterations, "Over all restarts.")
      .def_readonly("evaluations", &dse::WeightSearchStart::evaluations, "Of f, central differences included.")
      .def_readonly("history", &dse::WeightSearchStart::history, "The cost of every evaluation Ceres asked for.")
      .def_readonly("termination", &dse::WeightSearchStart::termination, "Ceres' message of the last solve.");
  py::class_<dse::WeightSearchResult>(m, "WeightSearchResult", "The outcome of search_weights.")
      .def_readonly("weights", &dse::WeightSearchResult::weights, "Of the best start.")
      .def_readonly("cost", &dse::WeightSearchResult::cost)
      .def_readonly("best_start", &dse::WeightSearchResult::best_start)
      .def_readonly("starts", &dse::WeightSearchResult::starts)
      .def_readonly("evaluations", &dse::WeightSearchResult::evaluations, "Of f over the whole search.")
      .def_readonly("seconds", &dse::WeightSearchResult::seconds, "Wall time.")
      .def_readonly("exact_gradient", &dse::WeightSearchResult::exact_gradient)
      .def("__repr__", [](const dse::WeightSearchResult& r) {
        std::ostringstream w;
        w << r.weights.transpose();
        return dse::formatMessage("WeightSearchResult(cost=", r.cost, ", weights=[", w.str(),
                                  "], evaluations=", r.evaluations, ", seconds=", r.seconds, ")");
      });

  const dse::WeightSearchOptions d;
  m.def(
      "weight_search_starts",
      [](ComposedMmd& o, int starts, std::uint64_t seed, std::optional<std::vector<Eigen::VectorXd>> initial_weights) {
        dse::WeightSearchOptions options;
        options.starts = starts;
        options.seed = seed;
        if (initial_weights) options.initial_weights = *initial_weights;
        py::gil_scoped_release release;
        return dse::weightSearchStarts(o.objective(), options);
      },
      py::arg("objective"), py::kw_only(), py::arg("starts") = d.starts, py::arg("seed") = d.seed,
      py::arg("initial_weights") = py::none(),
      "The starting points search_weights uses with these options: the prior start (w_i proportional to "
      "1 / f(e_i), unless initial_weights are given) then Dirichlet(1) draws of the seed.");
  m.def(
      "search_weights",
      [](ComposedMmd& o, int starts, int restarts, int max_iterations, double function_tolerance,
         double gradient_tolerance, double parameter_tolerance, const std::string& direction,
         const std::string& gradient, double difference_step, std::uint64_t seed,
         std::optional<std::vector<Eigen::VectorXd>> initial_weights,
         std::optional<std::function<void(const dse::WeightSearchProgress&)>> progress) {
        dse::WeightSearchOptions options =
            searchOptions(starts, restarts, max_iterations, function_tolerance, gradient_tolerance, parameter_tolerance,
                          direction, gradient, difference_step, seed, initial_weights);
        // The callback runs inside Ceres' solver, which must not be unwound: its first exception is
        // kept, later reports are dropped, and the exception is raised once the search returns.
        std::exception_ptr failure;
        if (progress)
          options.progress = [callback = *progress, &failure](const dse::WeightSearchProgress& p) {
            py::gil_scoped_acquire acquire;
            if (failure) return;
            try {
              callback(p);
            } catch (...) {
              failure = std::current_exception();
            }
          };
        dse::WeightSearchResult result;
        {
          py::gil_scoped_release release;
          result = dse::searchWeights(o.objective(), options);
        }
        if (failure) std::rethrow_exception(failure);
        return result;
      },
      py::arg("objective"), py::kw_only(), py::arg("starts") = d.starts, py::arg("restarts") = d.restarts,
      py::arg("max_iterations") = d.max_iterations, py::arg("function_tolerance") = d.function_tolerance,
      py::arg("gradient_tolerance") = d.gradient_tolerance, py::arg("parameter_tolerance") = d.parameter_tolerance,
      py::arg("direction") = "lbfgs", py::arg("gradient") = "auto", py::arg("difference_step") = d.difference_step,
      py::arg("seed") = d.seed, py::arg("initial_weights") = py::none(), py::arg("progress") = py::none(),
      "Minimises the objective over the simplex from several starts (L-BFGS on Ceres, exact gradients, restarts "
      "while they lower the cost) and keeps the best. progress(WeightSearchProgress) is called every iteration.");
}

}  // namespace dse_python
