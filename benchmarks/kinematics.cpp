// Forward kinematics of the FR3's control points and Jacobians: dse's SerialChain (float, double,
// ceres::Jet) against orocos KDL's recursive solvers on the same URDF, in the same binary.
//
// Each benchmark cycles through 1024 fixed random configurations within the joint limits; the
// figure of interest is time per configuration (the "time" column, one configuration per
// iteration). The 6 control points are the MMD-FK default: the origins of fr3_link1, 3, 4, 5, 7 and
// the flange fr3_link8 (KDL segments 1, 3, 4, 5, 7, 8).

#include <benchmark/benchmark.h>
#include <ceres/jet.h>

#include <array>
#include <vector>

#include "dse/batch.hpp"
#include "dse/kinematics/dls_ik.hpp"
#include "dse/kinematics/fr3.hpp"
#include "dse/rng.hpp"

#if DSE_HAVE_KDL
#include <kdl/chain.hpp>
#include <kdl/chainfksolverpos_recursive.hpp>
#include <kdl/chainjnttojacsolver.hpp>
#include <kdl/tree.hpp>
#include <kdl_parser/kdl_parser.hpp>
#endif

namespace {

constexpr std::size_t kConfigurations = 1024;  // a power of two: index with a mask
constexpr std::array<int, 6> kKdlSegments{1, 3, 4, 5, 7, 8};

const std::vector<Eigen::VectorXd>& configurations() {
  static const std::vector<Eigen::VectorXd> qs = [] {
    const auto chain = dse::fr3Chain();
    dse::Rng rng(2024);
    std::vector<Eigen::VectorXd> out;
    for (std::size_t k = 0; k < kConfigurations; ++k) {
      Eigen::VectorXd q(7);
      for (dse::Index i = 0; i < 7; ++i) q[i] = rng.uniform(chain.lowerLimits()[i], chain.upperLimits()[i]);
      out.push_back(q);
    }
    return out;
  }();
  return qs;
}

template <class Scalar>
std::vector<Eigen::Matrix<Scalar, Eigen::Dynamic, 1>> configurationsAs() {
  std::vector<Eigen::Matrix<Scalar, Eigen::Dynamic, 1>> out;
  for (const auto& q : configurations()) {
    Eigen::Matrix<Scalar, Eigen::Dynamic, 1> v(q.size());
    for (dse::Index i = 0; i < q.size(); ++i) {
      if constexpr (std::is_floating_point_v<Scalar>)
        v[i] = static_cast<Scalar>(q[i]);
      else
        v[i] = Scalar(q[i], int(i));  // a Jet seeded for d/dq_i
    }
    out.push_back(v);
  }
  return out;
}

template <class Scalar>
void BM_DseControlPoints(benchmark::State& state) {
  const auto chain = dse::fr3Chain<Scalar>();
  auto data = chain.makeData();
  const auto qs = configurationsAs<Scalar>();
  Eigen::Matrix<Scalar, 3, Eigen::Dynamic> points(3, chain.numControlPoints());
  std::size_t k = 0;
  for (auto _ : state) {
    chain.controlPointPositions(data, qs[k], points);
    benchmark::DoNotOptimize(points.data());
    benchmark::ClobberMemory();
    k = (k + 1) & (kConfigurations - 1);
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_DseControlPoints<float>)->Name("ControlPoints/dse_float");
BENCHMARK(BM_DseControlPoints<double>)->Name("ControlPoints/dse_double");
BENCHMARK(BM_DseControlPoints<ceres::Jet<double, 7>>)->Name("ControlPoints/dse_jet7");

// The batched call (SIMD lanes over configurations), one thread: `configurations` rows of the same
// 1024 configurations per iteration; per_configuration is the time of one.
template <class Scalar>
void BM_DseControlPointsBatched(benchmark::State& state) {
  const auto chain = dse::fr3Chain<Scalar>();
  const auto count = static_cast<dse::Index>(state.range(0));
  const auto qs = configurationsAs<Scalar>();
  dse::Batch<Scalar> q(count, 7), points(count, 3 * chain.numControlPoints());
  for (dse::Index c = 0; c < count; ++c) q.row(c) = qs[std::size_t(c) & (kConfigurations - 1)].transpose();
  for (auto _ : state) {
    chain.controlPointPositions(q, points);
    benchmark::DoNotOptimize(points.data());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * count);
  state.counters["per_configuration"] = benchmark::Counter(static_cast<double>(state.iterations() * count),
                                                           benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
}
BENCHMARK(BM_DseControlPointsBatched<float>)
    ->Name("ControlPointsBatched/dse_float")
    ->ArgName("configurations")
    ->Arg(8)
    ->Arg(1600);
BENCHMARK(BM_DseControlPointsBatched<double>)
    ->Name("ControlPointsBatched/dse_double")
    ->ArgName("configurations")
    ->Arg(8)
    ->Arg(32)
    ->Arg(1600);

template <class Scalar>
void BM_DseTipJacobian(benchmark::State& state) {
  const auto chain = dse::fr3Chain<Scalar>();
  auto data = chain.makeData();
  const auto qs = configurationsAs<Scalar>();
  Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic> J(6, 7);
  std::size_t k = 0;
  for (auto _ : state) {
    chain.tipJacobian(data, qs[k], J);
    benchmark::DoNotOptimize(J.data());
    benchmark::ClobberMemory();
    k = (k + 1) & (kConfigurations - 1);
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_DseTipJacobian<double>)->Name("TipJacobian/dse_double");

void BM_DseControlPointJacobians(benchmark::State& state) {
  const auto chain = dse::fr3Chain();
  auto data = chain.makeData();
  const auto& qs = configurations();
  Eigen::MatrixXd J(3 * chain.numControlPoints(), 7);
  std::size_t k = 0;
  for (auto _ : state) {
    chain.controlPointJacobians(data, qs[k], J);
    benchmark::DoNotOptimize(J.data());
    benchmark::ClobberMemory();
    k = (k + 1) & (kConfigurations - 1);
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_DseControlPointJacobians)->Name("ControlPointJacobians/dse_double");

// One damped-least-squares step towards the flange pose of a nearby configuration (6-D error).
void BM_DseDlsStep(benchmark::State& state) {
  const auto chain = dse::fr3Chain();
  auto data = chain.makeData();
  dse::IkWorkspace<double> workspace(chain);
  const auto& qs = configurations();
  std::vector<Eigen::Isometry3d> targets;
  for (const auto& q : qs) targets.push_back(chain.tipPose(data, (q + Eigen::VectorXd::Constant(7, 0.05)).eval()));
  Eigen::VectorXd q(7);
  std::size_t k = 0;
  for (auto _ : state) {
    q = qs[k];
    benchmark::DoNotOptimize(dse::dlsStep(chain, data, targets[k], q, {}, workspace));
    benchmark::ClobberMemory();
    k = (k + 1) & (kConfigurations - 1);
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_DseDlsStep)->Name("DlsStep/dse_double");

#if DSE_HAVE_KDL
struct Kdl {
  KDL::Chain chain;
  std::vector<KDL::JntArray> qs;

  Kdl() {
    KDL::Tree tree;
    if (!kdl_parser::treeFromFile(dse::fr3UrdfPath().string(), tree) || !tree.getChain("fr3_link0", "fr3_link8", chain))
      throw std::runtime_error("KDL could not load the FR3");
    for (const auto& q : configurations()) {
      KDL::JntArray a(7);
      for (unsigned i = 0; i < 7; ++i) a(i) = q[i];
      qs.push_back(a);
    }
  }
};

// One pass over all 8 segments (KDL's vector overload), then the 6 origins gathered.
void BM_KdlControlPointsOnePass(benchmark::State& state) {
  const Kdl kdl;
  KDL::ChainFkSolverPos_recursive fk(kdl.chain);
  std::vector<KDL::Frame> frames(kdl.chain.getNrOfSegments());
  Eigen::Matrix3Xd points(3, 6);
  std::size_t k = 0;
  for (auto _ : state) {
    fk.JntToCart(kdl.qs[k], frames);
    for (int m = 0; m < 6; ++m) {
      const KDL::Vector& p = frames[std::size_t(kKdlSegments[std::size_t(m)] - 1)].p;
      points.col(m) << p.x(), p.y(), p.z();
    }
    benchmark::DoNotOptimize(points.data());
    benchmark::ClobberMemory();
    k = (k + 1) & (kConfigurations - 1);
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_KdlControlPointsOnePass)->Name("ControlPoints/kdl_one_pass");

// One JntToCart call per control point (each recomputes the chain from the base).
void BM_KdlControlPointsPerPoint(benchmark::State& state) {
  const Kdl kdl;
  KDL::ChainFkSolverPos_recursive fk(kdl.chain);
  KDL::Frame frame;
  Eigen::Matrix3Xd points(3, 6);
  std::size_t k = 0;
  for (auto _ : state) {
    for (int m = 0; m < 6; ++m) {
      fk.JntToCart(kdl.qs[k], frame, kKdlSegments[std::size_t(m)]);
      points.col(m) << frame.p.x(), frame.p.y(), frame.p.z();
    }
    benchmark::DoNotOptimize(points.data());
    benchmark::ClobberMemory();
    k = (k + 1) & (kConfigurations - 1);
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_KdlControlPointsPerPoint)->Name("ControlPoints/kdl_per_point");

void BM_KdlTipJacobian(benchmark::State& state) {
  const Kdl kdl;
  KDL::ChainJntToJacSolver solver(kdl.chain);
  KDL::Jacobian J(7);
  std::size_t k = 0;
  for (auto _ : state) {
    solver.JntToJac(kdl.qs[k], J);
    benchmark::DoNotOptimize(J.data.data());
    benchmark::ClobberMemory();
    k = (k + 1) & (kConfigurations - 1);
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_KdlTipJacobian)->Name("TipJacobian/kdl");
#endif

}  // namespace

BENCHMARK_MAIN();
