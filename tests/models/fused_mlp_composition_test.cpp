// FusedMlpComposition against the composition it fuses (Composition over the same MlpDenoisers):
// the same function and VJP for weights in the interior, on a face and at a vertex, in float,
// double and half storage; members of weight 0 cost nothing; the terms cached in the workspace
// are never stale; results do not depend on the thread count; errors name what is wrong.

#include "dse/models/fused_mlp_composition.hpp"

#include <gtest/gtest.h>

#include <cstring>
#include <vector>

#include "dse/diffusion/composition.hpp"
#include "dse/diffusion/noise_tape.hpp"
#include "dse/diffusion/sampler.hpp"
#include "dse/diffusion/sampling_plan.hpp"
#include "dse/error.hpp"
#include "dse/rng.hpp"
#include "dse/testing/score_model_properties.hpp"
#include "dse/thread_pool.hpp"
#include "random_batch.hpp"

namespace {

using dse::Batch;
using dse::Index;
using dse::test::randomBatch;

// Width 40 is not a multiple of any packet: the members' blocks start inside packets and panels.
dse::MlpArchitecture architecture() {
  return {.action_dim = 12, .observation_dim = 3, .width = 40, .depth = 3, .time_embedding = 8};
}

template <class Scalar>
std::vector<dse::MlpDenoiser<Scalar>> members(Index count, dse::MlpArchitecture arch = architecture()) {
  std::vector<dse::MlpDenoiser<Scalar>> out;
  for (Index i = 0; i < count; ++i) {
    dse::Rng rng(7, static_cast<std::uint64_t>(i));
    out.emplace_back(arch, rng);
  }
  return out;
}

template <class Scalar>
using Unfused = dse::Composition<dse::MlpDenoiser<Scalar>, dse::MlpDenoiser<Scalar>, dse::MlpDenoiser<Scalar>,
                                 dse::MlpDenoiser<Scalar>>;

template <class Scalar>
Unfused<Scalar> unfused(const std::vector<dse::MlpDenoiser<Scalar>>& m, const Eigen::VectorXd& w) {
  return Unfused<Scalar>(w, m[0], m[1], m[2], m[3]);
}

const std::vector<Eigen::VectorXd>& weightCases() {
  static const std::vector<Eigen::VectorXd> cases = [] {
    Eigen::VectorXd interior(4), face(4), vertex = Eigen::VectorXd::Unit(4, 2);
    interior << 0.1, 0.2, 0.3, 0.4;
    face << 0.0, 0.55, 0.0, 0.45;
    return std::vector{interior, face, vertex};
  }();
  return cases;
}

template <class Scalar>
double maxAbsDifference(const Batch<Scalar>& a, const Batch<Scalar>& b) {
  return static_cast<double>((a - b).cwiseAbs().maxCoeff());
}

bool sameBits(const Batch<float>& a, const Batch<float>& b) {
  return a.rows() == b.rows() && a.cols() == b.cols() &&
         std::memcmp(a.data(), b.data(), sizeof(float) * static_cast<std::size_t>(a.size())) == 0;
}

// eps and the VJP agree with the unfused composition's at every weight case, for a batch of one
// row, one chunk and two chunks (50 > kRowsPerChunk), at several steps.
template <class Scalar>
void checkAgainstUnfused(double tolerance) {
  const auto m = members<Scalar>(4);
  for (const Eigen::VectorXd& w : weightCases()) {
    const dse::FusedMlpComposition<Scalar> fused(m, w);
    const Unfused<Scalar> reference = unfused(m, w);
    typename dse::FusedMlpComposition<Scalar>::Workspace ws;
    typename Unfused<Scalar>::Workspace reference_ws;
    for (const Index rows : {Index{1}, Index{7}, Index{50}})
      for (const int t : {0, 17, 99}) {
        const Batch<Scalar> a = randomBatch<Scalar>(rows, 12, 10 + rows + t);
        const Batch<Scalar> o = randomBatch<Scalar>(rows, 3, 20 + rows);
        const Batch<Scalar> c = randomBatch<Scalar>(rows, 12, 30 + rows);
        Batch<Scalar> eps(rows, 12), expected(rows, 12), grad(rows, 12), expected_grad(rows, 12);
        fused.predictNoise(a, t, o, eps, ws);
        reference.predictNoise(a, t, o, expected, reference_ws);
        fused.noiseVjp(a, t, o, c, grad, ws);
        reference.noiseVjp(a, t, o, c, expected_grad, reference_ws);
        const double scale = static_cast<double>(expected.cwiseAbs().maxCoeff());
        const double grad_scale = static_cast<double>(expected_grad.cwiseAbs().maxCoeff());
        ASSERT_LE(maxAbsDifference(eps, expected), tolerance * scale)
            << "weights " << w.transpose() << " rows " << rows << " t " << t;
        ASSERT_LE(maxAbsDifference(grad, expected_grad), tolerance * grad_scale)
            << "VJP: weights " << w.transpose() << " rows " << rows << " t " << t;
      }
  }
}

TEST(FusedMlpComposition, IsTheCompositionOfItsMembersInDouble) { checkAgainstUnfused<double>(1e-13); }
TEST(FusedMlpComposition, IsTheCompositionOfItsMembersInFloat) { checkAgainstUnfused<float>(2e-6); }

// The VJP is that of the fused form: central differences of predictNoise, in double.
TEST(FusedMlpComposition, VjpMatchesCentralDifferences) {
  const auto m = members<double>(4);
  const dse::FusedMlpComposition<double> fused(m, weightCases()[0]);
  dse::FusedMlpComposition<double>::Workspace ws;
  const Batch<double> a = randomBatch<double>(3, 12, 1), o = randomBatch<double>(3, 3, 2);
  const Batch<double> c = randomBatch<double>(3, 12, 3);
  Batch<double> grad(3, 12), eps(3, 12);
  fused.noiseVjp(a, 42, o, c, grad, ws);
  const double h = 1e-6;
  for (Index i = 0; i < 3; ++i)
    for (Index j = 0; j < 12; ++j) {
      Batch<double> shifted = a;
      shifted(i, j) += h;
      fused.predictNoise(shifted, 42, o, eps, ws);
      const double up = c.row(i).dot(eps.row(i));
      shifted(i, j) -= 2 * h;
      fused.predictNoise(shifted, 42, o, eps, ws);
      const double down = c.row(i).dot(eps.row(i));
      EXPECT_NEAR(grad(i, j), (up - down) / (2 * h), 1e-7 * (1.0 + std::abs(grad(i, j)))) << i << ", " << j;
    }
}

// Members of weight 0 are neither packed nor evaluated: the bytes a call streams are linear in the
// members of non-zero weight.
TEST(FusedMlpComposition, MembersOfWeightZeroCostNothing) {
  auto arch = architecture();
  arch.width = 48;  // whole packets: no padding that does not scale with the members
  const auto m = members<float>(4, arch);
  const dse::FusedMlpComposition<float> all(m, weightCases()[0]), two(m, weightCases()[1]), one(m, weightCases()[2]);
  EXPECT_EQ(all.activeMembers(), (std::vector<Index>{0, 1, 2, 3}));
  EXPECT_EQ(two.activeMembers(), (std::vector<Index>{1, 3}));
  EXPECT_EQ(one.activeMembers(), (std::vector<Index>{2}));
  EXPECT_EQ(2 * two.forwardBytes(), all.forwardBytes());
  EXPECT_EQ(4 * one.forwardBytes(), all.forwardBytes());
}

// Reusing the cached observation and step terms changes no bit; new observations, a new step or new
// weights are never answered from the cache.
TEST(FusedMlpComposition, CachedTermsAreNeverStale) {
  const auto m = members<float>(4);
  dse::FusedMlpComposition<float> fused(m, weightCases()[0]);
  const Batch<float> a = randomBatch<float>(9, 12, 1), o1 = randomBatch<float>(9, 3, 2);
  Batch<float> o2 = o1;
  o2(8, 2) += 1e-3f;  // one entry of the last row differs
  const auto fresh = [&](const Batch<float>& obs, int t) {
    dse::FusedMlpComposition<float>::Workspace ws;
    Batch<float> eps(9, 12);
    fused.predictNoise(a, t, obs, eps, ws);
    return eps;
  };
  dse::FusedMlpComposition<float>::Workspace ws;
  Batch<float> eps(9, 12);
  for (const auto& [obs, t] : {std::pair{&o1, 5}, {&o1, 5}, {&o1, 6}, {&o2, 6}, {&o1, 5}}) {
    fused.predictNoise(a, t, *obs, eps, ws);
    ASSERT_TRUE(sameBits(eps, fresh(*obs, t))) << "t " << t;
  }
  EXPECT_FALSE(sameBits(fresh(o1, 6), fresh(o2, 6)));
  // A step past the kept table (any int >= 0 is a step) is folded per call, without a table to it.
  for (const int t : {5000, 2'000'000'000, 5000}) {
    fused.predictNoise(a, t, o1, eps, ws);
    ASSERT_TRUE(sameBits(eps, fresh(o1, t))) << "t " << t;
  }
  EXPECT_LT(ws.step_bias.rows(), dse::FusedMlpComposition<float>::kCachedSteps);
  fused.setWeights(weightCases()[1]);
  fused.predictNoise(a, 5, o1, eps, ws);
  EXPECT_TRUE(sameBits(eps, fresh(o1, 5)));
  const Unfused<float> reference = unfused(m, weightCases()[1]);
  Unfused<float>::Workspace reference_ws;
  Batch<float> expected(9, 12);
  reference.predictNoise(a, 5, o1, expected, reference_ws);
  EXPECT_LE(maxAbsDifference(eps, expected), 2e-6 * expected.cwiseAbs().maxCoeff());
}

// 70 rows are three chunks of rows; one row is one task per member, which a pool of two splits
// between its threads (batch-1 replanning streams half the weights on each core).
TEST(FusedMlpComposition, OneAndTwoThreadsGiveTheSameBits) {
  const auto m = members<float>(4);
  const dse::FusedMlpComposition<float> fused(m, weightCases()[0]);
  for (const Index rows : {Index{70}, Index{1}}) {
    const Batch<float> a = randomBatch<float>(rows, 12, 1), o = randomBatch<float>(rows, 3, 2),
                       c = randomBatch<float>(rows, 12, 3);
    Batch<float> eps[2], grad[2];
    for (int threads = 1; threads <= 2; ++threads) {
      dse::ThreadPool pool(threads);
      const dse::ThreadPoolScope scope(&pool);
      dse::FusedMlpComposition<float>::Workspace ws;
      eps[threads - 1].resize(rows, 12);
      grad[threads - 1].resize(rows, 12);
      fused.predictNoise(a, 3, o, eps[threads - 1], ws);
      if (threads == 2) {
        EXPECT_GE(pool.numDispatches(), 1u) << rows << " rows: predictNoise ran on one thread";
      }
      fused.noiseVjp(a, 3, o, c, grad[threads - 1], ws);
    }
    EXPECT_TRUE(sameBits(eps[0], eps[1])) << rows;
    EXPECT_TRUE(sameBits(grad[0], grad[1])) << rows;
  }
}

// Half storage: at a vertex (output weights scaled by 1) it is the float composition of the members
// with their weights rounded to half, to the bit; elsewhere it rounds w_i Wout_i, within half's
// precision of the float composition.
TEST(FusedMlpComposition, HalfStorageIsTheCompositionOfTheWeightsRoundedToHalf) {
  const auto m = members<float>(4);
  // The weights rounded, the biases (kept in float) not.
  std::vector<dse::MlpDenoiser<float>> rounded = m;
  for (auto& member : rounded) {
    dse::Vector<float> p = member.parameters();
    for (Index l = 0; l < member.numLayers(); ++l) {
      const Index begin = member.weight(l).data() - member.parameters().data(), size = member.weight(l).size();
      p.segment(begin, size) = p.segment(begin, size).cast<Eigen::half>().cast<float>();
    }
    member.setParameters(p);
  }
  const Batch<float> a = randomBatch<float>(50, 12, 1), o = randomBatch<float>(50, 3, 2),
                     c = randomBatch<float>(50, 12, 3);
  for (const Eigen::VectorXd& w : weightCases()) {
    const dse::FusedMlpComposition<float, Eigen::half> half(m, w);
    const dse::FusedMlpComposition<float> on_rounded(rounded, w), exact(m, w);
    EXPECT_EQ(2 * half.forwardBytes(), exact.forwardBytes());
    decltype(half)::Workspace ws;
    decltype(exact)::Workspace float_ws;
    Batch<float> eps(50, 12), expected(50, 12), reference(50, 12), grad(50, 12), expected_grad(50, 12);
    half.predictNoise(a, 11, o, eps, ws);
    half.noiseVjp(a, 11, o, c, grad, ws);
    on_rounded.predictNoise(a, 11, o, expected, float_ws);
    on_rounded.noiseVjp(a, 11, o, c, expected_grad, float_ws);
    exact.predictNoise(a, 11, o, reference, float_ws);
    if (w.maxCoeff() == 1.0) {
      EXPECT_TRUE(sameBits(eps, expected));
      EXPECT_TRUE(sameBits(grad, expected_grad));
    }
    EXPECT_LE(maxAbsDifference(eps, expected), 1e-3 * expected.cwiseAbs().maxCoeff()) << w.transpose();
    EXPECT_LE(maxAbsDifference(grad, expected_grad), 1e-3 * expected_grad.cwiseAbs().maxCoeff()) << w.transpose();
    // Against the unrounded weights the difference is half's rounding, not nothing: the test sees it.
    const double off = maxAbsDifference(eps, reference) / reference.cwiseAbs().maxCoeff();
    EXPECT_GT(off, 1e-6);
    EXPECT_LT(off, 1e-2);
  }
}

// bfloat16 products: within bfloat16's rounding of the float composition (and not equal to it: the
// test sees the rounding), half the bytes streamed, the same bits on one and two threads, and the
// ScoreModel properties (rows independent, deterministic, the cached terms never stale).
TEST(FusedMlpComposition, Bfloat16ProductsAreTheFloatCompositionWithinTheirRounding) {
  const auto m = members<float>(4);
  const Batch<float> a = randomBatch<float>(50, 12, 1), o = randomBatch<float>(50, 3, 2);
  for (const Eigen::VectorXd& w : weightCases()) {
    const dse::FusedMlpComposition<float, Eigen::bfloat16> bf16(m, w);
    const dse::FusedMlpComposition<float> exact(m, w);
    // Half the bytes, but for the observation block's odd depth (3), padded to a pair.
    constexpr Index S = dse::PackedWeights<float, Eigen::bfloat16>::kPacketSize;
    const auto padding = static_cast<Index>(bf16.activeMembers().size()) * ((40 + S - 1) / S * S) * 4;
    EXPECT_EQ(2 * bf16.forwardBytes(), exact.forwardBytes() + padding);
    Batch<float> eps[2], reference(50, 12);
    for (int threads = 1; threads <= 2; ++threads) {
      dse::ThreadPool pool(threads);
      const dse::ThreadPoolScope scope(&pool);
      decltype(bf16)::Workspace ws;
      eps[threads - 1].resize(50, 12);
      bf16.predictNoise(a, 11, o, eps[threads - 1], ws);
    }
    EXPECT_TRUE(sameBits(eps[0], eps[1])) << w.transpose();
    decltype(exact)::Workspace float_ws;
    exact.predictNoise(a, 11, o, reference, float_ws);
    const double off = maxAbsDifference(eps[0], reference) / reference.cwiseAbs().maxCoeff();
    EXPECT_GT(off, 1e-5) << w.transpose();
    EXPECT_LT(off, 2e-2) << w.transpose();
  }
  dse::testing::ScoreModelCheckOptions options;
  options.batch = 40;
  options.steps = {0, 50, 99};
  EXPECT_TRUE(dse::testing::scoreModelPropertiesHold(
      dse::FusedMlpComposition<float, Eigen::bfloat16>(members<float>(4), weightCases()[0]), options));
}

TEST(FusedMlpComposition, SamplesAsTheUnfusedComposition) {
  const auto m = members<float>(4);
  const Eigen::VectorXd& w = weightCases()[0];
  const dse::FusedMlpComposition<float> fused(m, w);
  const Unfused<float> reference = unfused(m, w);
  const dse::SamplingPlan plan = dse::makeDdimPlan(dse::BetaSchedule::cosine(100), {.num_inference_steps = 10});
  const dse::NoiseTape<float> tape(plan, 40, 12, 5);
  const Batch<float> o = randomBatch<float>(40, 3, 6);
  Batch<float> out(40, 12), expected(40, 12);
  dse::sample(fused, plan, tape, o, out);
  dse::sample(reference, plan, tape, o, expected);
  EXPECT_LE(maxAbsDifference(out, expected), 1e-4 * expected.cwiseAbs().maxCoeff());
  EXPECT_GT(expected.cwiseAbs().maxCoeff(), 0.1f);
}

// The ScoreModel property suite: rows independent (40 rows: two chunks), deterministic, finite,
// the same on a reused workspace (its cached terms), the VJP against central differences.
TEST(FusedMlpComposition, ScoreModelPropertiesHold) {
  dse::testing::ScoreModelCheckOptions options;
  options.batch = 40;
  options.steps = {0, 50, 99};
  EXPECT_TRUE(dse::testing::scoreModelPropertiesHold(
      dse::FusedMlpComposition<double>(members<double>(4), weightCases()[1]), options));
  options.check_vjp = false;  // central differences need double
  EXPECT_TRUE(dse::testing::scoreModelPropertiesHold(
      dse::FusedMlpComposition<float, Eigen::half>(members<float>(4), weightCases()[0]), options));
}

TEST(FusedMlpComposition, RejectsBadMembersAndWeightsNamingThem) {
  auto m = members<float>(3);
  const Eigen::VectorXd w = Eigen::VectorXd::Constant(3, 1.0 / 3.0);
  EXPECT_THROW(dse::FusedMlpComposition<float>(std::vector<dse::MlpDenoiser<float>>{}, Eigen::VectorXd()),
               dse::InvalidArgument);
  auto wider = architecture();
  wider.width = 48;
  m.push_back(members<float>(1, wider)[0]);
  try {
    dse::FusedMlpComposition<float> bad(m, Eigen::VectorXd::Constant(4, 0.25));
    FAIL() << "no error for a member of another architecture";
  } catch (const dse::InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("member 3"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("width 48"), std::string::npos) << e.what();
  }
  m.pop_back();
  dse::FusedMlpComposition<float> fused(m, w);
  Eigen::VectorXd off = w;
  off[0] = 0.5;
  EXPECT_THROW(fused.setWeights(off), dse::InvalidArgument);
  EXPECT_EQ(fused.weights(), w);
  EXPECT_THROW(fused.setWeights(Eigen::VectorXd::Constant(2, 0.5)), dse::DimensionMismatch);
  // A weight beyond half's range: named, with its member and layer.
  dse::Vector<float> p = m[1].parameters();
  p[5] = 1e5f;
  m[1].setParameters(p);
  try {
    dse::FusedMlpComposition<float, Eigen::half> half(m, w);
    FAIL() << "no error for a weight outside half's range";
  } catch (const dse::InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("member 1, layer 0, weight (0, 5) = 100000"), std::string::npos) << e.what();
  }
  // At weight 0 that member is not stored, so it is no error.
  Eigen::VectorXd without(3);
  without << 0.5, 0.0, 0.5;
  EXPECT_NO_THROW((dse::FusedMlpComposition<float, Eigen::half>(m, without)));
}

}  // namespace
