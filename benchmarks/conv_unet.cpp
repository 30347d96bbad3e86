// The 1-D convolutional U-Net (64 channels, 2 levels, kernel 5, 8 groups, embedding 64) on the
// shapes of shared/bench/reference.json (horizon 32, dof 7, observation 7, float32, cosine schedule
// T = 100): one forward call and one noiseVjp at the composition batch (50), and one DDPM training
// step at the training batch (256, Adam 1e-3), each on 1 and 2 threads. Beside it, in the same run,
// the forward call of the pipeline's MLP (width 512, depth 2, dse/pipeline/policy_training.hpp), so
// that the two can be compared as a ratio measured on one machine at one time. Both models are
// first trained briefly on synthetic smooth trajectories (reference.json: not a random
// initialisation). On a shared machine run with --benchmark_repetitions=5 and read the minima.

#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <vector>

#include "denoiser_benchmarks.hpp"
#include "dse/batch.hpp"
#include "dse/diffusion/noise_schedule.hpp"
#include "dse/models/conv_unet_denoiser.hpp"
#include "dse/models/mlp_denoiser.hpp"
#include "dse/rng.hpp"
#include "dse/training/ddpm_trainer.hpp"
#include "reference_workload.hpp"

namespace {

using dse::Batch;
using dse::Index;

// The data both models train on: smooth joint motions q_j(k) = c_j + a_j sin(2 pi f_j k / (H - 1)
// + phi_j), the observation being the first waypoint (as benchmarks/mlp.cpp).
struct SmoothData : dse_bench::DenoiserData {
  Index horizon = workloadValue("", "horizon"), dof = workloadValue("", "dof");
  Index obs_dim = workloadValue("", "obs_dim");
  Index sample_batch = workloadValue("composition", "batch");
  Index train_batch = workloadValue("training", "batch");

  SmoothData()
      : DenoiserData{dse::BetaSchedule::cosine(static_cast<int>(workloadValue("schedule", "train_steps"))), {}, {}} {
    const Index n = 4096;
    trajectories.resize(n, horizon * dof);
    observations.resize(n, dof);
    dse::Rng rng(2024);
    for (Index i = 0; i < n; ++i)
      for (Index j = 0; j < dof; ++j) {
        const double c = rng.uniform(-0.8, 0.8), a = rng.uniform(0.05, 0.4), f = rng.uniform(0.25, 1.0),
                     phi = rng.uniform(0.0, 2.0 * std::numbers::pi);
        for (Index k = 0; k < horizon; ++k) {
          const double s = static_cast<double>(k) / static_cast<double>(horizon - 1);
          trajectories(i, k * dof + j) = c + a * std::sin(2.0 * std::numbers::pi * f * s + phi);
        }
        observations(i, j) = trajectories(i, j);
      }
  }

  // `model` after `steps` Adam steps (1e-3, batch `batch`), reported on stderr.
  template <class Model>
  void train(Model& model, int steps, Index batch, const char* name) const {
    dse::DdpmTrainerOptions options;
    options.steps = steps;
    options.batch_size = batch;
    options.learning_rate = 1e-3;
    options.seed = 3;
    dse::DdpmTrainer trainer(model, schedule, trajectories, observations, options);
    const dse::TrainingSummary summary = trainer.train();
    std::fprintf(stderr, "setup: %s, %lld parameters, %lld training steps in %.1f s, smoothed loss %.4f\n", name,
                 static_cast<long long>(model.numParameters()), summary.steps, summary.seconds, summary.smoothed_loss);
  }
};

struct UnetWorkload : SmoothData {
  using Model = dse::ConvUnetDenoiser<float>;
  dse::ConvUnetArchitecture architecture{horizon, dof, obs_dim};

  // A short run at batch 128: enough to move the FiLM layers and norms off their initial values.
  const Model& trained() {
    static const Model model = [this] {
      dse::Rng init(1);
      Model m(architecture, init);
      train(m, 40, 128, "conv U-Net");
      return m;
    }();
    return model;
  }

  [[nodiscard]] Index actionDim() const { return architecture.actionDim(); }

