// Numerical guard: composed sampling stays finite for every weight vector on the simplex
// (vertices, edges, faces, interior) and every schedule length from 1 to 1000, DDPM and DDIM,
// linear and cosine, with and without x0 clipping. The members are untrained MLPs, whose noise
// predictions are of order one but otherwise arbitrary, so nothing here relies on a good model.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "dse/diffusion/any_score_model.hpp"
#include "dse/diffusion/composition.hpp"
#include "dse/diffusion/noise_schedule.hpp"
#include "dse/diffusion/noise_tape.hpp"
#include "dse/diffusion/sampler.hpp"
#include "dse/diffusion/sampling_plan.hpp"
#include "dse/models/mlp_denoiser.hpp"
#include "dse/rng.hpp"

namespace {

using dse::Batch;
using dse::BetaSchedule;

std::vector<Eigen::VectorXd> simplexPoints(dse::Rng& rng) {
  std::vector<Eigen::VectorXd> points;
  for (int i = 0; i < 3; ++i) points.push_back(Eigen::Vector3d::Unit(i));  // vertices
  points.push_back(Eigen::Vector3d(0.5, 0.5, 0.0));                        // edges
  points.push_back(Eigen::Vector3d(0.0, 1.0 - 1e-12, 1e-12));
  points.push_back(Eigen::Vector3d::Constant(1.0 / 3.0));  // the centre
  for (int k = 0; k < 4; ++k) {                            // random interior
    Eigen::Vector3d w;
    for (int i = 0; i < 3; ++i) w[i] = -std::log(1.0 - rng.uniform());  // Dirichlet(1, 1, 1)
    points.push_back(w / w.sum());
  }
  return points;
}

TEST(ComposedSampling, StaysFiniteOnTheWholeSimplexForEveryScheduleLength) {
  dse::Rng rng(31);
  const dse::MlpArchitecture arch{12, 3, 32, 2, 8};
  std::vector<dse::AnyScoreModel<float>> members;
  for (int i = 0; i < 3; ++i) members.emplace_back(dse::MlpDenoiser<float>(arch, rng));
  const std::vector<Eigen::VectorXd> weights = simplexPoints(rng);
  Batch<float> obs(6, 3);
  for (dse::Index i = 0; i < obs.size(); ++i) obs.data()[i] = static_cast<float>(rng.normal());
  int runs = 0;
  for (const int T : {1, 2, 3, 10, 100, 1000}) {
    for (const BetaSchedule& schedule : {BetaSchedule::linear(T), BetaSchedule::cosine(T)}) {
      std::vector<dse::SamplingPlan> plans;
      for (const bool clip : {false, true}) {
        const dse::SampleClipping clipping{clip, -4.0, 4.0};
        plans.push_back(dse::makeDdpmPlan(schedule, {.clip = clipping}));
        plans.push_back(dse::makeDdimPlan(schedule, {.num_inference_steps = std::min(T, 10), .clip = clipping}));
        plans.push_back(dse::makeDdimPlan(schedule, {.eta = 1.0, .clip = clipping}));
      }
      for (const dse::SamplingPlan& plan : plans) {
        const dse::NoiseTape<float> tape(plan, obs.rows(), arch.action_dim, 7);
        for (const Eigen::VectorXd& w : weights) {
          const dse::DynamicComposition<float> composition(members, w);
          Batch<float> out(obs.rows(), arch.action_dim);
          dse::sample(composition, plan, tape, obs, out);
          ASSERT_TRUE(out.allFinite()) << "T = " << T << ", " << plan.numSteps() << " steps, weights " << w.transpose();
          // With x0 clipped to +-4 the last step returns (nearly) the clipped estimate.
          if (plan.clip.enabled) {
            EXPECT_LE(out.cwiseAbs().maxCoeff(), 5.0f) << "T = " << T << ", weights " << w.transpose();
          }
          ++runs;
        }
      }
    }
  }
  EXPECT_EQ(runs, 6 * 2 * 6 * 10);
}

}  // namespace
