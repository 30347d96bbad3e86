// The weight search at the pinned workload (../shared/bench/reference.json): 10 reference MLPs
// (float32, width 256, depth 3, embedding 64) composed over 32 x 7 FR3 trajectories, DDPM with the
// cosine schedule T = 100 (fixed_small, 100 steps), 50 composed samples against 15 demonstrations,
// MMD-FK with the RQ kernel, gamma = 500, 6 control points.
//
// Measured: one objective evaluation, one exact gradient (adjoint through the sampler), one
// central-difference gradient (2(N+1) + 1 evaluations), and a whole multi-start search.
// The models are trained briefly in the set-up (reference.json: untrained models distort every
// figure): DSE_BENCH_TRAIN_STEPS steps each (default 150), on generated demonstrations of the nine
// base skills and SpiralX.
#include <benchmark/benchmark.h>

#include <cstdio>
#include <cstdlib>
#include <memory>
#include <vector>

#include "dse/ceres/weight_search.hpp"
#include "dse/diffusion/sampling_plan.hpp"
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

struct Workload {
  dse::SerialChain<double> chain = dse::fr3Chain<double>();
  std::unique_ptr<Objective> objective;
  Eigen::VectorXd weights = Eigen::VectorXd::Constant(kModels, 1.0 / kModels);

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
      dse::MlpArchitecture arch;
      arch.action_dim = kHorizon * kDof;
      arch.observation_dim = kDof;
      dse::Rng rng(m);
      dse::MlpDenoiser<float> model(arch, rng);
      dse::DdpmTrainerOptions train;
      train.steps = train_steps;
      train.seed = m;
      dse::DdpmTrainer<dse::MlpDenoiser<float>> trainer(model, schedule, x, obs, train);
      trainer.train();
      setup.members.emplace_back(std::move(model));
    }
    dse::Batch<double> demos = data.back().trajectories();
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
    objective = std::make_unique<Objective>(std::move(setup), chain,
                                            dse::MmdFkObjective<Kernel>(kernel, demo_features.positions));
  }
};

Workload& workload() {
  static Workload w;
  return w;
}

void BM_Objective(benchmark::State& state) {
  Workload& w = workload();
  for (auto _ : state) benchmark::DoNotOptimize(w.objective->value(w.weights));
}

void BM_ExactGradient(benchmark::State& state) {
  Workload& w = workload();
  Eigen::VectorXd g;
  for (auto _ : state) benchmark::DoNotOptimize(w.objective->valueAndGradient(w.weights, g));
}

void BM_CentralDifferenceGradient(benchmark::State& state) {
  Workload& w = workload();
  Eigen::VectorXd g;
  for (auto _ : state) benchmark::DoNotOptimize(w.objective->centralDifferenceGradient(w.weights, g));
}

void search(benchmark::State& state, dse::WeightGradient mode) {
  Workload& w = workload();
  dse::WeightSearchOptions options;
  options.starts = 4;
  options.restarts = 0;
  options.max_iterations = 10;
  options.gradient = mode;
  long evaluations = 0;
  double cost = 0;
  for (auto _ : state) {
    const dse::WeightSearchResult result = dse::searchWeights(*w.objective, options);
    evaluations = result.evaluations;
    cost = result.cost;
  }
  state.counters["evaluations"] = static_cast<double>(evaluations);
  state.counters["mmd_fk"] = cost;
}
void BM_WeightSearchExact(benchmark::State& state) { search(state, dse::WeightGradient::kExact); }
void BM_WeightSearchCentralDifference(benchmark::State& state) {
  search(state, dse::WeightGradient::kCentralDifference);
}

BENCHMARK(BM_Objective)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_ExactGradient)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_CentralDifferenceGradient)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(2);
BENCHMARK(BM_WeightSearchExact)->Unit(benchmark::kSecond)->UseRealTime()->Iterations(1);
BENCHMARK(BM_WeightSearchCentralDifference)->Unit(benchmark::kSecond)->UseRealTime()->Iterations(1);

}  // namespace

BENCHMARK_MAIN();
