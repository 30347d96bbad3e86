// Learning test on FR3 data (issue #6): an MLP denoiser, trained by DDPM on generated LineX
// demonstrations, samples trajectories whose MMD-FK to held-out LineX demonstrations is close to the
// demos' own spread.
//
// The statistic is the BIASED V-statistic MMD^2_b (dse/mmd/mmd.hpp), and the baseline compares two
// sets of demonstrations of the same size as the compared sets (50 vs 50). MMD^2_u between two
// samples of one distribution averages 0 and is negative about half the time, so "at most 3x the
// demo-vs-demo value" would be meaningless with it; MMD^2_b carries a positive bias of about
// (E k(x, x) - E k(x, x')) (1/m + 1/n), the same for both comparisons at equal set sizes, so the
// ratio is about 1 for a policy that reproduces the demonstrations' distribution.
//
// Horizon 32 (the benchmark workload's) and the pipeline's MLP (width 512, depth 2, lr 3e-3;
// dse/pipeline/policy_training.hpp): the reference MLP of the benchmarks (width 256, depth 3) has a
// hidden layer barely wider than its 224 outputs and needs far longer than a test may run
// (measured: ratio 9.3 after 3000 steps at lr 1e-3); this one gets there in 2000 steps.
// Sampling clips x0_hat to the min-max normalised range [-1, 1] (LeRobot's clip_sample): the cosine
// schedule's last beta is 0.999, so the first DDPM step multiplies the model's error at t = 99 by
// sqrt(abar_98 / abar_99) ~ 32, and unclipped samples of a briefly trained MLP run off to |q| ~ 1e3 rad.

#include <gtest/gtest.h>

#include <chrono>
#include <iostream>
#include <numeric>
#include <vector>

#include "dse/data/normalizer.hpp"
#include "dse/diffusion/noise_schedule.hpp"
#include "dse/diffusion/noise_tape.hpp"
#include "dse/diffusion/sampler.hpp"
#include "dse/diffusion/sampling_plan.hpp"
#include "dse/kinematics/fr3.hpp"
#include "dse/mmd/fk_features.hpp"
#include "dse/mmd/fk_kernel.hpp"
#include "dse/mmd/median_heuristic.hpp"
#include "dse/mmd/mmd.hpp"
#include "dse/mmd/rational_quadratic_kernel.hpp"
#include "dse/models/diffusion_policy.hpp"
#include "dse/models/mlp_denoiser.hpp"
#include "dse/motion/demonstration_generator.hpp"
#include "dse/motion/skill_library.hpp"
#include "dse/training/ddpm_trainer.hpp"

