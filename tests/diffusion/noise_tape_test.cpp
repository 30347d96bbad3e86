#include "dse/diffusion/noise_tape.hpp"

#include <gtest/gtest.h>

#include <cmath>

#include "dse/diffusion/sampling_plan.hpp"
#include "dse/rng.hpp"
#include "dse/thread_pool.hpp"

namespace {

using dse::Batch;

const dse::BetaSchedule& schedule() {
  static const auto s = dse::BetaSchedule::cosine(100);
  return s;
}

TEST(NoiseTape, HoldsNoiseOnlyForStochasticSteps) {
  const auto ddpm = dse::makeDdpmPlan(schedule(), {.num_inference_steps = 10});
  const dse::NoiseTape<double> tape(ddpm, 7, 3, 1);
  EXPECT_EQ(tape.rows(), 7);
  EXPECT_EQ(tape.cols(), 3);
  EXPECT_EQ(tape.numSteps(), 10);
  EXPECT_EQ(tape.seed(), 1u);
  EXPECT_EQ(tape.initial().rows(), 7);
  for (dse::Index k = 0; k < 9; ++k) {
    EXPECT_TRUE(tape.hasStepNoise(k));
    EXPECT_EQ(tape.stepNoise(k).rows(), 7);
    EXPECT_EQ(tape.stepNoise(k).cols(), 3);
  }
  EXPECT_FALSE(tape.hasStepNoise(9));  // DDPM's last step adds no noise
  EXPECT_EQ(tape.stepNoise(9).size(), 0);
  const dse::NoiseTape<double> ddim(dse::makeDdimPlan(schedule(), {.num_inference_steps = 10}), 7, 3, 1);
  for (dse::Index k = 0; k < 10; ++k) EXPECT_FALSE(ddim.hasStepNoise(k));
  EXPECT_EQ(ddim.initial(), tape.initial());  // x_T comes first in every row's stream
  EXPECT_THROW(static_cast<void>(tape.stepNoise(10)), dse::InvalidArgument);
  EXPECT_THROW(static_cast<void>(tape.hasStepNoise(-1)), dse::InvalidArgument);
  EXPECT_THROW(dse::NoiseTape<double>(ddpm, 0, 3, 1), dse::InvalidArgument);
  EXPECT_THROW(dse::NoiseTape<double>(ddpm, 3, 0, 1), dse::InvalidArgument);
  EXPECT_THROW(dse::NoiseTape<double>(dse::SamplingPlan{}, 3, 3, 1), dse::InvalidArgument);
}

// Row i is the stream Rng(seed, i): x_T(i, :), then z_k(i, :) for each stochastic step in order.
TEST(NoiseTape, RowsFollowTheirOwnStream) {
  const auto plan = dse::makeDdpmPlan(schedule(), {.num_inference_steps = 5});
  const dse::NoiseTape<double> tape(plan, 4, 3, 99);
  for (dse::Index i = 0; i < 4; ++i) {
    dse::Rng rng(99, static_cast<std::uint64_t>(i));
    for (dse::Index j = 0; j < 3; ++j) ASSERT_EQ(tape.initial()(i, j), rng.normal());
    for (dse::Index k = 0; k < 4; ++k)
      for (dse::Index j = 0; j < 3; ++j) ASSERT_EQ(tape.stepNoise(k)(i, j), rng.normal());
  }
}

TEST(NoiseTape, IndependentOfBatchSizeAndThreadCount) {
  const auto plan = dse::makeDdpmPlan(schedule(), {.num_inference_steps = 20});
  dse::ThreadPool one(1), three(3);
  const dse::NoiseTape<double> small(plan, 50, 5, 7, one), large(plan, 200, 5, 7, three);
  EXPECT_EQ(small.initial(), large.initial().topRows(50));
  for (dse::Index k = 0; k < 19; ++k) EXPECT_EQ(small.stepNoise(k), large.stepNoise(k).topRows(50));
  const dse::NoiseTape<double> same(plan, 200, 5, 7, one);
  EXPECT_EQ(same.initial(), large.initial());
  for (dse::Index k = 0; k < 19; ++k) EXPECT_EQ(same.stepNoise(k), large.stepNoise(k));
  // float tapes round the same variates.
  const dse::NoiseTape<float> f(plan, 50, 5, 7);
  EXPECT_EQ(f.initial(), small.initial().cast<float>());
}

TEST(NoiseTape, RedrawReplacesTheNumbers) {
  const auto plan = dse::makeDdpmPlan(schedule(), {.num_inference_steps = 3});
  dse::NoiseTape<double> tape(plan, 8, 2, 1);
  const Batch<double> first = tape.initial();
  const double* storage = tape.initial().data();
  tape.redraw(2);
  EXPECT_EQ(tape.seed(), 2u);
  EXPECT_EQ(tape.initial().data(), storage);  // the same buffers
  EXPECT_NE(tape.initial(), first);
  EXPECT_EQ(tape.initial(), dse::NoiseTape<double>(plan, 8, 2, 2).initial());
  tape.redraw(1);
  EXPECT_EQ(tape.initial(), first);
}

TEST(NoiseTape, EntriesAreStandardNormal) {
  const auto plan = dse::makeDdpmPlan(schedule(), {.num_inference_steps = 2});
  const dse::NoiseTape<double> tape(plan, 5000, 20, 3);
  for (const Batch<double>* block : {&tape.initial(), &tape.stepNoise(0)}) {
    const double n = static_cast<double>(block->size());
    const double mean = block->mean();
    const double var = (block->array() - mean).square().sum() / (n - 1);
    EXPECT_NEAR(mean, 0.0, 4.0 / std::sqrt(n));
    EXPECT_NEAR(var, 1.0, 4.0 * std::sqrt(2.0 / n));
  }
  // Different rows and different steps are uncorrelated.
  const double n = static_cast<double>(tape.initial().size());
  EXPECT_NEAR((tape.initial().array() * tape.stepNoise(0).array()).mean(), 0.0, 4.0 / std::sqrt(n));
}

}  // namespace
