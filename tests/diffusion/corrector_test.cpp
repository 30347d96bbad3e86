#include "dse/diffusion/corrector.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "dse/diffusion/composition.hpp"
#include "dse/diffusion/gaussian_score_model.hpp"
#include "dse/diffusion/noise_tape.hpp"
#include "dse/diffusion/sampler.hpp"
#include "dse/diffusion/sampling_plan.hpp"
#include "pool_runs.hpp"

// The corrected sampler on compositions of Gaussians, whose product has a closed form: members
// N(mu_i, v_i) with weights w_i compose to N(mu*, v*), 1 / v* = sum_i w_i / v_i,
// mu* = v* sum_i w_i mu_i / v_i. With unequal variances the plain sampler's output is not that
// product; a corrector at each level is.

namespace {

using dse::Batch;
using G = dse::GaussianScoreModel<double>;
using Pair = dse::Composition<G, G>;

const dse::BetaSchedule& cosine() {
  static const auto s = dse::BetaSchedule::cosine(100);
  return s;
}

// A sharp member at +1 and a broad one at -1, half and half: the product sits near the sharp one.
constexpr double kMu[2] = {1.0, -1.0}, kVar[2] = {0.05, 1.0}, kW[2] = {0.5, 0.5};
Pair pair() {
  return Pair(Eigen::Vector2d(kW[0], kW[1]),
              G(cosine(), Eigen::VectorXd::Constant(1, kMu[0]), Eigen::VectorXd::Constant(1, kVar[0])),
              G(cosine(), Eigen::VectorXd::Constant(1, kMu[1]), Eigen::VectorXd::Constant(1, kVar[1])));
}
struct Law {
  double mean, variance;
};
Law product() {
  double precision = 0.0, weighted = 0.0;
  for (int i = 0; i < 2; ++i) {
    precision += kW[i] / kVar[i];
    weighted += kW[i] * kMu[i] / kVar[i];
  }
  return {weighted / precision, 1.0 / precision};
}

// The exact output law of the plan with Langevin corrector steps on the pair: the composed eps is
// affine, eps = k x + d, so every corrector step x <- x - c sd eps + sqrt(2 c) sd z and every
// denoising step map a Gaussian to a Gaussian (an independent oracle of the sampler's arithmetic).
Law exactLangevinLaw(const dse::SamplingPlan& plan, const dse::CorrectorOptions& c) {
  double m = 0.0, v = 1.0;
  for (const auto& s : plan.steps) {
    const double ab = s.alpha_bar, sd = std::sqrt(1.0 - ab);
    double k = 0.0, d = 0.0;
    for (int i = 0; i < 2; ++i) {
      const double ki = sd / (ab * kVar[i] + 1.0 - ab);
      k += kW[i] * ki;
      d -= kW[i] * ki * std::sqrt(ab) * kMu[i];
    }
    for (int l = 0; l < (c.kind == dse::CorrectorKind::kLangevin ? c.steps : 0); ++l) {
      const double a = 1.0 - c.step_size * sd * k;
      m = a * m - c.step_size * sd * d;
      v = a * a * v + 2.0 * c.step_size * sd * sd;
    }
    const double x0_a = (1.0 - sd * k) / std::sqrt(ab), x0_b = -sd * d / std::sqrt(ab);
    const double a = s.coef_x0 * x0_a + s.coef_x + s.coef_eps * k, b = s.coef_x0 * x0_b + s.coef_eps * d;
    m = a * m + b;
    v = a * a * v + s.sigma * s.sigma;
  }
  return {m, v};
}

constexpr dse::Index kRows = 8000;

Batch<double> samplesOf(const dse::CorrectorOptions& c, std::uint64_t seed = 7, dse::Index rows_per_chunk = 32) {
  const auto plan = dse::makeDdpmPlan(cosine());
  const dse::NoiseTape<double> tape(plan, kRows, 1, seed);
  dse::SamplerOptions o;
  o.corrector = c;
  o.rows_per_chunk = rows_per_chunk;
  dse::Sampler<Pair> sampler(plan, o);
  Batch<double> out(kRows, 1);
  sampler.sample(pair(), tape, Batch<double>(kRows, 0), out);
  return out;
}
Law momentsOf(const Batch<double>& x) {
  const double m = x.mean();
  return {m, (x.array() - m).square().sum() / static_cast<double>(x.rows() - 1)};
}

TEST(Corrector, LangevinSamplesHaveTheExactLawOfTheirAffineRecursion) {
  const auto plan = dse::makeDdpmPlan(cosine());
  for (const double c : {0.2, 1.0}) {
    const dse::CorrectorOptions o{dse::CorrectorKind::kLangevin, 4, c, 1};
    const Law exact = exactLangevinLaw(plan, o), got = momentsOf(samplesOf(o));
    // Four standard errors of the mean and of the variance.
    const double se_mean = std::sqrt(exact.variance / kRows), se_var = exact.variance * std::sqrt(2.0 / kRows);
    EXPECT_NEAR(got.mean, exact.mean, 4 * se_mean) << "c = " << c;
    EXPECT_NEAR(got.variance, exact.variance, 4 * se_var) << "c = " << c;
  }
  // The oracle itself: with no corrector it is the plain sampler's law.
  const Law plain = exactLangevinLaw(plan, {}), got = momentsOf(samplesOf({}));
  EXPECT_NEAR(got.mean, plain.mean, 4 * std::sqrt(plain.variance / kRows));
}

TEST(Corrector, CorrectedSamplesMatchTheProductAndThePlainOnesDoNot) {
  const Law target = product();  // mean 0.9048, variance 0.0952
  const auto plan = dse::makeDdpmPlan(cosine());
  const Law plain = exactLangevinLaw(plan, {});  // mean 0.627, variance 0.149
  EXPECT_GT(target.mean - plain.mean, 0.25);
  EXPECT_GT(plain.variance / target.variance, 1.4);
  const Law plain_samples = momentsOf(samplesOf({}));
  EXPECT_GT(target.mean - plain_samples.mean, 0.25);
  EXPECT_GT(plain_samples.variance / target.variance, 1.4);
  struct Case {
    dse::CorrectorOptions options;
    double mean_tol, variance_tol;  // |mean - mu*|, |variance / v* - 1|
  };
  const std::vector<Case> cases = {
      {{dse::CorrectorKind::kLangevin, 10, 1.0, 1}, 0.015, 0.06},  // ULA's bias: 0.899, 0.0987
      {{dse::CorrectorKind::kHmc, 5, 1.0, 3}, 0.01, 0.05},         // 0.903, 0.0984
      {{dse::CorrectorKind::kMala, 10, 1.0, 1}, 0.015, 0.05},      // 0.899, 0.0969
  };
  for (const Case& c : cases) {
    const Law got = momentsOf(samplesOf(c.options));
    const std::string name = dse::correctorName(c.options.kind);
    EXPECT_NEAR(got.mean, target.mean, c.mean_tol) << name;
    EXPECT_NEAR(got.variance / target.variance, 1.0, c.variance_tol) << name;
  }
}

TEST(Corrector, SamplesDoNotDependOnThreadsOrChunks) {
  for (const auto kind : {dse::CorrectorKind::kLangevin, dse::CorrectorKind::kHmc, dse::CorrectorKind::kMala}) {
    const dse::CorrectorOptions o{kind, 2, 0.5, 2};
    bool dispatched = false;
    const Batch<double> one = dse::test::onPool(1, [&] { return samplesOf(o); });
    const Batch<double> two = dse::test::onPool(
        2, [&] { return samplesOf(o); }, &dispatched);
    const Batch<double> other_chunks = dse::test::onPool(2, [&] { return samplesOf(o, 7, 100); });
    EXPECT_TRUE(dispatched);
    EXPECT_EQ(one, two) << dse::correctorName(kind);
    EXPECT_EQ(one, other_chunks) << dse::correctorName(kind);
    EXPECT_NE(one, samplesOf(o, 8)) << "another tape seed draws other corrector numbers";
  }
}

TEST(Corrector, MalaAcceptsWhatTheEnergyAllowsAndItsEnergyIsTheNoises) {
  // The energy's gradient is eps / sqrt(1 - abar): central differences on the pair's energy.
  const Pair p = pair();
  Pair::Workspace ws;
  for (const int t : {0, 40, 99}) {
    const double sd = std::sqrt(1.0 - cosine().alphaBar(t));
    Batch<double> x(3, 1);
    x << -1.3, 0.2, 2.0;
    Batch<double> eps(3, 1);
    p.predictNoise(x, t, Batch<double>(3, 0), eps, ws);
    const double h = 1e-5;
    Eigen::VectorXd up(3), down(3);
    p.energy((x.array() + h).matrix(), t, Batch<double>(3, 0), up, ws);
    p.energy((x.array() - h).matrix(), t, Batch<double>(3, 0), down, ws);
    for (int i = 0; i < 3; ++i) EXPECT_NEAR((up[i] - down[i]) / (2 * h), eps(i, 0) / sd, 1e-6) << "t " << t;
  }
  // A step far too large for Langevin (c = 50: ULA's samples overflow) is fine under MALA, whose
  // acceptance keeps the level's product invariant: the samples still sit at the product.
  const Law mala = momentsOf(samplesOf({dse::CorrectorKind::kMala, 3, 50.0, 1}));
  EXPECT_NEAR(mala.mean, product().mean, 0.02);
  EXPECT_NEAR(mala.variance / product().variance, 1.0, 0.08);
  EXPECT_THROW((void)samplesOf({dse::CorrectorKind::kLangevin, 3, 50.0, 1}), dse::NumericalError);
}

TEST(Corrector, RejectsBadOptionsMalaWithoutEnergyAndTraces) {
  const auto plan = dse::makeDdpmPlan(cosine());
  const auto expectThrow = [&](const dse::CorrectorOptions& c, const std::string& needle) {
    dse::SamplerOptions o;
    o.corrector = c;
    try {
      dse::Sampler<Pair> s(plan, o);
      ADD_FAILURE() << "no error for " << needle;
    } catch (const dse::InvalidArgument& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  expectThrow({dse::CorrectorKind::kLangevin, -1, 0.1, 1}, "steps = -1");
  expectThrow({dse::CorrectorKind::kLangevin, 1, 0.0, 1}, "step_size = 0");
  expectThrow({dse::CorrectorKind::kLangevin, 1, std::nan(""), 1}, "step_size = nan");
  expectThrow({dse::CorrectorKind::kHmc, 1, 0.1, 0}, "leapfrog = 0");
  EXPECT_THROW((void)dse::correctorByName("gibbs"), dse::InvalidArgument);
  EXPECT_EQ(dse::correctorByName("hmc"), dse::CorrectorKind::kHmc);

  // A dynamic composition erases its members: no energy, so no MALA.
  dse::SamplerOptions mala;
  mala.corrector = {dse::CorrectorKind::kMala, 1, 0.1, 1};
  using Dynamic = dse::DynamicComposition<double>;
  EXPECT_THROW((dse::Sampler<Dynamic>(plan, mala)), dse::InvalidArgument);
  EXPECT_NO_THROW((dse::Sampler<Pair>(plan, mala)));

  // The trace is the plain sampler's: a corrected run does not record one.
  dse::SamplerOptions o;
  o.corrector = {dse::CorrectorKind::kLangevin, 1, 0.1, 1};
  dse::Sampler<Pair> s(plan, o);
  const dse::NoiseTape<double> tape(plan, 4, 1, 1);
  Batch<double> out(4, 1);
  dse::SamplerTrace<double> trace;
  EXPECT_THROW(s.sample(pair(), tape, Batch<double>(4, 0), out, &trace), dse::InvalidArgument);
  EXPECT_NO_THROW(s.sample(pair(), tape, Batch<double>(4, 0), out));
}

}  // namespace