namespace {

using dse::Batch;
using dse::Index;
using Model = dse::MlpDenoiser<float>;
using Policy = dse::DiffusionPolicy<Model>;
using Kernel = dse::RationalQuadraticKernel<double>;

constexpr Index kHorizon = 32, kDof = dse::kFr3Dof, kTrainDemos = 200, kHeldOut = 50;

double secondsSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

std::vector<Index> range(Index first, Index count) {
  std::vector<Index> indices(static_cast<std::size_t>(count));
  std::iota(indices.begin(), indices.end(), first);
  return indices;
}

// kHeldOut trajectories of `policy`, one from each held-out demo's initial configuration, in radians.
Batch<double> rollouts(const Policy& policy, const dse::TrajectoryDataset& held_out) {
  const dse::SamplingPlan plan =
      dse::makeDdpmPlan(policy.schedule(), {.clip = {.enabled = true, .lower = -1.0, .upper = 1.0}});
  const dse::NoiseTape<float> tape(plan, held_out.count(), policy.actionDim(), 41);
  Batch<float> obs = held_out.observations().cast<float>();
  policy.normalize(obs);
  Batch<float> out(held_out.count(), policy.actionDim());
  dse::sample(policy, plan, tape, obs, out);
  policy.denormalize(out);
  return out.cast<double>();
}

TEST(Fr3Learning, LineXPolicyMatchesHeldOutDemosInMmdFk) {
  const auto start = std::chrono::steady_clock::now();
  const dse::SerialChain<double> chain = dse::fr3Chain<double>();
  dse::DemonstrationOptions demo;
  demo.horizon = kHorizon;
  demo.seed = 6;
  const dse::TrajectoryDataset all = dse::generateDemonstrations(
      chain, dse::fr3ReadyPose(), dse::SkillMixture::of(dse::lineSkill(dse::Axis::kX)), kTrainDemos + kHeldOut, demo);
  const dse::TrajectoryDataset train = all.select(range(0, kTrainDemos));
  const dse::TrajectoryDataset held_out = all.select(range(kTrainDemos, kHeldOut));
  const double demo_seconds = secondsSince(start);

  // Width 512, depth 2, embedding 64, float, conditioned on the normalised initial configuration.
  const dse::BetaSchedule schedule = dse::BetaSchedule::cosine(100);
  const dse::Normalizer normalizer = dse::Normalizer::fit(dse::Normalizer::Kind::kMinMax, train.trajectories(), kDof);
  Batch<double> x = train.trajectories();
  normalizer.normalize<double>(x);
  const Batch<double> obs = x.leftCols(kDof);
  const dse::MlpArchitecture arch{kHorizon * kDof, kDof, 512, 2, 64};
  dse::Rng init(7);
  const Model untrained(arch, init);
  Model model = untrained;
  dse::DdpmTrainerOptions options;
  options.steps = 2000;
  options.batch_size = 256;
  options.learning_rate = 3e-3;
  options.warmup_steps = 100;
  options.min_learning_rate = 1e-5;
  options.seed = 8;
  dse::DdpmTrainer<Model> trainer(model, schedule, x, obs, options);
  const dse::TrainingSummary summary = trainer.train();

  const auto sample_start = std::chrono::steady_clock::now();
  const Batch<double> samples = rollouts(Policy(model, schedule, normalizer, kHorizon, kDof), held_out);
  const Batch<double> untrained_samples = rollouts(Policy(untrained, schedule, normalizer, kHorizon, kDof), held_out);
  const double sample_seconds = secondsSince(sample_start);

  // gamma by the median heuristic on the held-out set; the baseline compares as many training
  // demos with the held-out ones as there are samples.
  const dse::FkFeatures held_out_features = dse::computeFkFeatures(chain, held_out.trajectories(), kHorizon);
  const dse::FkFeatures demo_features =
      dse::computeFkFeatures(chain, train.trajectories().topRows(kHeldOut), kHorizon);
  const double gamma = dse::medianHeuristicGamma(dse::medianSquaredDistance(held_out_features));
  const dse::FkKernel<Kernel> kernel(Kernel(gamma), held_out_features);
  const auto mmdToHeldOut = [&](const Batch<double>& trajectories) {
    const dse::FkFeatures f = dse::computeFkFeatures(chain, trajectories, kHorizon);
    return dse::mmdSquaredBiased(kernel, f.positions, held_out_features.positions);
  };
  const double baseline = dse::mmdSquaredBiased(kernel, demo_features.positions, held_out_features.positions);
  const double ratio = mmdToHeldOut(samples) / baseline;
  const double untrained_ratio = mmdToHeldOut(untrained_samples) / baseline;

  std::cout << "FR3 LineX: " << train.count() << " + " << held_out.count() << " demos in " << demo_seconds
            << " s; " << summary.steps << " training steps in " << summary.seconds << " s (smoothed loss "
            << summary.smoothed_loss << "); 2 x " << kHeldOut << " rollouts in " << sample_seconds
            << " s\n  gamma " << gamma << " 1/m^2, MMD^2_b demos vs held-out " << baseline << ", samples / demos "
            << ratio << ", untrained / demos " << untrained_ratio << "\n";
  RecordProperty("mmd_ratio", std::to_string(ratio));
  RecordProperty("untrained_mmd_ratio", std::to_string(untrained_ratio));
  RecordProperty("training_seconds", std::to_string(summary.seconds));

  EXPECT_GT(baseline, 0.0);
  EXPECT_LE(ratio, 3.0);  // measured 2.24
  // The untrained model's samples share nothing with the demos: its ratio is near the ceiling
  // (1/m + mean K(y, y')) / baseline ~ 12 of samples far from everything (measured 11.1).
  EXPECT_GT(untrained_ratio, 8.0);
}

}  // namespace
