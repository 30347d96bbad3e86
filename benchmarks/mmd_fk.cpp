// MMD-FK at the pinned workload's sizes (shared/bench/reference.json, "mmd_fk" and "composition"):
// 50 composed samples against 15 demonstrations, 6 control points (the FR3's distinct link
// origins and flange), horizon 32, the second-order RQ kernel with gamma 500. Features are
// precomputed, so this is the cost of one objective evaluation inside the weight search.
//
// Arguments: threads of the default pool (1, 2), and for the objective the sample count. Times are
// wall-clock nanoseconds per evaluation (the pool's second thread does not show in CPU time).

#include <benchmark/benchmark.h>

#include "dse/mmd/fk_kernel.hpp"
#include "dse/mmd/mmd.hpp"
#include "dse/mmd/permutation_test.hpp"
#include "dse/mmd/rational_quadratic_kernel.hpp"
#include "dse/rng.hpp"
#include "dse/thread_pool.hpp"

namespace {

constexpr dse::Index kSamples = 50;       // composition.batch
constexpr dse::Index kDemos = 15;         // mmd_fk.demos
constexpr dse::Index kControlPoints = 6;  // mmd_fk.control_points
constexpr dse::Index kHorizon = 32;       // horizon
constexpr double kGamma = 500.0;          // mmd_fk.gamma

// Positions around the FR3's workspace (metres); timing does not depend on the values.
dse::Batch<double> features(dse::Index count, std::uint64_t seed) {
  dse::Rng rng(seed);
  dse::Batch<double> f(count, kControlPoints * kHorizon * 3);
  for (dse::Index i = 0; i < f.size(); ++i) f.data()[i] = 0.4 + 0.1 * rng.normal();
  return f;
}

dse::FkKernel<dse::RationalQuadraticKernel<>> kernel() {
  return {dse::RationalQuadraticKernel<>(kGamma), Eigen::VectorXd::Ones(kControlPoints), kHorizon};
}

void BM_MmdValue(benchmark::State& state) {
  dse::setNumThreads(static_cast<int>(state.range(0)));
  const dse::Index samples = state.range(1);
  const dse::MmdFkObjective objective(kernel(), features(kDemos, 2));
  const dse::Batch<double> x = features(samples, 1);
  decltype(objective)::Workspace ws;
  for (auto _ : state) benchmark::DoNotOptimize(objective.value(x, ws));
}

void BM_MmdValueAndGradient(benchmark::State& state) {
  dse::setNumThreads(static_cast<int>(state.range(0)));
  const dse::Index samples = state.range(1);
  const dse::MmdFkObjective objective(kernel(), features(kDemos, 2));
  const dse::Batch<double> x = features(samples, 1);
  dse::Batch<double> gradient(x.rows(), x.cols());
  decltype(objective)::Workspace ws;
  for (auto _ : state) benchmark::DoNotOptimize(objective.valueAndGradient(x, gradient, ws));
}

// The one-off path: pooled Gram matrix, allocating.
void BM_MmdFreeFunction(benchmark::State& state) {
  dse::setNumThreads(1);
  const auto k = kernel();
  const dse::Batch<double> x = features(kSamples, 1), y = features(kDemos, 2);
  for (auto _ : state) benchmark::DoNotOptimize(dse::mmdSquaredUnbiased(k, x, y));
}

// The demo-side precomputation, paid once per weight search.
void BM_MmdObjectiveConstruction(benchmark::State& state) {
  dse::setNumThreads(1);
  const dse::Batch<double> y = features(kDemos, 2);
  for (auto _ : state) benchmark::DoNotOptimize(dse::MmdFkObjective(kernel(), y).demoTerm());
}

void BM_PermutationTest(benchmark::State& state) {
  dse::setNumThreads(static_cast<int>(state.range(0)));
  const auto k = kernel();
  const dse::Batch<double> x = features(kSamples, 1), y = features(kDemos, 2);
  for (auto _ : state) benchmark::DoNotOptimize(dse::permutationTest(k, x, y, 1000, 7).p_value);
}

BENCHMARK(BM_MmdValue)->ArgsProduct({{1, 2}, {10, kSamples}})->UseRealTime();
BENCHMARK(BM_MmdValueAndGradient)->ArgsProduct({{1, 2}, {10, kSamples}})->UseRealTime();
BENCHMARK(BM_MmdFreeFunction)->UseRealTime();
BENCHMARK(BM_MmdObjectiveConstruction)->UseRealTime();
BENCHMARK(BM_PermutationTest)->Arg(1)->Arg(2)->UseRealTime()->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
