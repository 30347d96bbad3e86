#pragma once
// The benchmark bodies every denoiser shares: one forward call, one noiseVjp and one DDPM training
// step, each on state.range(0) rows and state.range(1) threads. A model's benchmark file states
// only its model and its workload; a Workload provides
//
//   using Model                              the denoiser
//   const Model& trained()                   the model after its short set-up training run
//   BetaSchedule schedule                    the training schedule
//   Batch<double> trajectories, observations the (normalised-range) synthetic training data
//   Index actionDim() const
//   double forwardFlops(Index rows) const    matrix-product FLOP of one forward call
//   double trainingFlops(Index rows) const   of one training step
//
// and derives noisyBatch() from DenoiserData below.

#include <benchmark/benchmark.h>

#include <cmath>

#include "dse/batch.hpp"
#include "dse/diffusion/noise_schedule.hpp"
#include "dse/rng.hpp"
#include "dse/thread_pool.hpp"
#include "dse/training/ddpm_trainer.hpp"

namespace dse_bench {

using dse::Batch;
using dse::Index;

// The training data of a workload and the noisy inputs drawn from it.
struct DenoiserData {
  dse::BetaSchedule schedule;
  Batch<double> trajectories, observations;

  // Noisy actions at step t drawn like the training inputs, and their observations.
  void noisyBatch(Index rows, int t, Batch<float>& a_t, Batch<float>& obs) const {
    dse::Rng rng(99);
    const double ab = schedule.alphaBar(t);
    a_t.resize(rows, trajectories.cols());
    obs.resize(rows, observations.cols());
    for (Index i = 0; i < rows; ++i) {
      for (Index c = 0; c < a_t.cols(); ++c)
        a_t(i, c) = static_cast<float>(std::sqrt(ab) * trajectories(i, c) + std::sqrt(1.0 - ab) * rng.normal());
      obs.row(i) = observations.row(i).cast<float>();
    }
  }
};

inline void setThreads(benchmark::State& state) { dse::setNumThreads(static_cast<int>(state.range(1))); }

// The diffusion step every call is timed at.
inline constexpr int kBenchmarkStep = 50;

template <class Workload>
void forwardBenchmark(benchmark::State& state, Workload& w) {
  const typename Workload::Model& model = w.trained();
  setThreads(state);
  const Index rows = state.range(0);
  Batch<float> a_t, obs, eps(rows, w.actionDim());
  w.noisyBatch(rows, kBenchmarkStep, a_t, obs);
  typename Workload::Model::Workspace ws;
  model.predictNoise(a_t, kBenchmarkStep, obs, eps, ws);
  for (auto _ : state) {
    model.predictNoise(a_t, kBenchmarkStep, obs, eps, ws);
    benchmark::DoNotOptimize(eps.data());
    benchmark::ClobberMemory();
  }
  state.counters["GFLOP/s"] =
      benchmark::Counter(w.forwardFlops(rows) * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
  state.counters["MFLOP"] = w.forwardFlops(rows) * 1e-6;
}

template <class Workload>
void noiseVjpBenchmark(benchmark::State& state, Workload& w) {
  const typename Workload::Model& model = w.trained();
  setThreads(state);
  const Index rows = state.range(0);
  Batch<float> a_t, obs, grad(rows, w.actionDim());
  w.noisyBatch(rows, kBenchmarkStep, a_t, obs);
  const Batch<float> cotangent = a_t.reverse();
  typename Workload::Model::Workspace ws;
  model.noiseVjp(a_t, kBenchmarkStep, obs, cotangent, grad, ws);
  for (auto _ : state) {
    model.noiseVjp(a_t, kBenchmarkStep, obs, cotangent, grad, ws);
    benchmark::DoNotOptimize(grad.data());
    benchmark::ClobberMemory();
  }
}

// One DDPM step (Adam 1e-3) of a copy of the trained model, the trainer set up outside the timing.
template <class Workload>
void trainingStepBenchmark(benchmark::State& state, Workload& w) {
  typename Workload::Model model = w.trained();
  setThreads(state);
  dse::DdpmTrainerOptions options;
  options.steps = 1 << 30;
  options.batch_size = state.range(0);
  options.learning_rate = 1e-3;
  options.seed = 11;
  dse::DdpmTrainer trainer(model, w.schedule, w.trajectories, w.observations, options);
  trainer.step();
  for (auto _ : state) benchmark::DoNotOptimize(trainer.step());
  state.counters["GFLOP/s"] =
      benchmark::Counter(w.trainingFlops(state.range(0)) * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
  state.counters["MFLOP"] = w.trainingFlops(state.range(0)) * 1e-6;
}

}  // namespace dse_bench
