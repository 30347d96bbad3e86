#include "dse/diffusion/sampler.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <utility>
#include <vector>

#include "dse/diffusion/composition.hpp"
#include "dse/diffusion/gaussian_score_model.hpp"
#include "dse/diffusion/noise_tape.hpp"
#include "dse/diffusion/sampling_plan.hpp"
#include "dse/thread_pool.hpp"
#include "pool_runs.hpp"

namespace {

using dse::Batch;
using dse::BatchRef;
using dse::ConstBatchRef;
using Gaussian = dse::GaussianScoreModel<double>;
using Mixture = dse::GaussianMixtureScoreModel<double>;

const dse::BetaSchedule& cosine() {
  static const auto s = dse::BetaSchedule::cosine(100);
  return s;
}

struct Moments {
  Eigen::VectorXd mean;
  Eigen::MatrixXd cov;  // unbiased
};
Moments momentsOf(const Batch<double>& samples) {
  const double n = static_cast<double>(samples.rows());
  Moments m;
  m.mean = samples.colwise().mean().transpose();
  const Eigen::MatrixXd centered = samples.rowwise() - m.mean.transpose();
  m.cov = centered.transpose() * centered / (n - 1);
  return m;
}

// The exact output law of a plan on data N(mu, var) in one coordinate: with the exact Gaussian
// eps every step is affine, x_prev = A x + b + sigma z, so from x_T ~ N(0, 1) the output is
// N(mean, variance) by the recursion m <- A m + b, v <- A^2 v + sigma^2.
struct Law {
  double mean, variance;
};
Law exactOutput(const dse::SamplingPlan& plan, double mu, double var) {
  double m = 0.0, v = 1.0;
  for (const auto& s : plan.steps) {
    const double ab = s.alpha_bar, k = std::sqrt(1 - ab) / (ab * var + 1 - ab), d = -k * std::sqrt(ab) * mu;
    // eps = k x + d;  x0_hat = (x - sqrt(1 - ab) eps) / sqrt(ab).
    const double x0_a = (1 - std::sqrt(1 - ab) * k) / std::sqrt(ab), x0_b = -std::sqrt(1 - ab) * d / std::sqrt(ab);
    const double a = s.coef_x0 * x0_a + s.coef_x + s.coef_eps * k, b = s.coef_x0 * x0_b + s.coef_eps * d;
    m = a * m + b;
    v = a * a * v + s.sigma * s.sigma;
  }
  return {m, v};
}

// The sampler loop written out on the whole batch, without chunks or threads.
template <class M>
Batch<double> referenceSample(const M& model, const dse::SamplingPlan& plan, const dse::NoiseTape<double>& tape,
                              const Batch<double>& obs) {
  Batch<double> x = tape.initial(), eps(x.rows(), x.cols());
  dse::WorkspaceOf<M> ws;
  for (std::size_t k = 0; k < plan.steps.size(); ++k) {
    dse::predictNoise(model, x, plan.steps[k].t, obs, eps, ws);
    dse::applyDenoisingStep<double>(plan.steps[k], plan.clip, x, eps, tape.stepNoise(static_cast<dse::Index>(k)), x);
  }
  return x;
}

template <class M>
Batch<double> run(const M& model, const dse::SamplingPlan& plan, const dse::NoiseTape<double>& tape,
                  dse::ThreadPool* pool = nullptr, dse::SamplerTrace<double>* trace = nullptr) {
  Batch<double> out(tape.rows(), tape.cols());
  dse::sample(model, plan, tape, Batch<double>(), out, trace, {.pool = pool});
  return out;
}

Gaussian unitGaussian(double mu) { return {cosine(), Eigen::Vector2d(mu, mu), Eigen::Vector2d(1, 1)}; }

// Paper Fig. 2 analytically: the scores of N((5,5), I) and N((-5,-5), I) composed with weights w.
// Both marginals have unit variance at every t, so the composed eps is exactly that of
// N(w1 (5,5) + w2 (-5,-5), I): the samples are that Gaussian up to the sampler's discretisation.
//
// Tolerances, n = 1e4 samples: the mean to 4 standard errors, 4 / sqrt(n) = 0.04; a variance to
// 4 sqrt(2 / (n - 1)) v = 0.057 v around the exact output variance v of the discrete sampler; the
// covariance to 4 / sqrt(n). v itself is within 0.05 of 1 (DDPM fixed-small at T = 100: 0.9546,
// fixed-large 0.9994, DDIM 50 trailing: 0.9518; fixed-small under-disperses because it ignores
// Var[x_0 | x_t]).
TEST(Sampler, ComposedGaussiansInterpolateTheirMeans) {
  const int n = 10000;
  struct Case {
    const char* name;
    dse::SamplingPlan plan;
  };
  // DDIM trailing: "leading" starts at t = 98, where x_T ~ N(0, I) misses q_98's mean by
  // sqrt(abar_98) 5 = 0.078, which DDIM carries to the output (a bias of 2.6 standard errors).
  const std::vector<Case> cases = {
      {"DDPM 100 fixed-small", dse::makeDdpmPlan(cosine())},
      {"DDPM 100 fixed-large", dse::makeDdpmPlan(cosine(), {.variance = dse::DdpmVariance::kFixedLarge})},
      {"DDIM 50 eta 0",
       dse::makeDdimPlan(cosine(),
                         {.num_inference_steps = 50, .spacing = dse::TimestepSpacing::kTrailing, .eta = 0.0})},
  };
  const Gaussian a = unitGaussian(5.0), b = unitGaussian(-5.0);
  for (const auto& c : cases) {
    const dse::NoiseTape<double> tape(c.plan, n, 2, 2024);
    for (const auto& w :
         {Eigen::Vector2d(0.5, 0.5), Eigen::Vector2d(2.0 / 3, 1.0 / 3), Eigen::Vector2d(1.0 / 3, 2.0 / 3)}) {
      const double target = 5.0 * w[0] - 5.0 * w[1];
      const Batch<double> samples = run(dse::Composition(w, a, b), c.plan, tape);
      const Moments m = momentsOf(samples);
      const Law law = exactOutput(c.plan, target, 1.0);
      SCOPED_TRACE(::testing::Message() << c.name << ", w = " << w.transpose() << ": mean " << m.mean.transpose()
                                        << ", cov " << m.cov.reshaped().transpose() << ", exact variance "
                                        << law.variance);
      for (int j = 0; j < 2; ++j) {
        EXPECT_NEAR(m.mean[j], target, 4.0 / std::sqrt(n));
        EXPECT_NEAR(m.cov(j, j), law.variance, 4.0 * std::sqrt(2.0 / (n - 1)) * law.variance);
      }
      EXPECT_NEAR(m.cov(0, 1), 0.0, 4.0 / std::sqrt(n));
      EXPECT_NEAR(law.mean, target, 1e-3);
      EXPECT_NEAR(law.variance, 1.0, 0.05);
      // The identity behind the figure, sample by sample: the composition is the averaged Gaussian.
      const Batch<double> single = run(unitGaussian(target), c.plan, tape);
      EXPECT_LT((samples - single).cwiseAbs().maxCoeff(), 1e-11);
    }
  }
}

// DDPM taking 20 of 100 steps on N((2, -1), diag(0.25, 4)). The sample mean is the data mean and
// the variance the exact law of the discrete sampler (fixed-small DDPM with 20 steps
// under-disperses: 0.187 for 0.25, 3.27 for 4). With the old betas[t] coefficients the law would be
// N(0.062, 3.8e-4) and N(-0.006, 2.2e-3), over 50 standard errors away. Trailing spacing starts at
// t = 99, where q_99 is N(0, I) to 1e-3.
TEST(Sampler, DdpmWithSkippedStepsHasTheRightMoments) {
  const int n = 10000;
  const Eigen::Vector2d mu(2.0, -1.0), var(0.25, 4.0);
  const Gaussian model(cosine(), mu, var);
  const auto plan =
      dse::makeDdpmPlan(cosine(), {.num_inference_steps = 20, .spacing = dse::TimestepSpacing::kTrailing});
  const dse::NoiseTape<double> tape(plan, n, 2, 7);
  const Moments m = momentsOf(run(model, plan, tape));
  auto old_plan = plan;  // the pre-PR-#3006 coefficients, with betas[t] for beta~
  for (auto& s : old_plan.steps) {
    const double beta = cosine().beta(s.t), one_minus = 1 - s.alpha_bar;
    s.coef_x0 = std::sqrt(s.alpha_bar_prev) * beta / one_minus;
    s.coef_x = std::sqrt(1 - beta) * (1 - s.alpha_bar_prev) / one_minus;
  }
  for (int j = 0; j < 2; ++j) {
    const Law law = exactOutput(plan, mu[j], var[j]), old_law = exactOutput(old_plan, mu[j], var[j]);
    const double se = std::sqrt(law.variance / n);
    SCOPED_TRACE(::testing::Message() << "coordinate " << j << ": mean " << m.mean[j] << " variance " << m.cov(j, j)
                                      << ", exact law " << law.mean << ", " << law.variance << "; old formula "
                                      << old_law.mean << ", " << old_law.variance);
    EXPECT_NEAR(m.mean[j], mu[j], 4 * se);
    EXPECT_NEAR(law.mean, mu[j], 1e-5);
    EXPECT_NEAR(m.cov(j, j), law.variance, 4.0 * std::sqrt(2.0 / (n - 1)) * law.variance);
    EXPECT_GT(std::abs(old_law.mean - mu[j]), 25 * se);
    EXPECT_LT(old_law.variance, 0.05 * law.variance);
  }
  const double v0 = exactOutput(plan, 2, 0.25).variance, v1 = exactOutput(plan, -1, 4).variance;
  EXPECT_NEAR(m.cov(0, 1), 0.0, 4.0 * std::sqrt(v0 * v1 / n));
}

// For a point mass x_0 = mu the DDPM step is the exact posterior q(x_s | x_t, x_0), so every
// intermediate state has the forward marginal N(sqrt(abar_t) mu, 1 - abar_t), skipping or not.
TEST(Sampler, DdpmPreservesTheForwardMarginalsOfAPointMass) {
  const int n = 10000;
  const Eigen::Vector2d mu(2.0, -1.0);
  const Gaussian point(cosine(), mu, Eigen::Vector2d::Zero());
  const auto plan =
      dse::makeDdpmPlan(cosine(), {.num_inference_steps = 20, .spacing = dse::TimestepSpacing::kTrailing});
  const dse::NoiseTape<double> tape(plan, n, 2, 8);
  dse::SamplerTrace<double> trace;
  const Batch<double> out = run(point, plan, tape, nullptr, &trace);
  ASSERT_EQ(trace.states.size(), 21u);
  for (std::size_t k = 0; k < plan.steps.size(); ++k) {
    const double ab = plan.steps[k].alpha_bar;
    const Moments m = momentsOf(trace.states[k]);
    for (int j = 0; j < 2; ++j) {
      EXPECT_NEAR(m.mean[j], std::sqrt(ab) * mu[j], 4 * std::sqrt((1 - ab) / n)) << "step " << k;
      EXPECT_NEAR(m.cov(j, j), 1 - ab, 4 * std::sqrt(2.0 / (n - 1)) * (1 - ab)) << "step " << k;
    }
  }
  EXPECT_LT((out.rowwise() - mu.transpose()).cwiseAbs().maxCoeff(), 1e-10);
}

TEST(Sampler, SamplesTheModesOfAMixture) {
  const int n = 10000;
  Eigen::MatrixXd means(2, 1), variances(2, 1);
  means << -3.0, 3.0;
  variances << 0.25, 0.25;
  const Mixture model(cosine(), Eigen::Vector2d(0.3, 0.7), means, variances);
  const auto plan = dse::makeDdpmPlan(cosine());
  const dse::NoiseTape<double> tape(plan, n, 1, 9);
  const Batch<double> out = run(model, plan, tape);
  const Eigen::ArrayXd x = out.col(0).array();
  const double right = (x > 0).cast<double>().mean();
  EXPECT_NEAR(right, 0.7, 4 * std::sqrt(0.7 * 0.3 / n));
  const double mean_right = (x > 0).select(x, 0.0).sum() / (right * n);
  EXPECT_NEAR(mean_right, 3.0, 0.05);
  EXPECT_EQ(((x.abs() - 3.0).abs() > 2.5).count(), 0);  // nothing between the modes
}

TEST(Sampler, UnitWeightsReproduceThePlainModelBitForBit) {
  const Mixture mixture = [] {
    Eigen::MatrixXd means(2, 3), variances(2, 3);
    means << 1, 2, 3, -1, 0, 2;
    variances << 0.5, 0.2, 1.0, 0.1, 2.0, 0.3;
    return Mixture(cosine(), Eigen::Vector2d(0.5, 0.5), means, variances);
  }();
  const Gaussian gaussian(cosine(), Eigen::Vector3d(0, 1, 2), Eigen::Vector3d(1, 1, 1));
  for (const auto& plan : {dse::makeDdpmPlan(cosine(), {.num_inference_steps = 30}),
                           dse::makeDdimPlan(cosine(), {.num_inference_steps = 30, .eta = 0.5})}) {
    const dse::NoiseTape<double> tape(plan, 45, 3, 10);
    const Batch<double> plain_mixture = run(mixture, plan, tape), plain_gaussian = run(gaussian, plan, tape);
    EXPECT_EQ(run(dse::Composition(Eigen::Vector2d(1, 0), mixture, gaussian), plan, tape), plain_mixture);
    EXPECT_EQ(run(dse::Composition(Eigen::Vector2d(0, 1), mixture, gaussian), plan, tape), plain_gaussian);
    using Dynamic = dse::DynamicComposition<double>;
    EXPECT_EQ(run(Dynamic({mixture, gaussian}, Eigen::Vector2d(1, 0)), plan, tape), plain_mixture);
    EXPECT_EQ(run(Dynamic({mixture, gaussian}, Eigen::Vector2d(0, 1)), plan, tape), plain_gaussian);
    EXPECT_NE(run(dse::Composition(Eigen::Vector2d(0.5, 0.5), mixture, gaussian), plan, tape), plain_mixture);
  }
}

TEST(Sampler, SameSeedSameBitsForAnyThreadCount) {
  Eigen::MatrixXd means(3, 4), variances = Eigen::MatrixXd::Constant(3, 4, 0.3);
  means << 1, 0, -1, 2, -2, 1, 0, 0, 0, 3, 1, -1;
  const Mixture m1(cosine(), Eigen::Vector3d(0.2, 0.3, 0.5), means, variances);
  const Mixture m2(cosine(), Eigen::Vector3d(0.6, 0.2, 0.2), -means, 2 * variances);
  const dse::Composition composition(Eigen::Vector2d(0.3, 0.7), m1, m2);
  const auto plan = dse::makeDdpmPlan(cosine(), {.num_inference_steps = 25});
  dse::ThreadPool one(1), two(2), three(3);
  for (const dse::Index rows : {1, 7, 37, 200, 3000}) {
    const dse::NoiseTape<double> tape(plan, rows, 4, 11);
    const Batch<double> reference = run(composition, plan, tape, &one);
    EXPECT_EQ(run(composition, plan, tape, &two), reference) << rows << " rows";
    EXPECT_EQ(run(composition, plan, tape, &three), reference) << rows << " rows";
    EXPECT_EQ(run(composition, plan, dse::NoiseTape<double>(plan, rows, 4, 11), &two), reference);  // a fresh tape
    EXPECT_NE(run(composition, plan, dse::NoiseTape<double>(plan, rows, 4, 12), &two), reference);  // another seed
    // No pool in the options: the current one.
    EXPECT_EQ(dse::test::onPool(3, [&] { return run(composition, plan, tape); }), reference);
  }
  EXPECT_GT(three.numDispatches(), 0u);  // the comparisons above ran on three threads
}

// Chunked and threaded, the sampler equals the loop written out on the whole batch, observations
// included (a model that adds obs(i, 0) to its noise sees each row's own observation).
TEST(Sampler, ChunksMatchTheWholeBatchLoop) {
  struct ObservationShift {
    using Scalar = double;
    Gaussian base = unitGaussian(1.0);
    dse::Index actionDim() const { return 2; }
    dse::Index observationDim() const { return 3; }
    int numTrainSteps() const { return 100; }
    void predictNoise(ConstBatchRef<double> a_t, int t, ConstBatchRef<double> obs, BatchRef<double> eps) const {
      base.predictNoise(a_t, t, Batch<double>(), eps);
      eps.colwise() += 0.01 * obs.col(0);
    }
  };
  const ObservationShift model;
  const auto plan = dse::makeDdpmPlan(cosine(), {.num_inference_steps = 15});
  dse::ThreadPool three(3);
  for (const dse::Index rows : {5, 64, 101}) {
    const dse::NoiseTape<double> tape(plan, rows, 2, 13);
    Batch<double> obs(rows, 3);
    for (dse::Index i = 0; i < rows; ++i) obs.row(i) << static_cast<double>(i), 1.0, 2.0;
    const Batch<double> expected = referenceSample(model, plan, tape, obs);
    for (const dse::Index per_chunk : {1, 4, 32, 200}) {
      Batch<double> out(rows, 2);
      dse::Sampler<ObservationShift> sampler(plan, {.rows_per_chunk = per_chunk, .max_chunks = 16, .pool = &three});
      sampler.sample(model, tape, obs, out);
      EXPECT_EQ(out, expected) << rows << " rows, " << per_chunk << " rows per chunk";
    }
  }
}

TEST(Sampler, ReusableSamplerGivesTheSameSamples) {
  const auto plan = dse::makeDdimPlan(cosine(), {.num_inference_steps = 10, .eta = 1.0});
  const Gaussian model = unitGaussian(2.0);
  dse::Sampler<Gaussian> sampler(plan);
  EXPECT_EQ(sampler.plan().numSteps(), 10);
  for (const dse::Index rows : {30, 12, 30}) {
    const dse::NoiseTape<double> tape(plan, rows, 2, 14);
    Batch<double> out(rows, 2);
    sampler.sample(model, tape, Batch<double>(), out);
    EXPECT_EQ(out, run(model, plan, tape));
    sampler.sample(model, tape, Batch<double>(), out);
    EXPECT_EQ(out, run(model, plan, tape));
  }
}

// The trace holds every state and prediction, consistent with the plan's step map.
TEST(Sampler, TraceRecordsStatesAndPredictions) {
  const auto plan =
      dse::makeDdpmPlan(cosine(), {.num_inference_steps = 8, .clip = {.enabled = true, .lower = -3, .upper = 3}});
  const Gaussian model(cosine(), Eigen::Vector2d(2.5, -0.5), Eigen::Vector2d(0.5, 1.0));
  const dse::NoiseTape<double> tape(plan, 20, 2, 15);
  dse::SamplerTrace<double> trace;
  const Batch<double> out = run(model, plan, tape, nullptr, &trace);
  ASSERT_EQ(trace.states.size(), 9u);
  ASSERT_EQ(trace.noise.size(), 8u);
  EXPECT_EQ(trace.states.front(), tape.initial());
  EXPECT_EQ(trace.states.back(), out);
  for (std::size_t k = 0; k < 8; ++k) {
    Batch<double> eps(20, 2), next(20, 2);
    model.predictNoise(trace.states[k], plan.steps[k].t, Batch<double>(), eps);
    EXPECT_EQ(trace.noise[k], eps);
    dse::applyDenoisingStep<double>(plan.steps[k], plan.clip, trace.states[k], eps,
                                    tape.stepNoise(static_cast<dse::Index>(k)), next);
    EXPECT_EQ(trace.states[k + 1], next);
  }
}

TEST(Sampler, FloatSamplesAgreeWithDouble) {
  const auto plan = dse::makeDdpmPlan(cosine(), {.num_inference_steps = 50});
  const dse::Composition composition(Eigen::Vector2d(2.0 / 3, 1.0 / 3), unitGaussian(5).cast<float>(),
                                     unitGaussian(-5).cast<float>());
  const dse::NoiseTape<float> tape(plan, 2000, 2, 16);
  Batch<float> out(2000, 2);
  dse::sample(composition, plan, tape, Batch<float>(), out);
  const Batch<double> reference = run(unitGaussian(5.0 / 3), plan, dse::NoiseTape<double>(plan, 2000, 2, 16));
  EXPECT_LT((out.cast<double>() - reference).cwiseAbs().maxCoeff(), 1e-4);
}

TEST(Sampler, RejectsBadArguments) {
  const auto plan = dse::makeDdpmPlan(cosine(), {.num_inference_steps = 10});
  const Gaussian model = unitGaussian(0.0);
  const dse::NoiseTape<double> tape(plan, 6, 2, 17);
  Batch<double> out(6, 2);
  Batch<double> short_out(5, 2), wide_out(6, 3);
  EXPECT_THROW(dse::sample(model, plan, tape, Batch<double>(), short_out), dse::DimensionMismatch);
  EXPECT_THROW(dse::sample(model, plan, tape, Batch<double>(), wide_out), dse::DimensionMismatch);
  EXPECT_THROW(dse::sample(model, plan, dse::NoiseTape<double>(plan, 6, 3, 17), Batch<double>(), out),
               dse::DimensionMismatch);
  EXPECT_THROW(dse::sample(model, plan, tape, Batch<double>(6, 1), out), dse::DimensionMismatch);
  const Gaussian observing(cosine(), Eigen::Vector2d::Zero(), Eigen::Vector2d::Ones(), 2);
  EXPECT_THROW(dse::sample(observing, plan, tape, Batch<double>(), out), dse::DimensionMismatch);
  EXPECT_NO_THROW(dse::sample(observing, plan, tape, Batch<double>::Zero(6, 2), out));
  // A tape drawn for another plan.
  const auto ddim = dse::makeDdimPlan(cosine(), {.num_inference_steps = 10});
  EXPECT_THROW(dse::sample(model, plan, dse::NoiseTape<double>(ddim, 6, 2, 17), Batch<double>(), out),
               dse::InvalidArgument);
  const auto longer = dse::makeDdpmPlan(cosine(), {.num_inference_steps = 11});
  EXPECT_THROW(dse::sample(model, plan, dse::NoiseTape<double>(longer, 6, 2, 17), Batch<double>(), out),
               dse::InvalidArgument);
  // A model trained with another T.
  const Gaussian other(dse::BetaSchedule::cosine(50), Eigen::Vector2d::Zero(), Eigen::Vector2d::Ones());
  try {
    dse::sample(other, plan, tape, Batch<double>(), out);
    ADD_FAILURE() << "no exception";
  } catch (const dse::InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("T = 50"), std::string::npos) << e.what();
  }
  auto broken = plan;
  broken.steps[2].t = 200;
  EXPECT_THROW(dse::Sampler<Gaussian>{broken}, dse::InvalidArgument);
  // A model that produces NaN.
  struct NanModel {
    using Scalar = double;
    dse::Index actionDim() const { return 2; }
    dse::Index observationDim() const { return 0; }
    void predictNoise(ConstBatchRef<double> a_t, int, ConstBatchRef<double>, BatchRef<double> eps) const {
      eps = a_t;
      eps(a_t.rows() - 1, 0) = std::numeric_limits<double>::quiet_NaN();
    }
  };
  try {
    dse::sample(NanModel{}, plan, tape, Batch<double>(), out);
    ADD_FAILURE() << "no exception";
  } catch (const dse::NumericalError& e) {
    EXPECT_NE(std::string(e.what()).find("sample 5 is not finite"), std::string::npos) << e.what();
  }
}

}  // namespace
