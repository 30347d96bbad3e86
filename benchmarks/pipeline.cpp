// The few-shot pipeline's own shapes (dse/pipeline/policy_training.hpp and few_shot_experiment.hpp
// defaults), the workload benchmarks/compare/torch_pipeline_reference.py measures in PyTorch and
// benchmarks/compare/side_by_side.sh tabulates against it:
//
//   member     MlpDenoiser<float>, 12 DCT coefficients x 7 FR3 joints (84) + embedding 64 + obs 7
//              = 155 inputs, width 512, depth 2, output 84
//   sampling   DDIM-10 (trailing), x0 clipped to +-4, cosine schedule T = 100
//   composed   11 members (N = 10 priors + the few-shot member) at batch 50: one weight-search
//              objective's rollouts; BM_PipelineReplan the same at batch 1 on one thread
//   training   one DdpmTrainer step at batch 256 with the pipeline's clipping, EMA and schedule
//   MMD-FK     value and gradient in the joints: 50 rollouts of 32 waypoints against 15 demos
//   Scaling    the fused composition's sampling run over members, batch, horizon and threads
//   FmaPeak    the FP32 FMA rate of this machine, the denominator of every fraction of peak
//   ReadBandwidth  the rate 1 or 2 threads stream a buffer of range(0) MB: what a batch-1 call
//              that streams its weights from L3 (or memory) can reach
//
// --flush_denormals (this binary's own flag) sets FTZ and DAZ before any pool is made (threads
// inherit the floating-point environment), so a run with and one without show whether subnormal
// numbers matter.
// Every benchmark counts the FLOPs it executes (counter "GFLOP", and "GFLOP/s"): where dse folds
// a term shared by all rows (the time embedding, the fused composition's observation term) into a
// bias, the folded products are counted once, not per row. The member weights are PyTorch-style
// initialisations: with x0 clipped the samples stay bounded, so the timing does not depend on the
// values (no subnormals: the activations stay near the unit range).

#include <benchmark/benchmark.h>

#if defined(__SSE__)
#include <immintrin.h>
#endif

#include <array>
#include <cstdint>
#include <string_view>
#include <vector>

#include "dse/batch.hpp"
#include "dse/diffusion/any_score_model.hpp"
#include "dse/diffusion/composition.hpp"
#include "dse/diffusion/noise_schedule.hpp"
#include "dse/diffusion/noise_tape.hpp"
#include "dse/diffusion/sampler.hpp"
#include "dse/diffusion/sampling_plan.hpp"
#include "dse/kinematics/fr3.hpp"
#include "dse/mmd/fk_features.hpp"
#include "dse/mmd/fk_kernel.hpp"
#include "dse/mmd/mmd.hpp"
#include "dse/mmd/rational_quadratic_kernel.hpp"
#include "dse/models/fused_mlp_composition.hpp"
#include "dse/models/mlp_denoiser.hpp"
#include "dse/rng.hpp"
#include "dse/thread_pool.hpp"
#include "dse/training/ddpm_trainer.hpp"

