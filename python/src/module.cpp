// dse._dse: the extension module of the Python package dse. This file holds the module itself, the
// mapping of dse's exceptions, and the Eigen/urdfdom parts: kinematic chains, FK features, MMD-FK
// with its gradient, the median heuristic, the permutation test, trajectory datasets, the
// normaliser, the temporal basis and the noise schedule. Policies: policy_bindings.cpp; the weight
// search: search_bindings.cpp.
#include <pybind11/eigen.h>
#include <pybind11/stl.h>
#include <pybind11/stl/filesystem.h>

#include <optional>
#include <variant>

#include "bindings.hpp"
#include "dse/core.hpp"
#include "dse/urdf.hpp"
#include "kind_names.hpp"
#include "numpy_batch.hpp"

namespace dse_python {

// ---- Errors ----------------------------------------------------------------------------------
// One Python class per C++ type, in the same hierarchy under dse.Error, each also deriving from
// the built-in exception a Python caller would test for (ValueError, OSError, ArithmeticError).
void bindErrors(py::module_& m) {
  const auto make = [&](const char* name, const char* doc, py::tuple bases) {
    const std::string qualified = std::string("dse.") + name;
    PyObject* type = PyErr_NewExceptionWithDoc(qualified.c_str(), doc, bases.ptr(), nullptr);
    if (!type) throw py::error_already_set();
    m.add_object(name, py::handle(type));  // the module keeps the reference for the interpreter's life
    return type;
  };
  static PyObject* error = make("Error", "Base of every error dse raises; str(e) is the C++ message.",
                                py::make_tuple(py::handle(PyExc_Exception)));
  static PyObject* invalid = make("InvalidArgument", "An argument is outside its documented domain.",
                                  py::make_tuple(py::handle(error), py::handle(PyExc_ValueError)));
  static PyObject* mismatch =
      make("DimensionMismatch", "Sizes or shapes of arguments disagree.", py::make_tuple(py::handle(invalid)));
  static PyObject* parse = make("ParseError",
                                "A file or string is not the format it claims to be (the message names "
                                "the file and the field).",
                                py::make_tuple(py::handle(error), py::handle(PyExc_ValueError)));
  static PyObject* io = make("IoError", "The operating system refused a read or a write.",
                             py::make_tuple(py::handle(error), py::handle(PyExc_OSError)));
  static PyObject* numerical = make("NumericalError", "A computation produced a non-finite value.",
                                    py::make_tuple(py::handle(error), py::handle(PyExc_ArithmeticError)));
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const dse::DimensionMismatch& e) {  // most derived first
      PyErr_SetString(mismatch, e.what());
    } catch (const dse::InvalidArgument& e) {
      PyErr_SetString(invalid, e.what());
    } catch (const dse::ParseError& e) {
      PyErr_SetString(parse, e.what());
    } catch (const dse::IoError& e) {
      PyErr_SetString(io, e.what());
    } catch (const dse::NumericalError& e) {
      PyErr_SetString(numerical, e.what());
    } catch (const dse::Error& e) {
      PyErr_SetString(error, e.what());
    }
  });
}

namespace {

using dse::Batch;
using dse::FkFeatures;
using dse::Index;
using RqKernel = dse::RationalQuadraticKernel<double>;
using GaussKernel = dse::GaussianKernel<double>;

// Calls f(kernel) with the kernel named `name` of width gamma.
template <class F>
decltype(auto) withKernel(const std::string& name, double gamma, F&& f) {
  if (name == "rational_quadratic") return f(RqKernel(gamma));
  if (name == "gaussian") return f(GaussKernel(gamma));
  throw dse::InvalidArgument(dse::formatMessage("kernel '", name, "' is not one of 'rational_quadratic', 'gaussian'"));
}

FkFeatures features(const Chain& chain, const Array<double>& trajectories, const char* what) {
  const auto x = viewTrajectories(trajectories, what, chain.dof());
  return dse::computeFkFeatures(chain, x, trajectories.shape(1));
}

// A 4 x 4 homogeneous matrix of a pose.
Eigen::Matrix4d homogeneous(const Chain::Pose& pose) { return pose.matrix(); }

// ---- MMD-FK against fixed demonstrations, with the gradient in the joint trajectories --------------

class MmdFk {
 public:
  MmdFk(ChainPtr chain, const Array<double>& demos, double gamma, const std::string& kernel)
      : chain_(std::move(chain)),
        horizon_(demos.ndim() == 3 ? demos.shape(1) : 0),
        gamma_(gamma),
        kernel_(kernel),
        objective_(makeObjective(*chain_, demos, gamma, kernel)) {}

