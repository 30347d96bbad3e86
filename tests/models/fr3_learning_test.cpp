// Learning test on FR3 data: the policy-quality gate (dse/pipeline/policy_quality.hpp) on a LineX
// policy trained as the pipeline trains its priors (dse/pipeline/policy_training.hpp: the MLP on 12
// standardised DCT coefficients per joint, DDIM-10 with x0 clipped to +-4).
//
// 200 training demos; the rollouts are conditioned on the starts of 50 other demos (the floor set)
// and compared with 50 held-out demos: all three sets come from independent random streams. The gate
// must pass for the trained policy and fail both for the untrained one and for the same MLP trained
// on the raw waypoints (the identity basis), whose rollouts carry waypoint-to-waypoint noise: an
// earlier form of this test, MMD-FK alone, passed that model while its rollouts were noise.

#include <gtest/gtest.h>

#include <iostream>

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
#include "dse/pipeline/policy_quality.hpp"
#include "dse/pipeline/policy_training.hpp"

namespace {

using dse::Batch;
using dse::Index;
using Model = dse::MlpDenoiser<float>;
using Policy = dse::DiffusionPolicy<Model>;

constexpr Index kHorizon = 32, kDof = dse::kFr3Dof;

dse::TrajectoryDataset lineX(const dse::SerialChain<double>& chain, Index count, std::uint64_t seed) {
  dse::DemonstrationOptions demo;
  demo.horizon = kHorizon;
  demo.seed = seed;
  return dse::generateDemonstrations(chain, dse::fr3ReadyPose(), dse::SkillMixture::of(dse::lineSkill(dse::Axis::kX)),
                                     count, demo);
}

// One rollout from each of `starts`' initial configurations, in radians.
Batch<double> rollouts(const Policy& policy, const dse::TrajectoryDataset& starts, double clip) {
  const dse::SamplingPlan plan =
      dse::makeDdimPlan(policy.schedule(), {.num_inference_steps = 10,
                                            .spacing = dse::TimestepSpacing::kTrailing,
                                            .clip = {.enabled = true, .lower = -clip, .upper = clip}});
  const dse::NoiseTape<float> tape(plan, starts.count(), policy.actionDim(), 41);
  Batch<float> obs = starts.observations().cast<float>();
  policy.normalize(obs);
  Batch<float> out(starts.count(), policy.actionDim());
  dse::sample(policy, plan, tape, obs, out);
  return policy.decode<float>(out).cast<double>();
}

TEST(Fr3Learning, LineXPolicyPassesTheQualityGateAndNoiseFailsIt) {
  const dse::SerialChain<double> chain = dse::fr3Chain<double>();
  const dse::TrajectoryDataset train = lineX(chain, 200, 6);
  const dse::TrajectoryDataset reference = lineX(chain, 50, 60);
  const dse::TrajectoryDataset fresh = lineX(chain, 50, 61);

  const dse::BetaSchedule schedule = dse::BetaSchedule::cosine(100);
  const dse::Normalizer normalizer = dse::Normalizer::fit(dse::Normalizer::Kind::kMinMax, train.trajectories(), kDof);
  dse::PolicyTrainingOptions options;  // the pipeline's: DCT-12, 512 x 2, 3000 steps, EMA
  options.seed = 8;
  const dse::TemporalBasis dct = dse::fitTrainingBasis(options, normalizer, train.trajectories(), kHorizon);
  const Policy trained = dse::trainPolicy(train, normalizer, dct, schedule, options);
  dse::Rng init(7);
  const Policy untrained(Model(trained.model().architecture(), init), schedule, normalizer, kHorizon, kDof, dct);
  dse::PolicyTrainingOptions flat_options = options;
  flat_options.basis = dse::TemporalBasis::Kind::kIdentity;
  const Policy flat =
      dse::trainPolicy(train, normalizer, dse::TemporalBasis::identity(kHorizon), schedule, flat_options);

  const Batch<double> floor = fresh.trajectories();
  const dse::PolicyQuality good =
      dse::assessPolicyQuality(chain, rollouts(trained, fresh, 4.0), reference.trajectories(), &floor);
  const dse::PolicyQuality none =
      dse::assessPolicyQuality(chain, rollouts(untrained, fresh, 4.0), reference.trajectories(), &floor);
  // The flat model in its own units: min-max normalised waypoints, clipped to [-1, 1].
  const dse::PolicyQuality noisy =
      dse::assessPolicyQuality(chain, rollouts(flat, fresh, 1.0), reference.trajectories(), &floor);
  std::cout << "FR3 LineX, 50 rollouts vs 50 held-out demos (gamma " << good.gamma << " 1/m^2)\n  DCT-12 MLP: " << good
            << "\n  untrained:  " << none << "\n  flat MLP:   " << noisy << "\n";
  RecordProperty("roughness_ratio", std::to_string(good.roughness_ratio));
  RecordProperty("p_value", std::to_string(good.p_value));

  // The floor: an independent set of the skill is smooth, close and not rejected.
  EXPECT_GT(good.p_value_floor, 0.05);
  EXPECT_LT(good.path_error_floor, 1e-3);
  EXPECT_TRUE(good.passes()) << good;
  EXPECT_LT(good.path_error, 0.01);  // m; measured 3 mm
  EXPECT_FALSE(none.passes()) << none;
  EXPECT_LT(none.p_value, 0.01);
  EXPECT_FALSE(noisy.passes()) << noisy;
  EXPECT_GT(noisy.roughness_ratio, 30.0);
}

}  // namespace
