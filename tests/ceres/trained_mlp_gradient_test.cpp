// The exact weight gradient through the sampler on trained networks (issue #7): three small
// reference MLPs, trained briefly on FR3 demonstrations of LineX, CircleX and LineZ, composed
// against SpiralX (= LineX + CircleX) demonstrations. Without x0 clipping f is smooth, so the
// adjoint must agree with central differences to the accuracy the differences themselves have.
#include <gtest/gtest.h>

#include <cmath>
#include <iterator>
#include <memory>
#include <vector>

#include "dse/ceres/weight_search.hpp"
#include "dse/diffusion/sampling_plan.hpp"
#include "dse/kinematics/fr3.hpp"
#include "dse/mmd/median_heuristic.hpp"
#include "dse/mmd/rational_quadratic_kernel.hpp"
#include "dse/models/mlp_denoiser.hpp"
#include "dse/motion/demonstration_generator.hpp"
#include "dse/motion/skill_library.hpp"
#include "dse/search/composed_mmd_objective.hpp"
#include "dse/training/ddpm_trainer.hpp"

namespace {

using Kernel = dse::RationalQuadraticKernel<double>;
using Objective = dse::ComposedMmdObjective<double, dse::SerialChain<double>, Kernel>;

// A short horizon and a narrow network keep training and the 2(N+1) + 1 evaluations of a central
// difference inside a few seconds; the architecture is the reference one otherwise (SiLU MLP,
// sinusoidal embedding, observation = first waypoint).
constexpr dse::Index kHorizon = 8, kDof = 7, kSamples = 32, kDemos = 12;

// Built once for the whole file: training is the expensive part and every test only reads it.
struct TrainedComposition {
  dse::SerialChain<double> chain = dse::fr3Chain<double>();
  std::unique_ptr<Objective> objective;
  std::unique_ptr<Objective> recomputing;  // the same without the members' linearizations