  // 2 x the multiply-adds of one forward call's matrix products: per position the convolutions
  // (k cin cout each, 3 C^2 / 2 per input position for Down, 4 C^2 for Up's two phases), per sample
  // the FiLM layers, once the time MLP.
  double forwardFlops(Index rows) const {
    const auto& a = architecture;
    const auto k = static_cast<double>(a.kernel_size), g = static_cast<double>(a.conditionDim());
    const auto block = [&](Index cin, Index cout, Index length) {
      const double i = static_cast<double>(cin), o = static_cast<double>(cout);
      return static_cast<double>(length) * (k * i * o + k * o * o + (cin != cout ? i * o : 0.0)) + 2.0 * o * g;
    };
    double per_sample = 0.0;
    for (Index l = 0; l < a.levels; ++l) {
      const Index c = a.levelChannels(l), h = a.levelLength(l);
      per_sample += block(l == 0 ? a.dof : a.levelChannels(l - 1), c, h) + block(c, c, h);
      if (l + 1 < a.levels) per_sample += static_cast<double>(h / 2) * 3.0 * static_cast<double>(c * c);
    }
    const Index deepest = a.levelChannels(a.levels - 1);
    per_sample += 2.0 * block(deepest, deepest, a.levelLength(a.levels - 1));
    for (Index l = a.levels - 1; l >= 1; --l) {
      const Index c = a.levelChannels(l - 1), h = a.levelLength(l);
      per_sample += block(2 * a.levelChannels(l), c, h) + block(c, c, h) +
                    static_cast<double>(h) * 4.0 * static_cast<double>(c * c);
    }
    const auto c0 = static_cast<double>(a.channels);
    per_sample += static_cast<double>(a.horizon) * (k * c0 * c0 + c0 * static_cast<double>(a.dof));
    const double time = 8.0 * static_cast<double>(a.time_embedding * a.time_embedding);
    return 2.0 * (static_cast<double>(rows) * per_sample + time);
  }
  // Forward, backward to the activations and to the weights: three times the forward products.
  double trainingFlops(Index rows) const { return 3.0 * forwardFlops(rows); }
};

struct MlpWorkload : SmoothData {
  using Model = dse::MlpDenoiser<float>;
  dse::MlpArchitecture architecture{horizon * dof, obs_dim, 512, 2, 64};

  const Model& trained() {
    static const Model model = [this] {
      dse::Rng init(1);
      Model m(architecture, init);
      train(m, 300, train_batch, "MLP 512 x 2");
      return m;
    }();
    return model;
  }

  [[nodiscard]] Index actionDim() const { return architecture.action_dim; }
  double forwardFlops(Index rows) const {
    double macs = 0.0;
    for (Index l = 0; l < architecture.numLayers(); ++l)
      macs += static_cast<double>(architecture.layerInputs(l) * architecture.layerOutputs(l));
    return 2.0 * static_cast<double>(rows) * macs;
  }
  double trainingFlops(Index rows) const { return 3.0 * forwardFlops(rows); }
};

UnetWorkload& unet() {
  static UnetWorkload w;
  return w;
}
MlpWorkload& mlp() {
  static MlpWorkload w;
  return w;
}

void BM_ConvUnetForward(benchmark::State& state) { dse_bench::forwardBenchmark(state, unet()); }
void BM_ConvUnetNoiseVjp(benchmark::State& state) { dse_bench::noiseVjpBenchmark(state, unet()); }
void BM_ConvUnetTrainingStep(benchmark::State& state) { dse_bench::trainingStepBenchmark(state, unet()); }
void BM_Mlp512x2Forward(benchmark::State& state) { dse_bench::forwardBenchmark(state, mlp()); }

void referenceArgs(benchmark::internal::Benchmark* b, Index batch) {
  b->ArgNames({"batch", "threads"});
  for (const int threads : {1, 2}) b->Args({batch, threads});
  // On a shared machine the fastest repetition is the one least disturbed by other work.
  b->UseRealTime()->Unit(benchmark::kMicrosecond)->ComputeStatistics("min", [](const std::vector<double>& v) {
    return *std::min_element(v.begin(), v.end());
  });
}

void sampleArgs(benchmark::internal::Benchmark* b) { referenceArgs(b, unet().sample_batch); }
void trainArgs(benchmark::internal::Benchmark* b) { referenceArgs(b, unet().train_batch); }

BENCHMARK(BM_Mlp512x2Forward)->Apply(sampleArgs);
BENCHMARK(BM_ConvUnetForward)->Apply(sampleArgs);
BENCHMARK(BM_ConvUnetNoiseVjp)->Apply(sampleArgs);
BENCHMARK(BM_ConvUnetTrainingStep)->Apply(trainArgs);

}  // namespace

BENCHMARK_MAIN();
