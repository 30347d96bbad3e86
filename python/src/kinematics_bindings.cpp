// dse._dse's kinematics part, Eigen and urdfdom: kinematic chains (from URDF or the bundled FR3),
// their FK features, MMD-FK with its gradient, the median heuristic and the permutation test.
#include <pybind11/eigen.h>
#include <pybind11/stl.h>
#include <pybind11/stl/filesystem.h>

#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <variant>
#include <vector>

#include "bindings.hpp"
#include "dse/core.hpp"
#include "dse/urdf.hpp"
#include "numpy_batch.hpp"

namespace dse_python {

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

}  // namespace dse_python
