// Linearizations through compositions and the sampler's trace (dse/diffusion/linearizing_score_model.hpp):
// a member's VJP from the linearization its forward pass recorded is the VJP that runs the forward
// pass again, bit for bit, for a member that linearizes (the MLP) and one that does not (a
// Gaussian), in a DynamicComposition and in a Composition.
#include <gtest/gtest.h>

#include <cstring>
#include <vector>

#include "dse/diffusion/any_score_model.hpp"
#include "dse/diffusion/composition.hpp"
#include "dse/diffusion/gaussian_score_model.hpp"
#include "dse/diffusion/linearizing_score_model.hpp"
#include "dse/diffusion/noise_tape.hpp"
#include "dse/diffusion/sampler.hpp"
#include "dse/diffusion/sampling_plan.hpp"
#include "dse/models/diffusion_policy.hpp"
#include "dse/models/mlp_denoiser.hpp"
#include "random_batch.hpp"

namespace {

using dse::Batch;
using dse::Index;
using Mlp = dse::MlpDenoiser<double>;
using Gaussian = dse::GaussianScoreModel<double>;

static_assert(dse::LinearizingScoreModel<dse::DiffusionPolicy<Mlp>>);
static_assert(!dse::LinearizingScoreModel<Gaussian> && dse::DifferentiableScoreModel<Gaussian>);
static_assert(dse::LinearizingComposition<dse::Composition<Mlp, Gaussian>>);
static_assert(dse::LinearizingComposition<dse::DynamicComposition<double>>);

constexpr Index kDim = 4;
const dse::BetaSchedule& cosine() {
  static const auto s = dse::BetaSchedule::cosine(100);
  return s;
}
Mlp mlp(std::uint64_t seed) {
  dse::Rng rng(seed);
  return Mlp(dse::MlpArchitecture{kDim, 0, 16, 2, 8}, rng);
}
Gaussian gaussian() { return {cosine(), Eigen::Vector4d(0.3, -0.2, 0.1, 0.5), Eigen::Vector4d(0.2, 0.3, 0.4, 0.5)}; }

bool sameBits(const Batch<double>& a, const Batch<double>& b) {
  return a.rows() == b.rows() && a.cols() == b.cols() &&
         std::memcmp(a.data(), b.data(), sizeof(double) * static_cast<std::size_t>(a.size())) == 0;
}

// For each member: the VJP from a linearization equals the plain member VJP bit for bit; a fresh
// ErasedValue is rejected for members that linearize and ignored for the others.
template <class C>
void expectMemberVjpsFromLinearizations(const C& composition, const std::vector<bool>& linearizes) {
  const Batch<double> x = dse::test::randomBatch(9, kDim, 1), v = dse::test::randomBatch(9, kDim, 2);
  const Batch<double> y = dse::test::randomBatch(9, kDim, 3), obs(9, 0);
  typename C::Workspace ws;
  for (Index i = 0; i < composition.numMembers(); ++i) {
    Batch<double> eps(9, kDim), recorded(9, kDim), expected(9, kDim), grad(9, kDim);
    dse::ErasedValue lin;
    composition.predictMemberNoise(i, x, 30, obs, eps, ws);
    composition.memberNoiseVjp(i, x, 30, obs, v, expected, ws);
    composition.predictMemberNoise(i, x, 30, obs, recorded, ws, lin);
    EXPECT_TRUE(sameBits(eps, recorded)) << "member " << i;
    composition.predictMemberNoise(i, y, 60, obs, eps, ws);  // the workspace moves on
    composition.memberNoiseVjp(i, std::as_const(lin), x, 30, obs, v, grad, ws);
    EXPECT_TRUE(sameBits(grad, expected)) << "member " << i;
    composition.memberNoiseVjp(i, y, 60, obs, v, grad, ws);
    EXPECT_FALSE(sameBits(grad, expected)) << "member " << i;  // the comparison can fail
    const dse::ErasedValue empty;
    if (linearizes[static_cast<std::size_t>(i)])
      EXPECT_THROW(composition.memberNoiseVjp(i, empty, x, 30, obs, v, grad, ws), dse::InvalidArgument);
    else
      EXPECT_NO_THROW(composition.memberNoiseVjp(i, empty, x, 30, obs, v, grad, ws));
  }
}

TEST(LinearizedComposition, DynamicMembersVjpsFromLinearizationsAreBitIdentical) {
  const dse::DynamicComposition<double> composition({mlp(1), gaussian(), mlp(2)}, Eigen::Vector3d(0.5, 0.3, 0.2));
  expectMemberVjpsFromLinearizations(composition, {true, false, true});
}

TEST(LinearizedComposition, StaticMembersVjpsFromLinearizationsAreBitIdentical) {
  const dse::Composition composition(Eigen::Vector2d(0.6, 0.4), mlp(3), gaussian());
  expectMemberVjpsFromLinearizations(composition, {true, false});
}

TEST(LinearizedComposition, SamplerTraceKeepsOneLinearizationPerStepMemberAndChunk) {
  const dse::DynamicComposition<double> composition({mlp(4), gaussian()}, Eigen::Vector2d(0.7, 0.3));
  const dse::SamplingPlan plan = dse::makeDdimPlan(cosine(), {.num_inference_steps = 5});
  const dse::NoiseTape<double> tape(plan, 70, kDim, 8);
  const Batch<double> obs(70, 0);
  dse::Sampler<dse::DynamicComposition<double>> sampler(plan, {.rows_per_chunk = 32});
  Batch<double> plain(70, kDim), traced(70, kDim);
  sampler.sample(composition, tape, obs, plain);
  dse::SamplerTrace<double> trace;
  trace.record_member_noise = true;
  trace.record_member_linearizations = true;
  sampler.sample(composition, tape, obs, traced, &trace);
  EXPECT_TRUE(sameBits(plain, traced));
  const dse::RowChunks chunks = sampler.options().rowChunks(70);
  ASSERT_EQ(chunks.count, 3);
  EXPECT_EQ(trace.linearization_chunks, 3);
  EXPECT_EQ(trace.linearization_members, 2);
  ASSERT_EQ(trace.member_linearizations.size(), 5u * 2u * 3u);
  // Member 0 (the MLP) at step k, chunk c: its VJP there is the plain VJP at that chunk's states.
  dse::DynamicComposition<double>::Workspace ws;
  for (Index k = 0; k < 5; ++k)
    for (Index c = 0; c < chunks.count; ++c) {
      const Index begin = chunks.begin(c), n = chunks.size(c);
      const Batch<double> x = trace.states[static_cast<std::size_t>(k)].middleRows(begin, n);
      const Batch<double> v = dse::test::randomBatch(n, kDim, 10 + k);
      Batch<double> expected(n, kDim), grad(n, kDim);
      const int t = plan.steps[static_cast<std::size_t>(k)].t;
      composition.memberNoiseVjp(0, x, t, obs.topRows(n), v, expected, ws);
      composition.memberNoiseVjp(0, trace.memberLinearization(k, 0, c), x, t, obs.topRows(n), v, grad, ws);
      EXPECT_TRUE(sameBits(grad, expected)) << "step " << k << " chunk " << c;
    }
  // Without member noise there is nothing to linearize.
  dse::SamplerTrace<double> bad;
  bad.record_member_linearizations = true;
  EXPECT_THROW(sampler.sample(composition, tape, obs, traced, &bad), dse::InvalidArgument);
}

}  // namespace
