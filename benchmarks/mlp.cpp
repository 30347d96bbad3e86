// The reference denoiser (shared/bench/reference.json, float32): one forward call and one noiseVjp
// at the composition batch, and one DDPM training step at the training batch, each on 1 and 2
// threads. The model is first trained for a few hundred steps on synthetic smooth trajectories so
// that the timings see realistic activations (reference.json: not a random initialisation).
// benchmarks/compare/torch_reference.py measures the same three figures in PyTorch. On a shared
// machine run with --benchmark_repetitions=5 and read the medians.
//
// Composed sampling: BM_ComposedReplanBatch1 is the real-time replanning latency (DDIM, batch 1);
// BM_ComposedSampling the pinned composed run, `composition.models` members at the composition batch
// over every DDPM step, which benchmarks/compare/torch_composed_reference.py measures in PyTorch
// (loop and stacked bmm). BM_EigenSgemm is sgemm 2048^3, the matrix-product rate that gives the
// run's floor (its FLOPs at that rate).

#include <benchmark/benchmark.h>

#include <cmath>
#include <cstdio>
#include <iterator>
#include <numbers>
#include <type_traits>
#include <utility>
#include <vector>

#include "denoiser_benchmarks.hpp"
#include "dse/batch.hpp"
#include "dse/diffusion/any_score_model.hpp"
#include "dse/diffusion/composition.hpp"
#include "dse/diffusion/noise_schedule.hpp"
#include "dse/diffusion/noise_tape.hpp"
#include "dse/diffusion/sampler.hpp"
#include "dse/diffusion/sampling_plan.hpp"
#include "dse/models/fused_mlp_composition.hpp"
#include "dse/models/mlp_denoiser.hpp"
#include "dse/rng.hpp"
#include "dse/training/ddpm_trainer.hpp"
#include "reference_workload.hpp"

namespace {

using dse::Batch;
using dse::Index;

struct Workload : dse_bench::DenoiserData {
  using Model = dse::MlpDenoiser<float>;
  Index horizon = workloadValue("", "horizon"), dof = workloadValue("", "dof");
  Index obs_dim = workloadValue("", "obs_dim");
  dse::MlpArchitecture architecture{horizon * dof, obs_dim, workloadValue("denoiser", "width"),
                                    workloadValue("denoiser", "depth"), workloadValue("denoiser", "time_embedding")};
  Index sample_batch = workloadValue("composition", "batch");
  Index train_batch = workloadValue("training", "batch");

  // Smooth joint motions q_j(k) = c_j + a_j sin(2 pi f_j k / (H - 1) + phi_j), the observation
  // being the first waypoint: roughly the range of normalised robot data.
  Workload()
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

  // The MLP after a short training run (Adam 1e-3, batch 256), trained once per process.
  const Model& trained() {
    static const Model model = [this] {
      dse::Rng init(1);
      Model m(architecture, init);
      dse::DdpmTrainerOptions options;
      options.steps = 300;
      options.batch_size = train_batch;
      options.learning_rate = 1e-3;
      options.seed = 3;
      dse::DdpmTrainer trainer(m, schedule, trajectories, observations, options);
      const dse::TrainingSummary summary = trainer.train();
      std::fprintf(stderr, "setup: %lld training steps in %.1f s, smoothed loss %.4f\n", summary.steps, summary.seconds,
                   summary.smoothed_loss);
      return m;
    }();
    return model;
  }

  [[nodiscard]] Index actionDim() const { return architecture.action_dim; }