  TrainedComposition() {
    const dse::BetaSchedule schedule = dse::BetaSchedule::cosine(100);
    dse::DemonstrationOptions demo_options;
    demo_options.horizon = kHorizon;
    const dse::Skill skills[] = {dse::lineSkill(dse::Axis::kX), dse::circleSkill(dse::Axis::kX),
                                 dse::lineSkill(dse::Axis::kZ), dse::spiralXSkill()};
    std::vector<dse::Batch<double>> data;
    for (std::size_t i = 0; i < std::size(skills); ++i) {
      demo_options.seed = 40 + i;
      const dse::Index count = i + 1 == std::size(skills) ? kDemos : 120;
      data.push_back(
          dse::generateDemonstrations(chain, dse::fr3ReadyPose(), dse::SkillMixture::of(skills[i]), count, demo_options)
              .trajectories());
    }
    dse::Batch<double> all(0, kHorizon * kDof);
    for (const auto& d : data) {
      all.conservativeResize(all.rows() + d.rows(), Eigen::NoChange);
      all.bottomRows(d.rows()) = d;
    }
    const dse::Normalizer normalizer = dse::Normalizer::fit(dse::Normalizer::Kind::kMinMax, all, kDof);

    dse::ComposedSamplingSetup<double> setup;
    for (std::size_t m = 0; m + 1 < data.size(); ++m) {
      dse::Batch<double> x = data[m];
      normalizer.normalize<double>(x);
      const dse::Batch<double> obs = x.leftCols(kDof);
      dse::MlpArchitecture arch;
      arch.action_dim = kHorizon * kDof;
      arch.observation_dim = kDof;
      arch.width = 128;
      arch.depth = 2;
      arch.time_embedding = 16;
      dse::Rng rng(m);
      dse::MlpDenoiser<double> model(arch, rng);
      dse::DdpmTrainerOptions train;
      train.steps = 600;
      train.batch_size = 128;
      train.seed = m;
      dse::DdpmTrainer<dse::MlpDenoiser<double>> trainer(model, schedule, x, obs, train);
      trainer.train();
      setup.members.emplace_back(std::move(model));
    }
    const dse::Batch<double>& demos = data.back();
    setup.plan = dse::makeDdpmPlan(schedule, {.num_inference_steps = 20});  // fixed_small, no clipping
    setup.normalizer = normalizer;
    setup.horizon = kHorizon;
    setup.observations.resize(kSamples, kDof);
    for (dse::Index i = 0; i < kSamples; ++i) setup.observations.row(i) = demos.row(i % kDemos).leftCols(kDof);
    normalizer.normalize<double>(setup.observations);
    setup.seed = 3;
    const dse::FkFeatures demo_features = dse::computeFkFeatures(chain, demos, kHorizon);
    // The median heuristic on the pooled training data and demonstrations (gamma ~ 220): wide
    // enough that every member's samples see the demonstrations through the kernel, so f and its
    // gradient are far from flat.
    const double gamma = dse::medianHeuristicGamma(dse::computeFkFeatures(chain, all, kHorizon), demo_features);
    dse::FkKernel<Kernel> kernel(Kernel(gamma), demo_features);
    dse::ComposedSamplingSetup<double> recomputing_setup = setup;
    recomputing_setup.linearize_members = false;
    objective = std::make_unique<Objective>(std::move(setup), chain,
                                            dse::MmdFkObjective<Kernel>(kernel, demo_features.positions));
    recomputing = std::make_unique<Objective>(std::move(recomputing_setup), chain,
                                              dse::MmdFkObjective<Kernel>(kernel, demo_features.positions));
  }
};

TrainedComposition& trained() {
  static TrainedComposition composition;
  return composition;
}

// h for the central differences. Their relative error is truncation, ~ h^2 |f'''| / (6 |f'|),
// plus rounding, ~ eps_f / (h |f'|), with eps_f the rounding noise of one evaluation of f (20
// sampler steps of three networks, FK and a U-statistic; here |f| ~ 0.2 and |f'| ~ 0.2). Measured
// on this objective at both points below, the error of the difference gradient falls as h^2 from
// 9e-4 at h = 1e-2 to 9e-10 at h = 1e-5, bottoms out at 5e-11 to 1e-10 near h = 3e-6 and grows
// again below (rounding: 1e-9 at 1e-7, 2e-8 at 1e-8). h = 1e-5 is on the truncation side of that
// bottom, four decades under the 1e-5 bound and robust to a noisier f, and below the smallest
// weight of the near-face point, so no probe flips a weight's sign.
constexpr double kStep = 1e-5;

void expectExactMatchesCentralDifferences(const Eigen::VectorXd& w) {
  Objective& f = *trained().objective;
  ASSERT_TRUE(f.hasExactGradient());
  Eigen::VectorXd exact, numeric;
  const double value = f.valueAndGradient(w, exact);
  const double same = dse::centralDifferenceGradient(f, w, numeric, kStep);
  EXPECT_EQ(value, same);  // common random numbers: f is a deterministic function of w
  // A landscape that matters: under-trained members (300 steps at width 64) give samples the
  // kernel barely tells apart, |grad f| ~ 1e-4, and agreement would say little.
  EXPECT_GT(exact.norm(), 1e-2);
  EXPECT_LT((exact - numeric).norm(), 1e-5 * exact.norm())
      << "at w = " << w.transpose() << "\nexact   " << exact.transpose() << "\nnumeric " << numeric.transpose();
}

TEST(TrainedMlpGradient, LinearizedMembersGiveTheRecomputedGradientBitForBit) {
  // The reverse pass from the linearizations the forward pass kept, and the one that runs every
  // member's forward pass again, are the same arithmetic.
  Objective& f = *trained().objective;
  Objective& g = *trained().recomputing;
  const Eigen::Vector3d w(0.45, 0.35, 0.2);
  Eigen::VectorXd a, b;
  EXPECT_EQ(f.valueAndGradient(w, a), g.valueAndGradient(w, b));
  EXPECT_TRUE(a == b) << a.transpose() << "\n" << b.transpose();
  // The comparison can fail: the gradient elsewhere differs.
  g.valueAndGradient(Eigen::Vector3d(0.3, 0.3, 0.4), b);
  EXPECT_FALSE(a == b);
}

TEST(TrainedMlpGradient, ExactMatchesCentralDifferencesInside) {
  expectExactMatchesCentralDifferences(Eigen::Vector3d(0.45, 0.35, 0.2));
}

TEST(TrainedMlpGradient, ExactMatchesCentralDifferencesNearAFace) {
  // w_3 = 5e-4: the member still enters every step, with a weight 40x the difference step.
  expectExactMatchesCentralDifferences(Eigen::Vector3d(0.6995, 0.3, 5e-4));
}

TEST(TrainedMlpGradient, CentralDifferenceSearchReachesTheExactOptimum) {
  Objective& f = *trained().objective;
  dse::WeightSearchOptions options;
  options.starts = 2;
  const dse::WeightSearchResult exact = dse::searchWeights(f, options);
  options.gradient = dse::WeightGradient::kCentralDifference;
  const dse::WeightSearchResult numeric = dse::searchWeights(f, options);
  EXPECT_TRUE(exact.exact_gradient);
  EXPECT_FALSE(numeric.exact_gradient);
  // The optimum is on the face w_3 = 0 (LineZ adds nothing to SpiralX), near (0.95, 0.05, 0).
  EXPECT_EQ(exact.weights[2], 0.0);
  EXPECT_LT((exact.weights - numeric.weights).cwiseAbs().maxCoeff(), 1e-3)
      << exact.weights.transpose() << " vs " << numeric.weights.transpose();
  EXPECT_NEAR(exact.cost, numeric.cost, 1e-6 * std::abs(exact.cost) + 1e-9);
  // The search moved: the optimum is below the best vertex (LineX alone).
  EXPECT_LT(exact.cost, f.value(Eigen::Vector3d(1.0, 0.0, 0.0)));
  // The fallback pays 2(N+1) + 1 evaluations per gradient, the adjoint about one.
  EXPECT_GT(numeric.evaluations, 3 * exact.evaluations);
}

}  // namespace