  [[nodiscard]] double gamma() const { return gamma_; }
  [[nodiscard]] const std::string& kernel() const { return kernel_; }
  [[nodiscard]] Index horizon() const { return horizon_; }
  [[nodiscard]] Index numDemos() const {
    return std::visit([](const auto& o) { return o.numDemos(); }, objective_);
  }
  [[nodiscard]] double demoTerm() const {
    return std::visit([](const auto& o) { return o.demoTerm(); }, objective_);
  }

  double value(const Array<double>& samples) const {
    const FkFeatures f = checkedFeatures(samples);
    return std::visit([&](const auto& o) { return o.value(f.positions); }, objective_);
  }

  // MMD^2_u and d MMD^2_u / d samples (count, horizon, dof): the feature gradient carried back
  // through each waypoint's control-point Jacobians.
  py::tuple valueAndGradient(const Array<double>& samples) const {
    const FkFeatures f = checkedFeatures(samples);
    const auto x = viewTrajectories(samples, "MmdFk samples", chain_->dof());
    Batch<double> grad_features(f.positions.rows(), f.positions.cols()), grad;
    double value = 0.0;
    {
      py::gil_scoped_release release;
      value = std::visit([&](const auto& o) { return o.valueAndGradient(f.positions, grad_features); }, objective_);
      dse::FkFeatureWorkspace<Chain> workspace(*chain_);
      dse::pullBackFkGradient(*chain_, x, horizon_, grad_features, grad, workspace);
    }
    return py::make_tuple(value, ownedArray(std::move(grad), {samples.shape(0), samples.shape(1), samples.shape(2)}));
  }

 private:
  using Objective = std::variant<dse::MmdFkObjective<RqKernel>, dse::MmdFkObjective<GaussKernel>>;

  static Objective makeObjective(const Chain& chain, const Array<double>& demos, double gamma,
                                 const std::string& kernel) {
    const FkFeatures f = features(chain, demos, "MmdFk demos");
    return withKernel(kernel, gamma, [&](auto k) -> Objective {
      using K = decltype(k);
      return dse::MmdFkObjective<K>(dse::FkKernel<K>(k, f), f.positions);
    });
  }

  FkFeatures checkedFeatures(const Array<double>& samples) const {
    if (samples.ndim() == 3 && samples.shape(1) != horizon_)
      throw dse::DimensionMismatch(
          dse::formatMessage("MmdFk samples: horizon ", samples.shape(1), ", the demonstrations have ", horizon_));
    return features(*chain_, samples, "MmdFk samples");
  }

