// The weight search at the pinned workload (../shared/bench/reference.json): 10 reference MLPs
// (float32, width 256, depth 3, embedding 64) composed over 32 x 7 FR3 trajectories, DDPM with the
// cosine schedule T = 100 (fixed_small, 100 steps), 50 composed samples against 15 demonstrations,
// MMD-FK with the RQ kernel, gamma = 500, 6 control points.
//
// Measured: one objective evaluation, one exact gradient (adjoint through the sampler; also with
// the members' linearizations off, so that the reverse pass runs every forward pass again), one
// central-difference gradient (2(N+1) + 1 evaluations), and a whole multi-start search.
// The models are trained briefly in the set-up (reference.json: untrained models distort every
// figure): DSE_BENCH_TRAIN_STEPS steps each (default 150), on generated demonstrations of the nine
// base skills and SpiralX.
//
// DSE_BENCH_EXPORT=DIR writes the workload to DIR/workload.npz before the benchmarks run, so that
// benchmarks/compare/slsqp_reference.py rebuilds the identical objective in PyTorch: the members'
// parameters, the demonstrations (joint space), the observations, the normaliser, the noise tape,
// the sampling plan, gamma, the FR3 chain and its control points, the 4 starts of the search and
// f at uniform weights. BM_WeightSearchExact then also writes its result to DIR/cpp_search.npz.
#include <benchmark/benchmark.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "dse/ceres/weight_search.hpp"
#include "dse/diffusion/noise_tape.hpp"
#include "dse/diffusion/sampling_plan.hpp"
#include "dse/io/npz.hpp"
#include "dse/kinematics/fr3.hpp"
#include "dse/mmd/rational_quadratic_kernel.hpp"
#include "dse/models/mlp_denoiser.hpp"
#include "dse/motion/demonstration_generator.hpp"
#include "dse/motion/skill_library.hpp"
#include "dse/search/composed_mmd_objective.hpp"
#include "dse/training/ddpm_trainer.hpp"

namespace {

using Kernel = dse::RationalQuadraticKernel<double>;
using Objective = dse::ComposedMmdObjective<float, dse::SerialChain<double>, Kernel>;

constexpr dse::Index kHorizon = 32, kDof = 7, kModels = 10, kSamples = 50, kDemos = 15;
constexpr double kGamma = 500.0;

// The options of the whole-search benchmarks, and of the starts the export hands to SLSQP.
dse::WeightSearchOptions searchOptions(dse::WeightGradient mode) {
  dse::WeightSearchOptions options;
  options.starts = 4;
  options.restarts = 0;
  options.max_iterations = 10;
  options.gradient = mode;
  return options;
}

// DSE_BENCH_EXPORT, or empty.
std::filesystem::path exportDirectory() {
  const char* dir = std::getenv("DSE_BENCH_EXPORT");
  return dir != nullptr ? std::filesystem::path(dir) : std::filesystem::path();
}

struct Workload {
  dse::SerialChain<double> chain = dse::fr3Chain<double>();
  std::unique_ptr<Objective> objective;
  std::unique_ptr<Objective> recomputing;  // linearize_members = false
  Eigen::VectorXd weights = Eigen::VectorXd::Constant(kModels, 1.0 / kModels);
  // What the export needs beyond the objective (AnyScoreModel hides the members' parameters).
  dse::MlpArchitecture architecture;
  std::vector<dse::Vector<float>> parameters;
  dse::Batch<double> demos;

