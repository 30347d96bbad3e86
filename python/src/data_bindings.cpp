// dse._dse's data part: trajectory datasets (.npy, .npz, .csv), the normaliser, the temporal basis,
// the noise schedule and the generated demonstrations of the paper's skills.
#include <pybind11/eigen.h>
#include <pybind11/stl.h>
#include <pybind11/stl/filesystem.h>

#include <filesystem>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "bindings.hpp"
#include "dse/core.hpp"
#include "kind_names.hpp"
#include "numpy_batch.hpp"

namespace dse_python {

namespace {

using dse::Batch;
using dse::Index;

// A copy of `a` (any shape whose last axis holds whole waypoints) normalised or denormalised.
py::array applyNormalizer(const dse::Normalizer& n, const Array<double>& a, bool forward) {
  const auto view = viewRows(a, 1, "Normalizer");
  Batch<double> out = view;
  if (forward)
    n.normalize<double>(out);
  else
    n.denormalize<double>(out);
  return ownedArray(std::move(out), std::vector<py::ssize_t>(a.shape(), a.shape() + a.ndim()));
}

dse::TrajectoryMetadata metadata(std::string robot, std::string skill, double dt, std::vector<std::string> names) {
  return {std::move(robot), std::move(skill), dt, std::move(names)};
}

}  // namespace

// ---- Data ------------------------------------------------------------------------------------
void bindData(py::module_& m) {
  py::class_<dse::Normalizer>(m, "Normalizer",
                              "Per-joint affine normalisation x_n = (x - shift) / scale; part of a policy: every "
                              "policy of one composition must share one.")
      .def(py::init([](const std::string& kind, const Array<double>& shift, const Array<double>& scale) {
             return dse::Normalizer(normalizerKind(kind), toVector(shift, "Normalizer shift"),
                                    toVector(scale, "Normalizer scale"));
           }),
           py::arg("kind"), py::arg("shift"), py::arg("scale"),
           "kind: 'identity', 'minmax' or 'gaussian' (a label; shift and scale define the map).")
      .def_static(
          "fit",
          [](const std::string& kind, const Array<double>& samples, Index dim) {
            const auto x = viewRows(samples, samples.ndim() >= 2 ? 2 : 1, "Normalizer.fit");
            if (dim == 0) dim = samples.shape(samples.ndim() - 1);
            return dse::Normalizer::fit(normalizerKind(kind), x, dim);
          },
          py::arg("kind"), py::arg("samples"), py::arg("dim") = 0,
          "Fits to samples (..., horizon, dof) or (..., dof); dim defaults to the last axis. 'minmax' maps the data "
          "onto [-1, 1], 'gaussian' to zero mean and unit deviation per joint.")
      .def_static("identity", &dse::Normalizer::identity, py::arg("dim"), "The identity of dimension dim.")
      .def_property_readonly("kind", [](const dse::Normalizer& n) { return normalizerKindName(n.kind()); })
      .def_property_readonly("dim", &dse::Normalizer::dim, "Entries per waypoint (the dof).")
      .def_property_readonly("shift", [](const dse::Normalizer& n) { return copyVector(n.shift()); })
      .def_property_readonly("scale", [](const dse::Normalizer& n) { return copyVector(n.scale()); })
      .def(
          "normalize", [](const dse::Normalizer& n, const Array<double>& x) { return applyNormalizer(n, x, true); },
          py::arg("x"), "(x - shift) / scale for x of any shape whose last axis is whole waypoints (a copy).")
      .def(
          "denormalize", [](const dse::Normalizer& n, const Array<double>& x) { return applyNormalizer(n, x, false); },
          py::arg("x"), "x * scale + shift (a copy).")
      .def("__eq__", [](const dse::Normalizer& a, const dse::Normalizer& b) { return a == b; })
      .def("__repr__", [](const dse::Normalizer& n) { return "dse.Normalizer(" + n.describe() + ")"; });

  py::class_<dse::TemporalBasis>(
      m, "TemporalBasis",
      "A linear representation of a trajectory by K coefficients per joint: policies diffuse "
      "in these coefficients, optionally standardised per coefficient.")
      .def_static(
          "make",
          [](const std::string& kind, Index horizon, Index coefficients) {
            return dse::TemporalBasis::make(basisKind(kind), horizon, coefficients);
          },
          py::arg("kind"), py::arg("horizon"), py::arg("coefficients"), "kind: 'identity', 'dct' or 'bspline'.")
      .def_static("identity", &dse::TemporalBasis::identity, py::arg("horizon"), "K = horizon, the waypoints.")
      .def_static("dct", &dse::TemporalBasis::dct, py::arg("horizon"), py::arg("coefficients"),
                  "The first K orthonormal DCT-II functions.")
      .def_static("bspline", &dse::TemporalBasis::bspline, py::arg("horizon"), py::arg("coefficients"),
                  "K >= 4 control points of a clamped uniform cubic B-spline.")
      .def_property_readonly("kind", [](const dse::TemporalBasis& b) { return dse::TemporalBasis::kindName(b.kind()); })
      .def_property_readonly("horizon", &dse::TemporalBasis::horizon)
      .def_property_readonly("num_coefficients", &dse::TemporalBasis::numCoefficients, "K per joint.")
      .def_property_readonly("synthesis", &dse::TemporalBasis::synthesis, "Phi (horizon x K): x = Phi c.")
      .def_property_readonly("analysis", &dse::TemporalBasis::analysis, "A (K x horizon): c = A x.")
      .def_property_readonly("is_standardized", &dse::TemporalBasis::isStandardized)
      .def_property_readonly(
          "standardization",
          [](const dse::TemporalBasis& b) -> std::optional<dse::Normalizer> {
            if (!b.isStandardized()) return std::nullopt;
            return b.standardization();
          },
          "The per-coefficient standardisation (dimension K * dof), or None.")
      .def("with_standardization", &dse::TemporalBasis::withStandardization, py::arg("normalizer"))
      .def(
          "standardized_on",
          [](const dse::TemporalBasis& b, const std::string& kind, const Array<double>& normalized) {
            return b.standardizedOn(normalizerKind(kind), viewTrajectories(normalized, "standardized_on"));
          },
          py::arg("kind"), py::arg("normalized"),
          "This basis standardised on the coefficients of normalised trajectories (count, horizon, dof).")
      .def(
          "encode",
          [](const dse::TemporalBasis& b, const Array<double>& trajectories) {
            const auto x = viewTrajectories(trajectories, "TemporalBasis.encode");
            const py::ssize_t count = trajectories.shape(0), dof = trajectories.shape(2);
            return ownedArray(b.encode<double>(Batch<double>(x)), {count, b.numCoefficients(), dof});
          },
          py::arg("trajectories"), "(count, horizon, dof) -> coefficients (count, K, dof).")
      .def(
          "decode",
          [](const dse::TemporalBasis& b, const Array<double>& coefficients) {
            const auto c = viewTrajectories(coefficients, "TemporalBasis.decode");
            const py::ssize_t count = coefficients.shape(0), dof = coefficients.shape(2);
            return ownedArray(b.decode<double>(c), {count, b.horizon(), dof});
          },
          py::arg("coefficients"), "(count, K, dof) -> trajectories (count, horizon, dof).")
      .def("__eq__",
           [](const dse::TemporalBasis& a, const dse::TemporalBasis& b) {
             try {
               a.requireSame(b, "");
               return true;
             } catch (const dse::InvalidArgument&) {
               return false;
             }
           })
      .def("__repr__", [](const dse::TemporalBasis& b) { return "dse.TemporalBasis(" + b.describe() + ")"; });

  py::class_<dse::BetaSchedule>(m, "BetaSchedule", "The forward-diffusion noise schedule beta_0 .. beta_{T-1}.")
      .def(py::init([](std::vector<double> betas) { return dse::BetaSchedule(std::move(betas)); }), py::arg("betas"),
           "A schedule from explicit betas, each in (0, 1).")
      .def_static("cosine", &dse::BetaSchedule::cosine, py::arg("num_train_steps"), py::arg("max_beta") = 0.999,
                  "squaredcos_cap_v2 (the pipeline's, T = 100).")
      .def_static("linear", &dse::BetaSchedule::linear, py::arg("num_train_steps"), py::arg("beta_start") = 1e-4,
                  py::arg("beta_end") = 0.02, "DDPM's linear schedule.")
      .def_property_readonly("num_train_steps", &dse::BetaSchedule::numTrainSteps, "T.")
      .def_property_readonly("kind", [](const dse::BetaSchedule& s) { return scheduleKindName(s.kind()); })
      .def_property_readonly("betas",
                             [](const dse::BetaSchedule& s) {
                               return copyVector(Eigen::Map<const Eigen::VectorXd>(
                                   s.betas().data(), static_cast<Index>(s.betas().size())));
                             })
      .def_property_readonly("alpha_bars",
                             [](const dse::BetaSchedule& s) {
                               Eigen::VectorXd ab(s.numTrainSteps());
                               for (int t = 0; t < s.numTrainSteps(); ++t) ab[t] = s.alphaBar(t);
                               return ownedVector(std::move(ab));
                             })
      .def("__eq__", [](const dse::BetaSchedule& a, const dse::BetaSchedule& b) { return a == b; })
      .def("__repr__", [](const dse::BetaSchedule& s) {
        return dse::formatMessage("dse.BetaSchedule(", scheduleKindName(s.kind()), ", T = ", s.numTrainSteps(), ")");
      });

  py::class_<dse::TrajectoryDataset>(m, "TrajectoryDataset",
                                     "Joint trajectories (count, horizon, dof) [rad] with optional metadata; loads and "
                                     "saves .npy, .npz and .csv by extension.")
      .def(py::init([](const Array<double>& trajectories, std::string robot, std::string skill, double dt,
                       std::vector<std::string> joint_names) {
             const auto x = viewTrajectories(trajectories, "TrajectoryDataset");
             return dse::TrajectoryDataset(Batch<double>(x), trajectories.shape(1),
                                           metadata(std::move(robot), std::move(skill), dt, std::move(joint_names)));
           }),
           py::arg("trajectories"), py::kw_only(), py::arg("robot") = "", py::arg("skill") = "", py::arg("dt") = 0.0,
           py::arg("joint_names") = std::vector<std::string>{},
           "trajectories: (count, horizon, dof), copied once. dse.InvalidArgument for non-finite positions.")
      .def_static(
          "load",
          [](const std::filesystem::path& path, Index expected_dof, std::optional<Array<double>> lower,
             std::optional<Array<double>> upper) {
            dse::DatasetLoadOptions o;
            o.expected_dof = expected_dof;
            if (lower) o.lower_limits = toVector(*lower, "TrajectoryDataset.load lower_limits");
            if (upper) o.upper_limits = toVector(*upper, "TrajectoryDataset.load upper_limits");
            py::gil_scoped_release release;
            return dse::loadTrajectoryDataset(path, o);
          },
          py::arg("path"), py::kw_only(), py::arg("expected_dof") = 0, py::arg("lower_limits") = py::none(),
          py::arg("upper_limits") = py::none(),
          "Loads .npy, .npz or .csv. dse.IoError if the file cannot be read, dse.ParseError (naming the file and "
          "field) for bad contents or positions outside the limits.")
      .def(
          "save",
          [](const dse::TrajectoryDataset& d, const std::filesystem::path& path) {
            dse::saveTrajectoryDataset(d, path);
          },
          py::arg("path"), "Writes .npy, .npz (with metadata) or .csv atomically, by extension.")
      .def_property_readonly(
          "trajectories",
          [](py::object self) {
            const auto& d = self.cast<const dse::TrajectoryDataset&>();
            return readOnlyView(d.trajectories().data(), {d.count(), d.horizon(), d.dof()}, self);
          },
          "(count, horizon, dof), a read-only view (no copy).")
      .def_property_readonly(
          "observations",
          [](const dse::TrajectoryDataset& d) {
            return ownedArray(d.observations(), {d.count(), d.dof()});
          },
          "Each trajectory's first waypoint, (count, dof).")
      .def_property_readonly("count", &dse::TrajectoryDataset::count)
      .def_property_readonly("horizon", &dse::TrajectoryDataset::horizon)
      .def_property_readonly("dof", &dse::TrajectoryDataset::dof)
      .def_property_readonly("robot", &dse::TrajectoryDataset::robot)
      .def_property_readonly("skill", &dse::TrajectoryDataset::skill)
      .def_property_readonly("dt", &dse::TrajectoryDataset::dt)
      .def_property_readonly("joint_names", &dse::TrajectoryDataset::jointNames)
      .def("__len__", &dse::TrajectoryDataset::count)
      .def(
          "select",
          [](const dse::TrajectoryDataset& d, const std::vector<Index>& indices) { return d.select(indices); },
          py::arg("indices"), "The trajectories at indices, in that order.")
      .def(
          "split",
          [](const dse::TrajectoryDataset& d, Index held_out_count, std::uint64_t seed) {
            dse::DatasetSplit s = d.split(held_out_count, seed);
            return py::make_tuple(std::move(s.train), std::move(s.held_out));
          },
          py::arg("held_out_count"), py::arg("seed"), "(train, held_out): a random split, deterministic in seed.")
      .def("append", &dse::TrajectoryDataset::append, py::arg("other"), "Appends other's trajectories.")
      .def_static(
          "concatenate",
          [](const std::vector<dse::TrajectoryDataset>& parts) { return dse::TrajectoryDataset::concatenate(parts); },
          py::arg("datasets"), "The datasets one after another.")
      .def("__repr__", [](const dse::TrajectoryDataset& d) {
        return dse::formatMessage("dse.TrajectoryDataset(", d.count(), " x ", d.horizon(), " x ", d.dof(),
                                  d.skill().empty() ? "" : ", skill " + d.skill(),
                                  d.robot().empty() ? "" : ", robot " + d.robot(), ")");
      });

  m.def(
      "generate_demonstrations",
      [](const Chain& chain, const std::string& skill, Index count, std::optional<Array<double>> home, Index horizon,
         std::uint64_t seed, double joint_noise, double timing_jitter) {
        dse::DemonstrationOptions o;
        o.horizon = horizon;
        o.seed = seed;
        o.joint_noise = joint_noise;
        o.timing_jitter = timing_jitter;
        const Eigen::VectorXd start = home ? toVector(*home, "generate_demonstrations home") : dse::fr3ReadyPose();
        const dse::SkillMixture mixture = dse::mixtureByName(skill);
        py::gil_scoped_release release;
        return dse::generateDemonstrations(chain, start, mixture, count, o);
      },
      py::arg("chain"), py::arg("skill"), py::arg("count"), py::kw_only(), py::arg("home") = py::none(),
      py::arg("horizon") = 32, py::arg("seed") = 0, py::arg("joint_noise") = 0.0, py::arg("timing_jitter") = 0.0,
      "Demonstrations of one of the paper's skills (e.g. 'CircleX', 'Line+X/+Y', 'SpiralX') by damped-least-squares "
      "IK tracking from random starts near `home` (default: the FR3 ready pose). Deterministic in seed.");
}

}  // namespace dse_python