namespace {

using dse::Batch;
using dse::Index;
using Model = dse::MlpDenoiser<float>;

constexpr Index kDof = 7, kCoefficients = 12, kHorizon = 32;
constexpr Index kMembers = 11, kRollouts = 50, kTrainBatch = 256, kDemos = 15;
constexpr int kTrainSteps = 100, kInferenceSteps = 10;
constexpr double kClip = 4.0, kGamma = 500.0;

const dse::MlpArchitecture& architecture() {
  static const dse::MlpArchitecture arch{kCoefficients * kDof, kDof, 512, 2, 64};
  return arch;
}

const dse::BetaSchedule& schedule() {
  static const dse::BetaSchedule s = dse::BetaSchedule::cosine(kTrainSteps);
  return s;
}

dse::SamplingPlan pipelinePlan() {
  return dse::makeDdimPlan(schedule(), {.num_inference_steps = kInferenceSteps,
                                        .spacing = dse::TimestepSpacing::kTrailing,
                                        .clip = {true, -kClip, kClip}});
}

std::vector<Model> members(Index count) {
  std::vector<Model> out;
  for (Index i = 0; i < count; ++i) {
    dse::Rng rng(300, static_cast<std::uint64_t>(i));
    out.emplace_back(architecture(), rng);
  }
  return out;
}

Eigen::VectorXd equalWeights(Index count) { return Eigen::VectorXd::Constant(count, 1.0 / static_cast<double>(count)); }

// The forms a composition runs in: members one by one (what the weight search samples), fused into
// one network with float or half weights, or with bfloat16 products (what a deployed policy runs).
using Unfused = dse::DynamicComposition<float>;
using Fused = dse::FusedMlpComposition<float>;
using FusedHalf = dse::FusedMlpComposition<float, Eigen::half>;
using FusedBf16 = dse::FusedMlpComposition<float, Eigen::bfloat16>;

template <class Composition>
Composition composed(Index count) {
  std::vector<Model> models = members(count);
  if constexpr (std::is_same_v<Composition, Unfused>) {
    std::vector<dse::AnyScoreModel<float>> any(std::make_move_iterator(models.begin()),
                                               std::make_move_iterator(models.end()));
    return Composition(std::move(any), equalWeights(count));
  } else {
    return Composition(models, equalWeights(count));
  }
}

// Executed matrix-product FLOPs of one sampling run of `count` members at `rows` rows. Unfused:
// per member and call the first layer on [a_t, obs] (the embedding term folded into the bias, one
// 64 x W product a call), then the hidden and output layers. Fused: the first layer on a_t alone
// (the observation term once a run, the embedding term once per step), the hidden layers per
// member, one output product over all members.
template <class Composition>
double samplingFlops(Index count, Index rows) {
  const auto& a = architecture();
  const double w = static_cast<double>(a.width), act = static_cast<double>(a.action_dim),
               obs = static_cast<double>(a.observation_dim), emb = static_cast<double>(a.time_embedding),
               hidden = static_cast<double>(a.depth - 1) * w * w, r = static_cast<double>(rows),
               m = static_cast<double>(count), steps = kInferenceSteps;
  if constexpr (std::is_same_v<Composition, Unfused>)
    return steps * m * (2.0 * r * ((act + obs) * w + hidden + w * act) + 2.0 * emb * w);
  return steps * (2.0 * r * m * (act * w + hidden + w * act) + 2.0 * m * emb * w) + 2.0 * r * m * obs * w;
}

Batch<float> observations(Index rows) {
  Batch<float> obs(rows, kDof);
  dse::Rng rng(301);
  for (Index k = 0; k < obs.size(); ++k) obs.data()[k] = static_cast<float>(rng.uniform(-1.0, 1.0));
  return obs;
}

template <class Composition>
void timeSampling(benchmark::State& state, const Composition& composition, Index rows, dse::ThreadPool& pool) {
  dse::Sampler<Composition> sampler(pipelinePlan(), {.pool = &pool});
  const dse::NoiseTape<float> tape(sampler.plan(), rows, architecture().action_dim, 7);
  const Batch<float> obs = observations(rows);
  Batch<float> out(rows, architecture().action_dim);
  sampler.sample(composition, tape, obs, out);
  for (auto _ : state) {
    sampler.sample(composition, tape, obs, out);
    benchmark::DoNotOptimize(out.data());
    benchmark::ClobberMemory();
  }
  const double flops = samplingFlops<Composition>(composition.numMembers(), rows);
  state.counters["GFLOP"] = flops * 1e-9;
  state.counters["GFLOP/s"] = benchmark::Counter(flops * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
  state.counters["members"] = static_cast<double>(composition.numMembers());
  state.counters["max_abs_sample"] = static_cast<double>(out.cwiseAbs().maxCoeff());
  if constexpr (requires { composition.forwardBytes(); }) {
    const double bytes = static_cast<double>(composition.forwardBytes());
    state.counters["weight_MB"] = bytes * 1e-6;
    state.counters["weight_GB/s"] =
        benchmark::Counter(bytes * kInferenceSteps * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
  }
}

// One weight-search objective's rollouts: 11 members at batch 50 on range(0) threads.
template <class Composition>
void BM_PipelineComposed(benchmark::State& state) {
  const Composition composition = composed<Composition>(kMembers);
  dse::ThreadPool pool(static_cast<int>(state.range(0)));
  timeSampling(state, composition, kRollouts, pool);
}

// Replanning: range(0) members at batch 1 on range(1) threads.
template <class Composition>
void BM_PipelineReplan(benchmark::State& state) {
  const Composition composition = composed<Composition>(state.range(0));
  dse::ThreadPool pool(static_cast<int>(state.range(1)));
  timeSampling(state, composition, 1, pool);
}

// Scaling: range = (members, batch, horizon, threads), the fused composition's DDIM-10 run. At
// horizon 32 the members are the pipeline's (12 DCT coefficients a joint: 84 actions); since that
// size does not depend on the horizon, other horizons use the identity basis (7 H actions, the
// reference workload's form), so that the cost follows the horizon.
void BM_PipelineScaling(benchmark::State& state) {
  const Index count = state.range(0), rows = state.range(1), horizon = state.range(2);
  const Index actions = horizon == kHorizon ? kCoefficients * kDof : horizon * kDof;
  const dse::MlpArchitecture arch{actions, kDof, 512, 2, 64};
  std::vector<Model> models;
  for (Index i = 0; i < count; ++i) {
    dse::Rng rng(300, static_cast<std::uint64_t>(i));
    models.emplace_back(arch, rng);
  }
  const Fused composition(models, equalWeights(count));
  dse::ThreadPool pool(static_cast<int>(state.range(3)));
  dse::Sampler<Fused> sampler(pipelinePlan(), {.pool = &pool});
  const dse::NoiseTape<float> tape(sampler.plan(), rows, actions, 7);
  const Batch<float> obs = observations(rows);
  Batch<float> out(rows, actions);
  sampler.sample(composition, tape, obs, out);
  for (auto _ : state) {
    sampler.sample(composition, tape, obs, out);
    benchmark::DoNotOptimize(out.data());
    benchmark::ClobberMemory();
  }
  const double w = 512.0, a = static_cast<double>(actions), m = static_cast<double>(count),
               r = static_cast<double>(rows);
  const double flops =
      kInferenceSteps * (2.0 * r * m * (a * w + w * w + w * a) + 2.0 * m * 64.0 * w) + 2.0 * r * m * 7.0 * w;
  state.counters["GFLOP"] = flops * 1e-9;
  state.counters["GFLOP/s"] = benchmark::Counter(flops * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}

void scalingArgs(benchmark::internal::Benchmark* b) {
  b->ArgNames({"members", "batch", "horizon", "threads"});
  for (const int threads : {1, 2}) {
    for (const int members : {1, 2, 5, 11, 20, 50}) b->Args({members, kRollouts, kHorizon, threads});
    for (const int batch : {1, 8, 256}) b->Args({kMembers, batch, kHorizon, threads});
    for (const int horizon : {16, 64, 128}) b->Args({kMembers, kRollouts, horizon, threads});
  }
  b->UseRealTime()->Unit(benchmark::kMillisecond);
}

// One training step of one member at the pipeline's options, batch `rows` on `threads` threads.
// The data are smooth model-space coefficients near the unit range (standardised DCT
// coefficients); FLOPs as executed: the forward pass, every layer's weight gradient, and the input
// gradients of the layers after the first (the embedding is multiplied per row here: rows have
// their own t).
void runTrainingStep(benchmark::State& state, Index rows, int threads, bool bf16 = false) {
  const auto& a = architecture();
  const Index n = 4096;
  Batch<double> x(n, a.action_dim), obs(n, kDof);
  dse::Rng rng(302);
  for (Index i = 0; i < n; ++i) {
    for (Index c = 0; c < a.action_dim; ++c) x(i, c) = rng.normal() / static_cast<double>(1 + c / kDof);
    for (Index j = 0; j < kDof; ++j) obs(i, j) = rng.uniform(-1.0, 1.0);
  }
  dse::Rng init(303);
  Model model(a, init);
  model.setBfloat16TrainingProducts(bf16);
  dse::ThreadPool pool(threads);
  dse::DdpmTrainerOptions o;
  o.steps = 1 << 30;
  o.batch_size = rows;
  o.learning_rate = 3e-3;
  o.min_learning_rate = 3e-4;
  o.warmup_steps = 300;
  o.clip_norm = 1.0;
  o.ema_decay = 0.999;
  o.seed = 11;
  o.pool = &pool;
  dse::DdpmTrainer trainer(model, schedule(), x, obs, o);
  for (int warm = 0; warm < 20; ++warm) (void)trainer.step();
  for (auto _ : state) benchmark::DoNotOptimize(trainer.step());
  const double w = static_cast<double>(a.width), in = static_cast<double>(a.inputDim()),
               out = static_cast<double>(a.action_dim), hidden = static_cast<double>(a.depth - 1) * w * w,
               forward = in * w + hidden + w * out;
  const double flops = 2.0 * static_cast<double>(rows) * (2.0 * forward + hidden + w * out);
  state.counters["GFLOP"] = flops * 1e-9;
  state.counters["GFLOP/s"] = benchmark::Counter(flops * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}

// The priors' step: batch 256 on range(0) threads.
void BM_PipelineTrainingStep(benchmark::State& state) {
  runTrainingStep(state, kTrainBatch, static_cast<int>(state.range(0)));
}

// A few-shot cell's fine-tuning step: batch 64 (dse::FineTuneOptions; its own rate and EMA do not
// change the work) on range(0) threads: one, as the cell runs one training per core, or two, as its
// last fine-tune would on its own.
void BM_PipelineFineTuneStep(benchmark::State& state) { runTrainingStep(state, 64, static_cast<int>(state.range(0))); }

// The same two steps with bfloat16 training products (dse::PolicyTrainingOptions::bfloat16_products;
// FLOPs as the float step's).
void BM_PipelineTrainingStepBf16(benchmark::State& state) {
  runTrainingStep(state, kTrainBatch, static_cast<int>(state.range(0)), true);
}
void BM_PipelineFineTuneStepBf16(benchmark::State& state) {
  runTrainingStep(state, 64, static_cast<int>(state.range(0)), true);
}

// MMD^2_u-FK of 50 rollouts against 15 demos and its gradient in the rollouts' joints, as
// dse.MmdFk.value_and_gradient computes it: the FR3's control points of every waypoint, the
// objective's value and feature gradient, and the gradient carried back through each waypoint's
// control-point Jacobians (rows shared by the pool's threads), on range(0) threads, in double.
void BM_PipelineMmdFk(benchmark::State& state) {
  using Chain = dse::SerialChain<double>;
  const Chain chain = dse::fr3Chain();
  const int threads = static_cast<int>(state.range(0));
  dse::setNumThreads(threads);
  const auto trajectories = [&](Index count, std::uint64_t seed) {
    dse::Rng rng(seed);
    const Eigen::VectorXd ready = dse::fr3ReadyPose();
    Batch<double> q(count, kHorizon * kDof);
    for (Index r = 0; r < count; ++r)
      for (Index j = 0; j < kDof; ++j) {
        const double start = ready[j] + 0.2 * rng.normal(), rate = 0.3 * rng.normal();
        for (Index k = 0; k < kHorizon; ++k)
          q(r, k * kDof + j) = start + rate * static_cast<double>(k) / static_cast<double>(kHorizon - 1);
      }
    return q;
  };
  const Batch<double> demos = trajectories(kDemos, 2), samples = trajectories(kRollouts, 1);
  using Kernel = dse::RationalQuadraticKernel<double>;
  const dse::FkFeatures demo_features = dse::computeFkFeatures(chain, demos, kHorizon);
  const dse::MmdFkObjective<Kernel> objective(dse::FkKernel<Kernel>(Kernel(kGamma), demo_features),
                                              demo_features.positions);
  dse::FkFeatures features;
  dse::FkFeatureWorkspace<Chain> fk_workspace(chain);
  dse::MmdFkObjective<Kernel>::Workspace mmd_workspace;
  Batch<double> grad_features, grad;
  const auto evaluate = [&] {
    dse::computeFkFeatures(chain, samples, kHorizon, features, fk_workspace);
    grad_features.resize(features.positions.rows(), features.positions.cols());
    const double value = objective.valueAndGradient(features.positions, grad_features, mmd_workspace);
    dse::pullBackFkGradient(chain, samples, kHorizon, grad_features, grad, fk_workspace);
    return value;
  };
  evaluate();
  for (auto _ : state) {
    benchmark::DoNotOptimize(evaluate());
    benchmark::ClobberMemory();
  }
  state.counters["control_points"] = static_cast<double>(chain.numControlPoints());
}

// The FP32 FMA rate: 16 independent accumulators of the widest vector the build targets (enough
// to cover the FMA latency on two pipes), each thread of a range(0)-thread pool on its own
// registers. 2 FLOP per lane per FMA.
void BM_FmaPeak(benchmark::State& state) {
  const int threads = static_cast<int>(state.range(0));
  dse::ThreadPool pool(threads);
  constexpr long kIterations = 1 << 22;
#if defined(__AVX512F__)
  using V = __m512;
  constexpr int kLanes = 16;
  const auto fma = [](V a, V b, V c) { return _mm512_fmadd_ps(a, b, c); };
  const auto splat = [](float x) { return _mm512_set1_ps(x); };
  const auto sum = [](V v) { return _mm512_reduce_add_ps(v); };
  state.SetLabel("AVX-512, 16 lanes");
#elif defined(__AVX2__) && defined(__FMA__)
  using V = __m256;
  constexpr int kLanes = 8;
  const auto fma = [](V a, V b, V c) { return _mm256_fmadd_ps(a, b, c); };
  const auto splat = [](float x) { return _mm256_set1_ps(x); };
  const auto sum = [](V v) {
    alignas(32) float f[8];
    _mm256_store_ps(f, v);
    return f[0] + f[1] + f[2] + f[3] + f[4] + f[5] + f[6] + f[7];
  };
  state.SetLabel("AVX2, 8 lanes");
#else
  using V = float;
  constexpr int kLanes = 1;
  const auto fma = [](V a, V b, V c) { return a * b + c; };
  const auto splat = [](float x) { return x; };
  const auto sum = [](V v) { return v; };
  state.SetLabel("scalar");
#endif
  std::vector<float> sink(static_cast<std::size_t>(threads));
  const auto run = [&] {
    pool.parallelFor(
        threads,
        [&](Index t, int) {
          V acc[16];  // a plain array: std::array<__m512> drops the type's alignment attribute
          for (int i = 0; i < 16; ++i) acc[i] = splat(0.001f * static_cast<float>(i + 1));
          const V a = splat(0.999999f), b = splat(1e-7f);
          for (long it = 0; it < kIterations; ++it)
            for (V& v : acc) v = fma(v, a, b);
          float s = 0.0f;
          for (const V& v : acc) s += sum(v);
          sink[static_cast<std::size_t>(t)] = s;
        },
        dse::TaskSchedule::kContiguous);
  };
  run();
  for (auto _ : state) {
    run();
    benchmark::DoNotOptimize(sink.data());
  }
  const double flops = 2.0 * kLanes * 16.0 * static_cast<double>(kIterations) * threads;
  state.counters["GFLOP/s"] = benchmark::Counter(flops * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}

#if defined(__AVX512BF16__)
// The bfloat16 product rate (vdpbf16ps: 16 lanes, each two multiply-adds, 4 FLOP per lane per
// instruction), measured as BM_FmaPeak, whose harness this repeats (through one helper that took
// the chains as a lambda, both peaks read lower): what the bfloat16-product figures are a fraction
// of.
void BM_Bf16Peak(benchmark::State& state) {
  const int threads = static_cast<int>(state.range(0));
  dse::ThreadPool pool(threads);
  constexpr long kIterations = 1 << 22;
  std::vector<float> sink(static_cast<std::size_t>(threads));
  const auto run = [&] {
    pool.parallelFor(
        threads,
        [&](Index t, int) {
          __m512 acc[16];
          for (int i = 0; i < 16; ++i) acc[i] = _mm512_set1_ps(0.001f * static_cast<float>(i + 1));
          const __m512bh a = reinterpret_cast<__m512bh>(_mm512_set1_epi16(0x3f80));  // 1.0
          const __m512bh b = reinterpret_cast<__m512bh>(_mm512_set1_epi16(0x3380));  // 2^-24
          for (long it = 0; it < kIterations; ++it)
            for (__m512& v : acc) v = _mm512_dpbf16_ps(v, a, b);
          float s = 0.0f;
          for (const __m512& v : acc) s += _mm512_reduce_add_ps(v);
          sink[static_cast<std::size_t>(t)] = s;
        },
        dse::TaskSchedule::kContiguous);
  };
  run();
  for (auto _ : state) {
    run();
    benchmark::DoNotOptimize(sink.data());
  }
  const double flops = 4.0 * 16.0 * 16.0 * static_cast<double>(kIterations) * threads;
  state.counters["GFLOP/s"] = benchmark::Counter(flops * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}
#endif

// range(1) threads reading range(0) MB of floats again and again, each its own contiguous share,
// summed into 8 independent vector accumulators (so that the adds' latency does not bound the
// loads): the buffer is the size of a fused composition's weights (L3) or larger than L3 (memory).
// With two threads it is the rate a batch-1 call that splits its members between the cores can
// reach.
void BM_ReadBandwidth(benchmark::State& state) {
  const Index floats = state.range(0) * 1000 * 1000 / 4;
  const int threads = static_cast<int>(state.range(1));
  dse::ThreadPool pool(threads);
  const Eigen::VectorXf buffer = Eigen::VectorXf::Random(floats);
#if defined(__AVX512F__)
  constexpr Index kLanes = 16;
  using V = __m512;
  const auto load = [](const float* p) { return _mm512_loadu_ps(p); };
  const auto add = [](V a, V b) { return _mm512_add_ps(a, b); };
  const auto zero = [] { return _mm512_setzero_ps(); };
  const auto total = [](V v) { return _mm512_reduce_add_ps(v); };
#else
  constexpr Index kLanes = 1;
  using V = float;
  const auto load = [](const float* p) { return *p; };
  const auto add = [](V a, V b) { return a + b; };
  const auto zero = [] { return 0.0f; };
  const auto total = [](V v) { return v; };
#endif
  constexpr Index kStep = 8 * kLanes;
  const Index per_thread = floats / threads - (floats / threads) % kStep;
  std::vector<float> sums(static_cast<std::size_t>(threads));
  const auto pass = [&] {
    pool.parallelFor(
        threads,
        [&](Index t, int) {
          const float* data = buffer.data() + t * per_thread;
          V acc[8];
          for (V& v : acc) v = zero();
          for (Index i = 0; i < per_thread; i += kStep)
            for (Index j = 0; j < 8; ++j) acc[j] = add(acc[j], load(data + i + j * kLanes));
          float sum = 0.0f;
          for (const V& v : acc) sum += total(v);
          sums[static_cast<std::size_t>(t)] += sum;
        },
        dse::TaskSchedule::kContiguous);
  };
  pass();
  for (auto _ : state) {
    pass();
    benchmark::DoNotOptimize(sums.data());
  }
  state.counters["GB/s"] = benchmark::Counter(static_cast<double>(per_thread * threads) * 4e-9,
                                              benchmark::Counter::kIsIterationInvariantRate);
}

void threadsArg(benchmark::internal::Benchmark* b) { b->ArgNames({"threads"})->Arg(1)->Arg(2)->UseRealTime(); }

}  // namespace

BENCHMARK(BM_FmaPeak)->Apply(threadsArg)->Unit(benchmark::kMillisecond);
#if defined(__AVX512BF16__)
BENCHMARK(BM_Bf16Peak)->Apply(threadsArg)->Unit(benchmark::kMillisecond);
#endif
BENCHMARK_TEMPLATE(BM_PipelineComposed, Unfused)->Apply(threadsArg)->Unit(benchmark::kMillisecond);
BENCHMARK_TEMPLATE(BM_PipelineComposed, Fused)->Apply(threadsArg)->Unit(benchmark::kMillisecond);
BENCHMARK_TEMPLATE(BM_PipelineComposed, FusedBf16)->Apply(threadsArg)->Unit(benchmark::kMillisecond);
BENCHMARK_TEMPLATE(BM_PipelineReplan, Unfused)
    ->ArgNames({"members", "threads"})
    ->ArgsProduct({{10, 11}, {1, 2}})
    ->UseRealTime()
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_TEMPLATE(BM_PipelineReplan, Fused)
    ->ArgNames({"members", "threads"})
    ->ArgsProduct({{10, 11}, {1, 2}})
    ->UseRealTime()
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_TEMPLATE(BM_PipelineReplan, FusedHalf)
    ->ArgNames({"members", "threads"})
    ->ArgsProduct({{10, 11}, {1, 2}})
    ->UseRealTime()
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_TEMPLATE(BM_PipelineReplan, FusedBf16)
    ->ArgNames({"members", "threads"})
    ->ArgsProduct({{10, 11}, {1, 2}})
    ->UseRealTime()
    ->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_PipelineScaling)->Apply(scalingArgs);
BENCHMARK(BM_PipelineTrainingStep)->Apply(threadsArg)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_PipelineFineTuneStep)->Apply(threadsArg)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_PipelineTrainingStepBf16)->Apply(threadsArg)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_PipelineFineTuneStepBf16)->Apply(threadsArg)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_PipelineMmdFk)->Apply(threadsArg)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_ReadBandwidth)
    ->ArgNames({"MB", "threads"})
    ->ArgsProduct({{16, 512}, {1, 2}})
    ->UseRealTime()
    ->Unit(benchmark::kMillisecond);

int main(int argc, char** argv) {
  std::vector<char*> args;
  bool flush = false;
  for (int i = 0; i < argc; ++i) {
    if (std::string_view(argv[i]) == "--flush_denormals") {
      flush = true;
    } else {
      args.push_back(argv[i]);
    }
  }
#if defined(__SSE__)
  if (flush) _mm_setcsr(_mm_getcsr() | 0x8040);  // FTZ (bit 15) and DAZ (bit 6)
#endif
  benchmark::AddCustomContext("flush_denormals", flush ? "true" : "false");
  int count = static_cast<int>(args.size());
  benchmark::Initialize(&count, args.data());
  if (benchmark::ReportUnrecognizedArguments(count, args.data())) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
