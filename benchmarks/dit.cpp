// The DiT denoiser at its default size (hidden 128, depth 4, 4 heads, MLP ratio 4) on the shapes of
// shared/bench/reference.json (horizon 32, dof 7, observation 7, float32, cosine schedule T = 100):
// one forward call and one noiseVjp at the composition batch (50), and one DDPM training step at
// the training batch (256, Adam 1e-3), each on 1 and 2 threads. The model is first trained for a
// few dozen steps on synthetic point-to-point motions, so that the timings see non-zero
// modulations instead of the zero initialisation. benchmarks/compare/torch_dit_reference.py
// measures the same three figures in PyTorch.

#include <benchmark/benchmark.h>

#include <algorithm>
#include <cstdio>
#include <vector>

#include "denoiser_benchmarks.hpp"
#include "dse/batch.hpp"
#include "dse/diffusion/noise_schedule.hpp"
#include "dse/models/dit_denoiser.hpp"
#include "dse/rng.hpp"
#include "dse/training/ddpm_trainer.hpp"

namespace {

using dse::Batch;
using dse::Index;

// The sizes of shared/bench/reference.json (horizon, dof, obs_dim, composition.batch,
// training.batch, schedule.train_steps).
constexpr Index kHorizon = 32, kDof = 7, kObsDim = 7, kSampleBatch = 50, kTrainBatch = 256;
constexpr int kTrainSteps = 100;

struct Workload : dse_bench::DenoiserData {
  using Model = dse::DitDenoiser<float>;
  dse::DitArchitecture architecture{kHorizon, kDof, kObsDim};

  // Minimum-jerk motions between random configurations in [-0.8, 0.8]:
  // q(s) = q0 + (q1 - q0)(10 s^3 - 15 s^4 + 6 s^5), s = k / (H - 1); the observation is q0.
  Workload() : DenoiserData{dse::BetaSchedule::cosine(kTrainSteps), {}, {}} {
    const Index n = 2048;
    trajectories.resize(n, kHorizon * kDof);
    observations.resize(n, kDof);
    dse::Rng rng(2024);
    for (Index i = 0; i < n; ++i)
      for (Index j = 0; j < kDof; ++j) {
        const double q0 = rng.uniform(-0.8, 0.8), q1 = rng.uniform(-0.8, 0.8);
        for (Index k = 0; k < kHorizon; ++k) {
          const double s = static_cast<double>(k) / static_cast<double>(kHorizon - 1);
          trajectories(i, k * kDof + j) = q0 + (q1 - q0) * s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
        }
        observations(i, j) = q0;
      }
  }

  // The DiT after a short training run (Adam at a constant 1e-3, batch 256), trained once per process.
  const Model& trained() {
    static const Model model = [this] {
      dse::Rng init(1);
      Model m(architecture, init);
      dse::DdpmTrainerOptions options;
      options.steps = 20;
      options.batch_size = kTrainBatch;
      options.learning_rate = 1e-3;
      options.min_learning_rate = 1e-3;  // constant, as the PyTorch counterpart
      options.seed = 3;
      dse::DdpmTrainer trainer(m, schedule, trajectories, observations, options);
      const dse::TrainingSummary summary = trainer.train();
      std::fprintf(stderr, "setup: %lld training steps in %.1f s, last loss %.4f (%lld parameters)\n", summary.steps,
                   summary.seconds, summary.final_loss, static_cast<long long>(m.numParameters()));
      return m;
    }();
    return model;
  }

  [[nodiscard]] Index actionDim() const { return architecture.actionDim(); }

  // 2 x the multiply-adds of one forward call's matrix products: per token the embedding, qkv,
  // projection, MLP and output; per sample and block the attention (2 H^2 C) and the modulation.
  double forwardFlops(Index rows) const {
    const auto& a = architecture;
    const double c = static_cast<double>(a.hidden), r = static_cast<double>(a.mlpWidth());
    const double h = static_cast<double>(a.horizon), d = static_cast<double>(a.dof);
    const double per_token = 2.0 * d * c + static_cast<double>(a.depth) * (4.0 * c * c + 2.0 * r * c);
    const double per_sample = static_cast<double>(a.depth) * (2.0 * h * h * c + 6.0 * c * c) + 2.0 * c * c;
    return 2.0 * static_cast<double>(rows) * (h * per_token + per_sample);
  }
  // Forward, backward to the activations and to the weights: three times the forward products.
  double trainingFlops(Index rows) const { return 3.0 * forwardFlops(rows); }
};

Workload& workload() {
  static Workload w;
  return w;
}

void BM_DitForward(benchmark::State& state) { dse_bench::forwardBenchmark(state, workload()); }
void BM_DitNoiseVjp(benchmark::State& state) { dse_bench::noiseVjpBenchmark(state, workload()); }
void BM_DitTrainingStep(benchmark::State& state) { dse_bench::trainingStepBenchmark(state, workload()); }

void referenceArgs(benchmark::internal::Benchmark* b, Index batch) {
  b->ArgNames({"batch", "threads"});
  for (const int threads : {1, 2}) b->Args({batch, threads});
  // On a shared machine the fastest repetition is the one least disturbed by other work.
  b->UseRealTime()->Unit(benchmark::kMillisecond)->ComputeStatistics("min", [](const std::vector<double>& v) {
    return *std::min_element(v.begin(), v.end());
  });
}

BENCHMARK(BM_DitForward)->Apply([](benchmark::internal::Benchmark* b) { referenceArgs(b, kSampleBatch); });
BENCHMARK(BM_DitNoiseVjp)->Apply([](benchmark::internal::Benchmark* b) { referenceArgs(b, kSampleBatch); });
BENCHMARK(BM_DitTrainingStep)->Apply([](benchmark::internal::Benchmark* b) { referenceArgs(b, kTrainBatch); });

}  // namespace

BENCHMARK_MAIN();