  ChainPtr chain_;
  Index horizon_;
  double gamma_;
  std::string kernel_;
  Objective objective_;
};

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

// ---- Kinematics ------------------------------------------------------------------------------
void bindKinematics(py::module_& m) {
  py::class_<dse::ControlPoint>(m, "ControlPoint",
                                "A point fixed on one link of a chain, whose base-frame position MMD-FK compares.")
      .def(py::init([](std::variant<std::string, Index> link, const Eigen::Vector3d& offset, double weight) {
             return dse::ControlPoint{std::move(link), offset, weight};
           }),
           py::arg("link"), py::arg("offset") = Eigen::Vector3d::Zero().eval(), py::arg("weight") = 1.0,
           "link: a link name on the chain's path or a frame index in [0, dof]; offset: metres in that link's frame; "
           "weight >= 0 (a chain's weights are normalised to sum to one).")
      .def_readwrite("link", &dse::ControlPoint::link, "Link name or frame index.")
      .def_readwrite("offset", &dse::ControlPoint::offset, "Offset in the link's frame [m].")
      .def_readwrite("weight", &dse::ControlPoint::weight, "Relative weight (>= 0).");

  py::class_<Chain, ChainPtr>(m, "Chain",
                              "A serial kinematic chain (revolute/prismatic joints) with the control points MMD-FK "
                              "compares. Build one with Chain.from_urdf, Chain.from_urdf_string or Chain.fr3().")
      .def_static(
          "from_urdf",
          [](const std::filesystem::path& path, std::string base_link, std::string tip_link, bool require_limits) {
            return std::make_shared<Chain>(
                dse::loadUrdfChain(path, {std::move(base_link), std::move(tip_link), require_limits}));
          },
          py::arg("path"), py::arg("base_link") = "", py::arg("tip_link") = "", py::arg("require_limits") = true,
          "The chain of a URDF file from base_link (default: the root) to tip_link (default: the single leaf). "
          "Raises dse.ParseError naming the file and element for anything wrong.")
      .def_static(
          "from_urdf_string",
          [](const std::string& xml, std::string base_link, std::string tip_link, bool require_limits,
             const std::string& source_name) {
            return std::make_shared<Chain>(
                dse::parseUrdfChain(xml, {std::move(base_link), std::move(tip_link), require_limits}, source_name));
          },
          py::arg("xml"), py::arg("base_link") = "", py::arg("tip_link") = "", py::arg("require_limits") = true,
          py::arg("source_name") = "<string>", "As from_urdf, from the URDF document itself.")
      .def_static(
          "fr3", [] { return std::make_shared<Chain>(dse::fr3Chain<double>()); },
          "The bundled Franka Research 3, fr3_link0 to the flange fr3_link8, with its default control points.")
      .def_property_readonly("dof", &Chain::dof, "Number of movable joints.")
      .def_property_readonly("num_control_points", &Chain::numControlPoints, "Number of control points M.")
      .def_property_readonly(
          "control_point_weights", [](const Chain& c) { return copyVector(c.controlPointWeights()); },
          "The M control-point weights (sum one).")
      .def_property_readonly("control_point_frames", &Chain::controlPointFrames,
                             "The frame index in [0, dof] of each control point.")
      .def_property_readonly(
          "control_point_offsets",
          [](const Chain& c) -> Eigen::MatrixXd { return c.controlPointOffsets().transpose(); },
          "(M, 3): each control point's offset in its frame [m].")
      .def_property_readonly(
          "lower_limits", [](const Chain& c) { return copyVector(c.lowerLimits()); },
          "Lower position limits (rad or m; -inf for continuous joints).")
      .def_property_readonly(
          "upper_limits", [](const Chain& c) { return copyVector(c.upperLimits()); },
          "Upper position limits (rad or m; +inf for continuous joints).")
      .def_property_readonly(
          "velocity_limits", [](const Chain& c) { return copyVector(c.velocityLimits()); }, "|qdot| limits.")
      .def_property_readonly("joint_names", &Chain::jointNames, "The dof movable joint names, base to tip.")
      .def_property_readonly("link_names", &Chain::linkNames, "The dof + 1 frame names (frame i's link, the tip last).")
      .def_property_readonly("base_link", &Chain::baseLink, "The base link's name.")
      .def("frame_index", &Chain::frameIndex, py::arg("link"),
           "The first frame whose link is `link`; dse.InvalidArgument if none.")
      .def(
          "with_control_points",
          [](const Chain& c, const std::vector<dse::ControlPoint>& points) {
            return std::make_shared<Chain>(c.withControlPoints(points));
          },
          py::arg("points"), "The same chain with other control points (a list of ControlPoint).")
      .def(
          "with_control_point_weights",
          [](const Chain& c, const Array<double>& w) {
            return std::make_shared<Chain>(c.withControlPointWeights(toVector(w, "with_control_point_weights")));
          },
          py::arg("weights"), "The same control points with new weights (normalised to sum one).")
      .def(
          "control_point_positions",
          [](const Chain& c, const Array<double>& q) {
            const auto x = viewRows(q, 1, "control_point_positions");
            if (x.cols() != c.dof())
              throw dse::DimensionMismatch(
                  dse::formatMessage("control_point_positions: ", x.cols(), " joint values, the chain has ", c.dof()));
            const Index M = c.numControlPoints();
            Batch<double> out(x.rows(), 3 * M);
            c.controlPointPositions(x, out);  // the batched kernel, as fk_features uses it
            std::vector<py::ssize_t> shape(q.shape(), q.shape() + q.ndim() - 1);
            shape.push_back(M);
            shape.push_back(3);
            return ownedArray(std::move(out), shape);
          },
          py::arg("q"), "Base-frame positions of the control points: q of shape (..., dof) gives (..., M, 3) [m].")
      .def(
          "link_pose",
          [](const Chain& c, const Array<double>& q, std::variant<std::string, Index> link) {
            auto data = c.makeData();
            c.forwardKinematics(data, toVector(q, "link_pose q"));
            const Index frame =
                std::holds_alternative<Index>(link) ? std::get<Index>(link) : c.frameIndex(std::get<std::string>(link));
            return homogeneous(c.linkPose(data, frame));
          },
          py::arg("q"), py::arg("link"), "base_T_link (4 x 4) of a frame (name or index in [0, dof]) at q.")
      .def(
          "tip_pose",
          [](const Chain& c, const Array<double>& q) {
            auto data = c.makeData();
            return homogeneous(c.tipPose(data, toVector(q, "tip_pose q")));
          },
          py::arg("q"), "base_T_tip (4 x 4) at q.")
      .def(
          "control_point_jacobians",
          [](const Chain& c, const Array<double>& q) {
            auto data = c.makeData();
            Eigen::MatrixXd J(3 * c.numControlPoints(), c.dof());
            c.controlPointJacobians(data, toVector(q, "control_point_jacobians q"), J);
            return J;
          },
          py::arg("q"), "(3M, dof): rows 3m..3m+2 are d p_m / d q in the base frame.")
      .def(
          "fk_features",
          [](const Chain& c, const Array<double>& trajectories) {
            FkFeatures f;
            {
              const auto x = viewTrajectories(trajectories, "fk_features", c.dof());
              py::gil_scoped_release release;
              f = dse::computeFkFeatures(c, x, trajectories.shape(1));
            }
            const py::ssize_t count = f.count(), M = f.numControlPoints(), H = f.horizon;
            return ownedArray(std::move(f.positions), {count, M, H, 3});
          },
          py::arg("trajectories"),
          "The positions MMD-FK compares: (count, horizon, dof) joint trajectories give (count, M, horizon, 3) [m].")
      .def("__repr__", [](const Chain& c) {
        return dse::formatMessage("dse.Chain(", c.baseLink(), " -> ", c.linkNames().back(), ", ", c.dof(), " joints, ",
                                  c.numControlPoints(), " control points)");
      });

  m.def(
      "fr3_urdf_path", [] { return dse::fr3UrdfPath(); },
      "The bundled FR3 URDF (searched in $DSE_DATA_DIR, then the compiled-in data directory).");
  m.def(
      "fr3_ready_pose", [] { return copyVector(dse::fr3ReadyPose()); },
      "The FR3 ready pose [0, -pi/4, 0, -3pi/4, 0, pi/2, pi/4] (rad).");
}

// ---- MMD-FK ----------------------------------------------------------------------------------
void bindMmd(py::module_& m) {
  m.def(
      "mmd_fk",
      [](const Chain& chain, const Array<double>& x, const Array<double>& y, double gamma, const std::string& statistic,
         const std::string& kernel) {
        if (statistic != "u" && statistic != "v")
          throw dse::InvalidArgument(dse::formatMessage("mmd_fk: statistic '", statistic, "' is not 'u' or 'v'"));
        const FkFeatures fx = features(chain, x, "mmd_fk x"), fy = features(chain, y, "mmd_fk y");
        py::gil_scoped_release release;
        return withKernel(kernel, gamma, [&](auto k) {
          const dse::FkKernel<decltype(k)> fk(k, fx);
          return statistic == "u" ? dse::mmdSquaredUnbiased(fk, fx.positions, fy.positions)
                                  : dse::mmdSquaredBiased(fk, fx.positions, fy.positions);
        });
      },
      py::arg("chain"), py::arg("x"), py::arg("y"), py::arg("gamma"), py::kw_only(), py::arg("statistic") = "u",
      py::arg("kernel") = "rational_quadratic",
      "MMD^2 between two sets of joint trajectories (count, horizon, dof) under the forward-kinematics kernel: "
      "statistic 'u' the unbiased U-statistic (can be negative; needs >= 2 per set), 'v' the biased V-statistic. "
      "kernel: 'rational_quadratic' (1 + gamma/2 d2)^-2, the paper's, or 'gaussian' exp(-gamma/2 d2), with d2 the "
      "horizon-averaged squared distance of a control point's path [m^2].");

  m.def(
      "median_squared_distance",
      [](const Chain& chain, const Array<double>& x, std::optional<Array<double>> y) {
        const FkFeatures fx = features(chain, x, "median_squared_distance x");
        if (!y) return dse::medianSquaredDistance(fx);
        return dse::medianSquaredDistance(fx, features(chain, *y, "median_squared_distance y"));
      },
      py::arg("chain"), py::arg("x"), py::arg("y") = py::none(),
      "The median of d2_m(z_i, z_j) over the distinct pairs of the pooled set x u y (or of x alone) and every "
      "control point of positive weight [m^2].");
  m.def(
      "median_heuristic_gamma",
      [](const Chain& chain, const Array<double>& x, std::optional<Array<double>> y) {
        const FkFeatures fx = features(chain, x, "median_heuristic_gamma x");
        if (!y) return dse::medianHeuristicGamma(fx);
        return dse::medianHeuristicGamma(fx, features(chain, *y, "median_heuristic_gamma y"));
      },
      py::arg("chain"), py::arg("x"), py::arg("y") = py::none(),
      "gamma = 2 / median_squared_distance(chain, x, y) [1/m^2]; dse.NumericalError if all trajectories coincide.");

  py::class_<dse::PermutationTestResult>(m, "PermutationTestResult", "The outcome of permutation_test.")
      .def_readonly("statistic", &dse::PermutationTestResult::statistic, "MMD^2_u of the observed split.")
      .def_readonly("p_value", &dse::PermutationTestResult::p_value,
                    "(1 + num_at_least) / (1 + num_permutations), never 0.")
      .def_readonly("num_at_least", &dse::PermutationTestResult::num_at_least,
                    "Relabellings whose MMD^2_u >= statistic.")
      .def_readonly("num_permutations", &dse::PermutationTestResult::num_permutations, "B.")
      .def("__repr__", [](const dse::PermutationTestResult& r) {
        return dse::formatMessage("PermutationTestResult(statistic=", r.statistic, ", p_value=", r.p_value,
                                  ", num_at_least=", r.num_at_least, ", num_permutations=", r.num_permutations, ")");
      });
  m.def(
      "permutation_test",
      [](const Chain& chain, const Array<double>& x, const Array<double>& y, double gamma, Index permutations,
         std::uint64_t seed, const std::string& kernel) {
        const FkFeatures fx = features(chain, x, "permutation_test x"), fy = features(chain, y, "permutation_test y");
        py::gil_scoped_release release;
        return withKernel(kernel, gamma, [&](auto k) {
          return dse::permutationTest(dse::FkKernel<decltype(k)>(k, fx), fx.positions, fy.positions, permutations,
                                      seed);
        });
      },
      py::arg("chain"), py::arg("x"), py::arg("y"), py::arg("gamma"), py::kw_only(), py::arg("permutations") = 1000,
      py::arg("seed") = 0, py::arg("kernel") = "rational_quadratic",
      "The one-sided MMD two-sample permutation test of H0: x and y come from one distribution. Deterministic in "
      "(data, permutations, seed).");

  py::class_<MmdFk>(m, "MmdFk",
                    "MMD^2_u-FK against fixed demonstrations, with its exact gradient in the samples' joint "
                    "trajectories: what the weight search minimises, for your own optimiser.")
      .def(py::init<ChainPtr, const Array<double>&, double, const std::string&>(), py::arg("chain"), py::arg("demos"),
           py::arg("gamma"), py::kw_only(), py::arg("kernel") = "rational_quadratic",
           "demos: (n, horizon, dof) joint trajectories, n >= 2. The chain is kept alive.")
      .def("value", &MmdFk::value, py::arg("samples"), "MMD^2_u(samples, demos); samples (m, horizon, dof), m >= 2.")
      .def("value_and_gradient", &MmdFk::valueAndGradient, py::arg("samples"),
           "(MMD^2_u, d MMD^2_u / d samples) with the gradient shaped as samples (rad^-1 per joint value).")
      .def_property_readonly("gamma", &MmdFk::gamma, "The kernel width [1/m^2].")
      .def_property_readonly("kernel", &MmdFk::kernel, "'rational_quadratic' or 'gaussian'.")
      .def_property_readonly("horizon", &MmdFk::horizon, "Waypoints per trajectory.")
      .def_property_readonly("num_demos", &MmdFk::numDemos, "n.")
      .def_property_readonly("demo_term", &MmdFk::demoTerm, "1/(n(n-1)) sum_{i != j} K(y_i, y_j), the constant part.");
}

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

PYBIND11_MODULE(_dse, m) {
  m.doc() = "dse's C++ core (the extension behind the Python package dse; import dse, not dse._dse).";
  m.attr("__version__") = DSE_VERSION_TEXT;
  dse_python::bindErrors(m);
  dse_python::bindKinematics(m);
  dse_python::bindMmd(m);
  dse_python::bindData(m);
  dse_python::bindPolicies(m);
  dse_python::bindSearch(m);
  dse_python::bindView(m);
}