  Workload() {
    const char* env = std::getenv("DSE_BENCH_TRAIN_STEPS");
    const int train_steps = env ? std::atoi(env) : 150;
    const dse::BetaSchedule schedule = dse::BetaSchedule::cosine(100);
    std::vector<dse::Skill> skills = dse::baseSkills();
    skills.push_back(dse::spiralXSkill());
    dse::DemonstrationOptions demo_options;
    demo_options.horizon = kHorizon;
    std::vector<dse::TrajectoryDataset> data;
    for (std::size_t i = 0; i < skills.size(); ++i) {
      demo_options.seed = 100 + i;
      data.push_back(dse::generateDemonstrations(chain, dse::fr3ReadyPose(), dse::SkillMixture::of(skills[i]),
                                                 i + 1 == skills.size() ? kDemos : 200, demo_options));
    }
    dse::Batch<double> all(0, kHorizon * kDof);
    for (const auto& d : data) {
      all.conservativeResize(all.rows() + d.count(), Eigen::NoChange);
      all.bottomRows(d.count()) = d.trajectories();
    }
    const dse::Normalizer normalizer = dse::Normalizer::fit(dse::Normalizer::Kind::kMinMax, all, kDof);

    dse::ComposedSamplingSetup<float> setup;
    for (int m = 0; m < kModels; ++m) {
      dse::Batch<double> x = data[static_cast<std::size_t>(m % 9)].trajectories();
      normalizer.normalize<double>(x);
      const dse::Batch<double> obs = x.leftCols(kDof);
      dse::MlpArchitecture& arch = architecture;
      arch.action_dim = kHorizon * kDof;
      arch.observation_dim = kDof;
      dse::Rng rng(m);
      dse::MlpDenoiser<float> model(arch, rng);
      dse::DdpmTrainerOptions train;
      train.steps = train_steps;
      train.seed = m;
      dse::DdpmTrainer<dse::MlpDenoiser<float>> trainer(model, schedule, x, obs, train);
      trainer.train();
      parameters.push_back(model.parameters());
      setup.members.emplace_back(std::move(model));
    }
    demos = data.back().trajectories();
    setup.plan = dse::makeDdpmPlan(schedule);
    setup.normalizer = normalizer;
    setup.horizon = kHorizon;
    dse::Batch<double> obs(kSamples, kDof);
    for (dse::Index i = 0; i < kSamples; ++i) obs.row(i) = demos.row(i % kDemos).leftCols(kDof);
    normalizer.normalize<double>(obs);
    setup.observations = obs.cast<float>();
    setup.seed = 7;
    const dse::FkFeatures demo_features = dse::computeFkFeatures(chain, demos, kHorizon);
    dse::FkKernel<Kernel> kernel(Kernel(kGamma), demo_features);
    dse::ComposedSamplingSetup<float> recomputing_setup = setup;
    recomputing_setup.linearize_members = false;
    objective = std::make_unique<Objective>(std::move(setup), chain,
                                            dse::MmdFkObjective<Kernel>(kernel, demo_features.positions));
    recomputing = std::make_unique<Objective>(std::move(recomputing_setup), chain,
                                              dse::MmdFkObjective<Kernel>(kernel, demo_features.positions));
  }
};

Workload& workload() {
  static Workload w;
  return w;
}

// DIR/workload.npz (see the header comment). Arrays are float32 where the sampler is float32
// (parameters, observations, noise), float64 elsewhere; trajectories are (count, horizon, dof).
void exportWorkload(const std::filesystem::path& dir) {
  Workload& w = workload();
  Objective& f = *w.objective;
  const dse::ComposedSamplingSetup<float>& setup = f.setup();
  const dse::Index D = kHorizon * kDof, K = setup.plan.numSteps();
  dse::NpzArchive npz;
  const auto column = [](const Eigen::VectorXd& v) { return dse::NpyArray::fromMatrix(v, {v.size()}); };
  const auto scalar = [](double x) { return dse::NpyArray::scalar(x); };

  const std::vector<std::int64_t> hyper = w.architecture.hyperParameters();
  Eigen::VectorXd architecture(static_cast<dse::Index>(hyper.size()));
  for (std::size_t i = 0; i < hyper.size(); ++i)
    architecture[static_cast<dse::Index>(i)] = static_cast<double>(hyper[i]);
  npz.add("architecture", column(architecture));  // action_dim, observation_dim, width, depth, time_embedding
  dse::Batch<float> params(kModels, w.parameters.front().size());
  for (int m = 0; m < kModels; ++m) params.row(m) = w.parameters[static_cast<std::size_t>(m)].transpose();
  npz.add("parameters", dse::NpyArray::fromMatrix(params));  // (models, P): each model's W_l, b_l in order
  npz.add("demos", dse::NpyArray::fromMatrix(w.demos, {w.demos.rows(), kHorizon, kDof}));
  npz.add("observations", dse::NpyArray::fromMatrix(setup.observations));  // normalised, float32
  npz.add("normalizer_shift", column(setup.normalizer.shift()));
  npz.add("normalizer_scale", column(setup.normalizer.scale()));

  // The tape the objective draws from its seed (NoiseTape is a function of plan, shape and seed).
  const dse::NoiseTape<float> tape(setup.plan, kSamples, D, setup.seed);
  npz.add("initial_noise", dse::NpyArray::fromMatrix(tape.initial()));
  dse::Batch<float> step_noise = dse::Batch<float>::Zero(K * kSamples, D);  // zeros where a step draws none
  for (dse::Index k = 0; k < K; ++k)
    if (tape.hasStepNoise(k)) step_noise.middleRows(k * kSamples, kSamples) = tape.stepNoise(k);
  npz.add("step_noise", dse::NpyArray::fromMatrix(step_noise, {K, kSamples, D}));
  Eigen::MatrixXd plan(K, 8);  // t, alpha_bar, alpha_bar_prev, coef_x0, coef_x, coef_eps, sigma, t_prev
  for (dse::Index k = 0; k < K; ++k) {
    const dse::DenoisingStep& s = setup.plan.steps[static_cast<std::size_t>(k)];
    plan.row(k) << s.t, s.alpha_bar, s.alpha_bar_prev, s.coef_x0, s.coef_x, s.coef_eps, s.sigma, s.t_prev;
  }
  npz.add("plan", dse::NpyArray::fromMatrix(plan));
  npz.add("num_train_steps", scalar(setup.plan.num_train_steps));
  npz.add("gamma", scalar(kGamma));

  // The chain: base_from_frame(i) = base_from_frame(i - 1) * joint_origins[i] * Motion_i(q_i),
  // tip = base_from_frame(n - 1) * tip_origin; control point m = frame f_m's pose applied to offset m.
  const dse::Index n = w.chain.dof(), M = w.chain.numControlPoints();
  Eigen::MatrixXd origins(n, 16), axes(n, 3), types(n, 1), frames(M, 1);
  for (dse::Index i = 0; i < n; ++i) {
    const Eigen::Matrix<double, 4, 4, Eigen::RowMajor> pose = w.chain.parentFromJoint(i).matrix();
    origins.row(i) = Eigen::Map<const Eigen::RowVectorXd>(pose.data(), 16);
    axes.row(i) = w.chain.jointAxis(i).transpose();
    types(i, 0) = static_cast<double>(w.chain.jointType(i));  // 0 revolute, 1 continuous, 2 prismatic
  }
  for (dse::Index m = 0; m < M; ++m)
    frames(m, 0) = static_cast<double>(w.chain.controlPointFrames()[static_cast<std::size_t>(m)]);
  const Eigen::Matrix<double, 4, 4, Eigen::RowMajor> tip = w.chain.parentFromTip().matrix();
  npz.add("joint_origins", dse::NpyArray::fromMatrix(origins, {n, 4, 4}));
  npz.add("joint_axes", dse::NpyArray::fromMatrix(axes));
  npz.add("joint_types", dse::NpyArray::fromMatrix(types, {n}));
  npz.add("tip_origin", dse::NpyArray::fromMatrix(Eigen::MatrixXd(tip)));
  npz.add("control_point_frames", dse::NpyArray::fromMatrix(frames, {M}));    // frame n is the tip
  const Eigen::MatrixXd offsets = w.chain.controlPointOffsets().transpose();  // (M, 3)
  npz.add("control_point_offsets", dse::NpyArray::fromMatrix(offsets));
  npz.add("control_point_weights", column(w.chain.controlPointWeights()));
  npz.add("demo_features", dse::NpyArray::fromMatrix(dse::computeFkFeatures(w.chain, w.demos, kHorizon).positions));

  // The starts of the search (evaluates f at the 10 vertices for the prior start) and f at uniform.
  const std::vector<Eigen::VectorXd> starts = dse::weightSearchStarts(f, searchOptions(dse::WeightGradient::kExact));
  Eigen::MatrixXd start_matrix(static_cast<dse::Index>(starts.size()), kModels);
  for (std::size_t s = 0; s < starts.size(); ++s) start_matrix.row(static_cast<dse::Index>(s)) = starts[s].transpose();
  npz.add("starts", dse::NpyArray::fromMatrix(start_matrix));
  npz.add("value_uniform", scalar(f.value(w.weights)));
  npz.add("samples_uniform", dse::NpyArray::fromMatrix(f.lastSamples(), {kSamples, kHorizon, kDof}));
  std::filesystem::create_directories(dir);
  dse::writeNpz(dir / "workload.npz", npz);
  std::printf("exported the workload to %s\n", (dir / "workload.npz").c_str());
}

// DIR/cpp_search.npz: the result of one whole search, for slsqp_reference.py to print beside its own.
void exportSearch(const std::filesystem::path& dir, const dse::WeightSearchResult& result) {
  dse::NpzArchive npz;
  const auto S = static_cast<dse::Index>(result.starts.size());
  Eigen::MatrixXd initial(S, kModels), weights(S, kModels), per_start(S, 4);
  std::vector<std::string> terminations;
  for (dse::Index s = 0; s < S; ++s) {
    const dse::WeightSearchStart& start = result.starts[static_cast<std::size_t>(s)];
    initial.row(s) = start.initial.transpose();
    weights.row(s) = start.weights.transpose();
    per_start.row(s) << start.initial_cost, start.cost, static_cast<double>(start.evaluations), start.iterations;
    terminations.push_back(start.termination);
  }
  npz.add("weights", dse::NpyArray::fromMatrix(result.weights, {kModels}));
  npz.add("cost", dse::NpyArray::scalar(result.cost));
  npz.add("evaluations", dse::NpyArray::scalar(static_cast<double>(result.evaluations)));
  npz.add("seconds", dse::NpyArray::scalar(result.seconds));
  npz.add("start_initial", dse::NpyArray::fromMatrix(initial));
  npz.add("start_weights", dse::NpyArray::fromMatrix(weights));
  npz.add("start_figures", dse::NpyArray::fromMatrix(per_start));  // initial cost, cost, evaluations, iterations
  npz.add("start_termination", dse::NpyArray(dse::NpyArray::Shape{S}, std::move(terminations)));
  dse::writeNpz(dir / "cpp_search.npz", npz);
}

void BM_Objective(benchmark::State& state) {
  Workload& w = workload();
  for (auto _ : state) benchmark::DoNotOptimize(w.objective->value(w.weights));
}

// The first gradient sizes the trace (154 MB of linearizations here, first touched then): it runs
// before the timed loop, as in a search, where it is one of about a hundred.
void gradient(benchmark::State& state, Objective& f) {
  const Eigen::VectorXd& w = workload().weights;
  Eigen::VectorXd g;
  f.valueAndGradient(w, g);
  for (auto _ : state) benchmark::DoNotOptimize(f.valueAndGradient(w, g));
}
void BM_ExactGradient(benchmark::State& state) { gradient(state, *workload().objective); }
void BM_ExactGradientRecomputing(benchmark::State& state) { gradient(state, *workload().recomputing); }

void BM_CentralDifferenceGradient(benchmark::State& state) {
  Workload& w = workload();
  Eigen::VectorXd g;
  for (auto _ : state) benchmark::DoNotOptimize(dse::centralDifferenceGradient(*w.objective, w.weights, g));
}

// Wall time is the benchmark's real time; the counters are those of the last search.
void search(benchmark::State& state, dse::WeightGradient mode) {
  Workload& w = workload();
  const dse::WeightSearchOptions options = searchOptions(mode);
  dse::WeightSearchResult result;
  for (auto _ : state) result = dse::searchWeights(*w.objective, options);
  state.counters["evaluations"] = static_cast<double>(result.evaluations);
  state.counters["mmd_fk"] = result.cost;
  state.counters["seconds"] = result.seconds;
  if (mode == dse::WeightGradient::kExact && !exportDirectory().empty()) exportSearch(exportDirectory(), result);
}
void BM_WeightSearchExact(benchmark::State& state) { search(state, dse::WeightGradient::kExact); }
void BM_WeightSearchCentralDifference(benchmark::State& state) {
  search(state, dse::WeightGradient::kCentralDifference);
}

BENCHMARK(BM_Objective)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_ExactGradient)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(2.0);
BENCHMARK(BM_ExactGradientRecomputing)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(2.0);
BENCHMARK(BM_CentralDifferenceGradient)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(2);
BENCHMARK(BM_WeightSearchExact)->Unit(benchmark::kSecond)->UseRealTime()->Iterations(1);
BENCHMARK(BM_WeightSearchCentralDifference)->Unit(benchmark::kSecond)->UseRealTime()->Iterations(1);

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  if (const std::filesystem::path dir = exportDirectory(); !dir.empty()) exportWorkload(dir);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
