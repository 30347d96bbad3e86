// Composed DDPM sampling on analytic models: a composition of 10 Gaussian-mixture score models
// (3 components each) over trajectories of horizon 32 x 7 joints (D = 224), batch 50, all 100 steps
// of the cosine schedule: the sizes of shared/bench/reference.json with the learned denoisers
// replaced by exact ones, so the figure is the sampler and composition overhead plus the mixtures'
// own (GEMM-based) arithmetic. Each benchmark is one full sampling run (1,000 model calls).
//
//   BM_ComposedDdpm/<scalar>/threads:<n>          1 thread vs the default pool
//   BM_ComposedDdpmChunks/rows_per_chunk:<r>      the chunk size at 2 threads (SamplerOptions)
//
// Counters: samples/s, and ms per sampling run (the benchmark's Time).

#include <benchmark/benchmark.h>

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "dse/batch.hpp"
#include "dse/diffusion/composition.hpp"
#include "dse/diffusion/gaussian_score_model.hpp"
#include "dse/diffusion/noise_tape.hpp"
#include "dse/diffusion/sampler.hpp"
#include "dse/diffusion/sampling_plan.hpp"
#include "dse/error.hpp"
#include "dse/io/read_file.hpp"
#include "dse/rng.hpp"
#include "dse/thread_pool.hpp"
#include "reference_workload.hpp"

namespace {

using dse::Batch;
using dse::Index;

constexpr Index kComponents = 3;

template <class Scalar>
struct Workload {
  Index dim = workloadValue("", "horizon") * workloadValue("", "dof");
  Index batch = workloadValue("composition", "batch");
  Index models = workloadValue("composition", "models");
  dse::BetaSchedule schedule = dse::BetaSchedule::cosine(static_cast<int>(workloadValue("schedule", "train_steps")));
  dse::SamplingPlan plan = dse::makeDdpmPlan(schedule);
  dse::DynamicComposition<Scalar> composition = makeComposition();
  dse::NoiseTape<Scalar> tape{plan, batch, dim, 1};

  // Members with random means in [-1, 1] and variances in [0.05, 0.5]; uniform weights.
  dse::DynamicComposition<Scalar> makeComposition() const {
    dse::Rng rng(7);
    std::vector<dse::AnyScoreModel<Scalar>> members;
    for (Index m = 0; m < models; ++m) {
      Eigen::MatrixXd means(kComponents, dim), variances(kComponents, dim);
      for (Index k = 0; k < kComponents; ++k)
        for (Index j = 0; j < dim; ++j) {
          means(k, j) = rng.uniform(-1.0, 1.0);
          variances(k, j) = rng.uniform(0.05, 0.5);
        }
      members.emplace_back(dse::GaussianMixtureScoreModel<Scalar>(
          schedule, Eigen::VectorXd::Constant(kComponents, 1.0 / kComponents), means, variances));
    }
    return {std::move(members), Eigen::VectorXd::Constant(models, 1.0 / static_cast<double>(models))};
  }
};

template <class Scalar>
Workload<Scalar>& workload() {
  static Workload<Scalar> w;
  return w;
}

template <class Scalar>
void runSampler(benchmark::State& state, dse::SamplerOptions options) {
  Workload<Scalar>& w = workload<Scalar>();
  dse::Sampler<dse::DynamicComposition<Scalar>> sampler(w.plan, options);
  Batch<Scalar> out(w.batch, w.dim);
  sampler.sample(w.composition, w.tape, Batch<Scalar>(), out);  // warm-up: buffers and workspaces
  for (auto _ : state) {
    sampler.sample(w.composition, w.tape, Batch<Scalar>(), out);
    benchmark::DoNotOptimize(out.data());
    benchmark::ClobberMemory();
  }
  state.counters["samples/s"] =
      benchmark::Counter(static_cast<double>(state.iterations() * w.batch), benchmark::Counter::kIsRate);
  state.counters["chunks"] = static_cast<double>(options.rowChunks(w.batch).count);
  state.counters["threads"] = options.pool ? options.pool->numThreads() : dse::defaultThreadPool().numThreads();
}

template <class Scalar>
void BM_ComposedDdpm(benchmark::State& state) {
  static dse::ThreadPool single(1);
  runSampler<Scalar>(state, {.pool = state.range(0) == 1 ? &single : nullptr});
}

void BM_ComposedDdpmChunks(benchmark::State& state) {
  static dse::ThreadPool two(2);
  runSampler<float>(state, {.rows_per_chunk = state.range(0), .pool = &two});
}

}  // namespace

// range(0) = 1: one thread; 0: dse::defaultThreadPool() (DSE_NUM_THREADS, else every core).
BENCHMARK(BM_ComposedDdpm<float>)
    ->Name("BM_ComposedDdpm/float")
    ->ArgName("single")
    ->Arg(1)
    ->Arg(0)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK(BM_ComposedDdpm<double>)
    ->Name("BM_ComposedDdpm/double")
    ->ArgName("single")
    ->Arg(1)
    ->Arg(0)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK(BM_ComposedDdpmChunks)
    ->ArgName("rows_per_chunk")
    ->Arg(1)
    ->Arg(4)
    ->Arg(8)
    ->Arg(13)
    ->Arg(25)
    ->Arg(32)
    ->Arg(50)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

BENCHMARK_MAIN();
