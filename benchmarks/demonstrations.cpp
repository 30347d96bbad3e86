// Generating demonstrations: 1,000 FR3 trajectories of horizon 32 (the workload's horizon) by DLS
// IK tracking, on the default pool and on one thread.
#include <benchmark/benchmark.h>

#include "dse/kinematics/fr3.hpp"
#include "dse/motion/demonstration_generator.hpp"
#include "dse/motion/skill_library.hpp"

namespace {

void generate(benchmark::State& state, dse::ThreadPool& pool) {
  const auto chain = dse::fr3Chain<double>();
  const auto skill = dse::SkillMixture::of(dse::spiralXSkill());
  dse::DemonstrationOptions options;
  options.horizon = 32;
  const dse::Index count = state.range(0);
  for (auto _ : state) {
    auto demos = dse::generateDemonstrations(chain, dse::fr3ReadyPose(), skill, count, options, nullptr, &pool);
    benchmark::DoNotOptimize(demos.trajectories().data());
    ++options.seed;
  }
  state.SetItemsProcessed(state.iterations() * count);
  state.counters["threads"] = pool.numThreads();
}

void BM_GenerateDemonstrations(benchmark::State& state) { generate(state, dse::defaultThreadPool()); }
void BM_GenerateDemonstrationsOneThread(benchmark::State& state) {
  static dse::ThreadPool one(1);
  generate(state, one);
}

BENCHMARK(BM_GenerateDemonstrations)->Arg(1000)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_GenerateDemonstrationsOneThread)->Arg(1000)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