  // 2 B sum_l in_l out_l: the matrix products of one call (reference.json: 26.39 MFLOP at B = 50).
  double forwardFlops(Index rows) const { return 2.0 * static_cast<double>(rows) * macs(0); }
  // Forward, weight gradients of every layer, input gradients of layers 1 .. depth.
  double trainingFlops(Index rows) const { return 2.0 * static_cast<double>(rows) * (2.0 * macs(0) + macs(1)); }
  double macs(Index first_layer) const {
    double total = 0.0;
    for (Index l = first_layer; l < architecture.numLayers(); ++l)
      total += static_cast<double>(architecture.layerInputs(l) * architecture.layerOutputs(l));
    return total;
  }
};

Workload& workload() {
  static Workload w;
  return w;
}

void BM_MlpForward(benchmark::State& state) { dse_bench::forwardBenchmark(state, workload()); }
void BM_MlpNoiseVjp(benchmark::State& state) { dse_bench::noiseVjpBenchmark(state, workload()); }
void BM_MlpTrainingStep(benchmark::State& state) { dse_bench::trainingStepBenchmark(state, workload()); }

void referenceArgs(benchmark::internal::Benchmark* b, bool train) {
  const Workload& w = workload();
  b->ArgNames({"batch", "threads"});
  for (const int threads : {1, 2}) b->Args({train ? w.train_batch : w.sample_batch, threads});
  b->UseRealTime()->Unit(benchmark::kMicrosecond);
}

// `composition.models` MLPs (num_members when >= 0): the trained one, each member's parameters
// perturbed by 1e-3 so that they differ.
std::vector<Workload::Model> memberModels(Workload& w, Index num_members = -1) {
  if (num_members < 0) num_members = workloadValue("composition", "models");
  std::vector<Workload::Model> members;
  for (Index i = 0; i < num_members; ++i) {
    Workload::Model member = w.trained();
    dse::Rng rng(100, static_cast<std::uint64_t>(i));
    dse::Vector<float> p = member.parameters();
    for (Index k = 0; k < p.size(); ++k) p[k] += static_cast<float>(1e-3 * rng.normal());
    member.setParameters(p);
    members.push_back(std::move(member));
  }
  return members;
}

// The three forms of the composed benchmarks: the members one by one (DynamicComposition, what the
// weight search samples), and fused into one network with float or half weights (what a deployed
// composed policy runs).
using Unfused = dse::DynamicComposition<float>;
using Fused = dse::FusedMlpComposition<float>;
using FusedHalf = dse::FusedMlpComposition<float, Eigen::half>;

// memberModels composed with equal weights.
template <class Composition>
Composition composedAs(Workload& w, Index num_members = -1) {
  std::vector<Workload::Model> models = memberModels(w, num_members);
  const Eigen::VectorXd weights =
      Eigen::VectorXd::Constant(static_cast<Index>(models.size()), 1.0 / static_cast<double>(models.size()));
  if constexpr (std::is_same_v<Composition, Unfused>) {
    std::vector<dse::AnyScoreModel<float>> members(std::make_move_iterator(models.begin()),
                                                   std::make_move_iterator(models.end()));
    return Composition(std::move(members), weights);
  } else {
    return Composition(models, weights);
  }
}

// Bytes of weights a model call streams, for a composition that states them.
template <class Composition>
void countWeightBytes(benchmark::State& state, const Composition& composition, double calls) {
  if constexpr (requires { composition.forwardBytes(); }) {
    const double bytes = static_cast<double>(composition.forwardBytes());
    state.counters["weight_MB"] = bytes * 1e-6;
    state.counters["weight_GB/s"] =
        benchmark::Counter(bytes * calls * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
  }
}

// The timed loop of the sampling benchmarks: one warm-up run (buffers and workspaces), then one
// sampling run per iteration, reusing the sampler.
template <class Composition>
void timeSampling(benchmark::State& state, dse::Sampler<Composition>& sampler, const Composition& composition,
                  const dse::NoiseTape<float>& tape, const Batch<float>& obs, Batch<float>& out) {
  sampler.sample(composition, tape, obs, out);
  for (auto _ : state) {
    sampler.sample(composition, tape, obs, out);
    benchmark::DoNotOptimize(out.data());
    benchmark::ClobberMemory();
  }
}

// Real-time replanning: one trajectory (batch 1) from the composition, DDIM with 10 steps, on one
// thread, one Sampler reused so that a call allocates nothing. The figure is the latency of one
// replanning call.
template <class Composition>
void BM_ComposedReplanBatch1(benchmark::State& state) {
  Workload& w = workload();
  const Composition composition = composedAs<Composition>(w);
  const Index num_members = composition.numMembers();
  const dse::SamplingPlan plan = dse::makeDdimPlan(w.schedule, {.num_inference_steps = 10});
  static dse::ThreadPool one(1);
  dse::Sampler<Composition> sampler(plan, {.pool = &one});
  const dse::NoiseTape<float> tape(plan, 1, w.actionDim(), 7);
  const Batch<float> obs = w.observations.topRows(1).cast<float>();
  Batch<float> out(1, w.actionDim());
  timeSampling(state, sampler, composition, tape, obs, out);
  state.counters["members"] = static_cast<double>(num_members);
  state.counters["model_calls"] = static_cast<double>(num_members * plan.numSteps());
  countWeightBytes(state, composition, static_cast<double>(plan.numSteps()));
  state.SetLabel(workloadSource());
}

// The pinned composed run: the composition at the composition batch, DDPM (fixed_small) over every
// training step, on state.range(0) threads (the batch's row chunks shared among them), one Sampler
// reused. GFLOP/s counts the matrix products, 2 B sum_l in_l out_l a model call (26.39 MFLOP at
// B = 50), models x steps calls: the FLOPs torch_composed_reference.py counts.
template <class Composition>
void BM_ComposedSampling(benchmark::State& state) {
  Workload& w = workload();
  const Composition composition = composedAs<Composition>(w);
  const Index num_members = composition.numMembers(), rows = w.sample_batch;
  const dse::SamplingPlan plan = dse::makeDdpmPlan(w.schedule);
  dse::ThreadPool pool(static_cast<int>(state.range(0)));
  dse::Sampler<Composition> sampler(plan, {.pool = &pool});
  const dse::NoiseTape<float> tape(plan, rows, w.actionDim(), 7);
  const Batch<float> obs = w.observations.topRows(rows).cast<float>();
  Batch<float> out(rows, w.actionDim());
  timeSampling(state, sampler, composition, tape, obs, out);
  const double flops = w.forwardFlops(rows) * static_cast<double>(num_members * plan.numSteps());
  state.counters["GFLOP/s"] = benchmark::Counter(flops * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
  state.counters["GFLOP"] = flops * 1e-9;
  state.counters["batch"] = static_cast<double>(rows);
  state.counters["members"] = static_cast<double>(num_members);
  state.counters["steps"] = static_cast<double>(plan.numSteps());
  // Near the data's range (about 1.2) when the members predict the noise well; ~1e3 means they do
  // not and the timing sees the activations of reference.json's notes.
  state.counters["max_abs_sample"] = static_cast<double>(out.cwiseAbs().maxCoeff());
  state.SetLabel(workloadSource());
}

// Scaling of the composed sampler: state.range = (members, batch, DDIM steps, threads), the
// members as in BM_ComposedSampling. Reports the time of one model call and the product rate.
void BM_ComposedScaling(benchmark::State& state) {
  Workload& w = workload();
  const Index num_members = state.range(0), rows = state.range(1);
  const Unfused composition = composedAs<Unfused>(w, num_members);
  const dse::SamplingPlan plan =
      dse::makeDdimPlan(w.schedule, {.num_inference_steps = static_cast<int>(state.range(2))});
  dse::ThreadPool pool(static_cast<int>(state.range(3)));
  dse::Sampler<dse::DynamicComposition<float>> sampler(plan, {.pool = &pool});
  const dse::NoiseTape<float> tape(plan, rows, w.actionDim(), 7);
  Batch<float> obs(rows, w.observations.cols());
  for (Index r = 0; r < rows; ++r) obs.row(r) = w.observations.row(r % w.observations.rows()).cast<float>();
  Batch<float> out(rows, w.actionDim());
  timeSampling(state, sampler, composition, tape, obs, out);
  const double calls = static_cast<double>(num_members * plan.numSteps());
  state.counters["GFLOP/s"] =
      benchmark::Counter(w.forwardFlops(rows) * calls * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
  state.counters["per_model_call"] =
      benchmark::Counter(calls, benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
}

// The few-shot pipeline's own search workload (dse/pipeline/policy_training.hpp and
// few_shot_experiment.hpp defaults): N + 1 = 11 members of the pipeline MLP (width 512, depth 2,
// embedding 64) over 12 DCT coefficients per joint of the FR3 (84 dims), observation 7, DDIM-10 with
// x0 clipping at +-4, 50 rollouts: one objective evaluation's sampling. The members are PyTorch-
// initialised (the timing does not depend on the weights' values: SiLU is floored, the clip bounds
// the samples).
void BM_PipelineComposedSampling(benchmark::State& state) {
  using Model = dse::MlpDenoiser<float>;
  const dse::MlpArchitecture arch{12 * 7, 7, 512, 2, 64};
  constexpr Index kMembers = 11, kRows = 50;
  std::vector<dse::AnyScoreModel<float>> members;
  for (Index i = 0; i < kMembers; ++i) {
    dse::Rng rng(300, static_cast<std::uint64_t>(i));
    members.emplace_back(Model(arch, rng));
  }
  const dse::DynamicComposition<float> composition(
      std::move(members), Eigen::VectorXd::Constant(kMembers, 1.0 / static_cast<double>(kMembers)));
  const dse::SamplingPlan plan =
      dse::makeDdimPlan(dse::BetaSchedule::cosine(100), {.num_inference_steps = 10, .clip = {true, -4.0, 4.0}});
  dse::ThreadPool pool(static_cast<int>(state.range(0)));
  dse::Sampler<dse::DynamicComposition<float>> sampler(plan, {.pool = &pool});
  const dse::NoiseTape<float> tape(plan, kRows, arch.actionDim(), 7);
  Batch<float> obs(kRows, 7);
  dse::Rng obs_rng(301);
  for (Index k = 0; k < obs.size(); ++k) obs.data()[k] = static_cast<float>(obs_rng.uniform(-1.0, 1.0));
  Batch<float> out(kRows, arch.actionDim());
  timeSampling(state, sampler, composition, tape, obs, out);
  double macs = 0.0;
  for (Index l = 0; l < arch.numLayers(); ++l) macs += static_cast<double>(arch.layerInputs(l) * arch.layerOutputs(l));
  const double flops = 2.0 * kRows * macs * static_cast<double>(kMembers * plan.numSteps());
  state.counters["GFLOP/s"] = benchmark::Counter(flops * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
  state.counters["GFLOP"] = flops * 1e-9;
}

void scalingArgs(benchmark::internal::Benchmark* b) {
  b->ArgNames({"members", "batch", "steps", "threads"});
  for (const int members : {1, 2, 4, 8, 16}) b->Args({members, 50, 10, 2});
  for (const int threads : {1, 2})
    for (const int batch : {1, 8, 50, 256, 1024}) b->Args({10, batch, 10, threads});
  for (const int steps : {25, 50, 100}) b->Args({10, 50, steps, 2});
  b->UseRealTime()->Unit(benchmark::kMillisecond);
}

// A sampling run on 1 and 2 threads, timed in milliseconds of wall time.
void oneAndTwoThreads(benchmark::internal::Benchmark* b) {
  b->ArgNames({"threads"})->Arg(1)->Arg(2)->UseRealTime()->Unit(benchmark::kMillisecond);
}

// sgemm n^3 in Eigen (float, column-major, C = A B by noalias()): the matrix-product rate of this
// machine, whose inverse times a run's FLOPs is its floor. Eigen threads its GEMM only with OpenMP,
// which dse does not use; so on threads > 1 the product is split into `threads` column blocks of C
// run on a dse::ThreadPool, each block a single-threaded Eigen GEMM (the way dse's own parallel
// loops share work).
void BM_EigenSgemm(benchmark::State& state) {
  const Index n = state.range(0);
  const int threads = static_cast<int>(state.range(1));
#ifdef EIGEN_HAS_OPENMP
  Eigen::setNbThreads(1);
#endif
  const Eigen::MatrixXf a = Eigen::MatrixXf::Random(n, n), b = Eigen::MatrixXf::Random(n, n);
  Eigen::MatrixXf c(n, n);
  dse::ThreadPool pool(threads);
  const auto product = [&] {
    if (threads == 1) {
      c.noalias() = a * b;
      return;
    }
    pool.parallelFor(threads, [&](Index i, int) {
      const Index begin = i * n / threads, end = (i + 1) * n / threads;
      c.middleCols(begin, end - begin).noalias() = a * b.middleCols(begin, end - begin);
    });
  };
  product();
  for (auto _ : state) {
    product();
    benchmark::DoNotOptimize(c.data());
    benchmark::ClobberMemory();
  }
  const double flops = 2.0 * static_cast<double>(n) * static_cast<double>(n) * static_cast<double>(n);
  state.counters["GFLOP/s"] = benchmark::Counter(flops * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
  state.SetLabel(threads == 1 ? "Eigen GEMM, one thread"
                              : "column blocks of single-threaded Eigen GEMMs on a dse::ThreadPool");
}

BENCHMARK(BM_MlpForward)->Apply([](benchmark::internal::Benchmark* b) { referenceArgs(b, false); });
// Smaller calls, as a sampler that splits the batch into row chunks makes them (per-row cost).
BENCHMARK(BM_MlpForward)
    ->ArgNames({"batch", "threads"})
    ->Args({8, 1})
    ->Args({25, 1})
    ->UseRealTime()
    ->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_MlpNoiseVjp)->Apply([](benchmark::internal::Benchmark* b) { referenceArgs(b, false); });
BENCHMARK(BM_MlpTrainingStep)->Apply([](benchmark::internal::Benchmark* b) { referenceArgs(b, true); });
BENCHMARK_TEMPLATE(BM_ComposedReplanBatch1, Unfused)->UseRealTime()->Unit(benchmark::kMicrosecond);
BENCHMARK_TEMPLATE(BM_ComposedReplanBatch1, Fused)->UseRealTime()->Unit(benchmark::kMicrosecond);
BENCHMARK_TEMPLATE(BM_ComposedReplanBatch1, FusedHalf)->UseRealTime()->Unit(benchmark::kMicrosecond);
BENCHMARK_TEMPLATE(BM_ComposedSampling, Unfused)->Apply(oneAndTwoThreads);
BENCHMARK_TEMPLATE(BM_ComposedSampling, Fused)->Apply(oneAndTwoThreads);
BENCHMARK_TEMPLATE(BM_ComposedSampling, FusedHalf)->Apply(oneAndTwoThreads);
BENCHMARK(BM_ComposedScaling)->Apply(scalingArgs);
BENCHMARK(BM_PipelineComposedSampling)->Apply(oneAndTwoThreads);
BENCHMARK(BM_EigenSgemm)
    ->ArgNames({"n", "threads"})
    ->Args({2048, 1})
    ->Args({2048, 2})
    ->UseRealTime()
    ->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
