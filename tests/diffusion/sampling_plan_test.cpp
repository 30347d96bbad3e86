#include "dse/diffusion/sampling_plan.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <vector>

#include "dse/rng.hpp"

namespace {

using dse::Batch;
using dse::TimestepSpacing;

// The reverse kernel q(x_s | x_t, x_0) of the forward process, s < t, by conditioning the joint
// Gaussian of (x_s, x_t) given x_0 (an independent route to the DDPM coefficients):
//   x_s = sqrt(ab_s) x0 + sqrt(1 - ab_s) e1,   x_t = sqrt(ab_t / ab_s) x_s + sqrt(1 - ab_t / ab_s) e2
//   Cov(x_s, x_t) = sqrt(ab_t / ab_s) (1 - ab_s),  Var(x_t) = 1 - ab_t
//   E[x_s | x_t, x0] = sqrt(ab_s) x0 + C / V (x_t - sqrt(ab_t) x0),  Var = (1 - ab_s) - C^2 / V.
struct Posterior {
  double on_x0, on_xt, variance;
};
Posterior forwardPosterior(double ab_t, double ab_s) {
  const double c = std::sqrt(ab_t / ab_s) * (1.0 - ab_s), v = 1.0 - ab_t;
  return {std::sqrt(ab_s) - c / v * std::sqrt(ab_t), c / v, (1.0 - ab_s) - c * c / v};
}

std::vector<dse::SamplingPlan> ddpmPlans(const dse::BetaSchedule& s, dse::DdpmVariance variance) {
  std::vector<dse::SamplingPlan> plans;
  for (const int n : {0, 20, 7})
    for (const auto spacing : {TimestepSpacing::kLeading, TimestepSpacing::kTrailing, TimestepSpacing::kLinspace})
      plans.push_back(dse::makeDdpmPlan(s, {.num_inference_steps = n, .spacing = spacing, .variance = variance}));
  return plans;
}

TEST(SamplingPlan, DdpmStepsAreTheForwardPosteriorAlsoWhenSkipping) {
  for (const auto& schedule : {dse::BetaSchedule::cosine(100), dse::BetaSchedule::linear(1000)}) {
    for (const auto variance : {dse::DdpmVariance::kFixedSmall, dse::DdpmVariance::kFixedLarge}) {
      for (const auto& plan : ddpmPlans(schedule, variance)) {
        ASSERT_EQ(plan.num_train_steps, schedule.numTrainSteps());
        for (std::size_t k = 0; k < plan.steps.size(); ++k) {
          const auto& s = plan.steps[k];
          const bool last = k + 1 == plan.steps.size();
          ASSERT_EQ(s.alpha_bar, schedule.alphaBar(s.t));
          ASSERT_EQ(s.alpha_bar_prev, last ? 1.0 : schedule.alphaBar(s.t_prev));
          const Posterior p = forwardPosterior(s.alpha_bar, s.alpha_bar_prev);
          EXPECT_NEAR(s.coef_x0, p.on_x0, 1e-12);
          EXPECT_NEAR(s.coef_x, p.on_xt, 1e-12);
          EXPECT_EQ(s.coef_eps, 0.0);
          if (last) {
            EXPECT_EQ(s.sigma, 0.0);  // no noise at the last step
            EXPECT_NEAR(s.coef_x0, 1.0, 1e-15);
            EXPECT_EQ(s.coef_x, 0.0);
          } else if (variance == dse::DdpmVariance::kFixedSmall) {
            EXPECT_NEAR(s.sigma * s.sigma, p.variance, 1e-12 * (1.0 + p.variance));
          } else {
            EXPECT_NEAR(s.sigma * s.sigma, 1.0 - s.alpha_bar / s.alpha_bar_prev, 1e-14);
          }
        }
      }
    }
  }
}

// The pre-PR-#3006 form used betas[t] for beta~: right only without skipping. The posterior test
// above would catch it; here the size of its error on a 20-of-100 plan.
TEST(SamplingPlan, SkippingMakesTheOldBetaFormulaWrong) {
  const auto schedule = dse::BetaSchedule::cosine(100);
  const auto plan = dse::makeDdpmPlan(schedule, {.num_inference_steps = 20});
  const auto& s = plan.steps[10];
  const double old_coef_x0 = std::sqrt(s.alpha_bar_prev) * schedule.beta(s.t) / (1.0 - s.alpha_bar);
  EXPECT_GT(std::abs(old_coef_x0 - s.coef_x0), 0.5 * s.coef_x0);
  // Without skipping the two agree.
  const auto full = dse::makeDdpmPlan(schedule);
  for (const auto& f : full.steps)
    EXPECT_NEAR(std::sqrt(f.alpha_bar_prev) * schedule.beta(f.t) / (1.0 - f.alpha_bar), f.coef_x0, 1e-12);
}

TEST(SamplingPlan, DdimEtaOneIsDdpmAndEtaZeroIsDeterministic) {
  const auto schedule = dse::BetaSchedule::cosine(100);
  for (const auto spacing : {TimestepSpacing::kLeading, TimestepSpacing::kTrailing}) {
    const auto ddpm = dse::makeDdpmPlan(schedule, {.num_inference_steps = 25, .spacing = spacing});
    const auto ddim1 = dse::makeDdimPlan(schedule, {.num_inference_steps = 25, .spacing = spacing, .eta = 1.0});
    const auto ddim0 = dse::makeDdimPlan(schedule, {.num_inference_steps = 25, .spacing = spacing, .eta = 0.0});
    for (std::size_t k = 0; k < ddpm.steps.size(); ++k) {
      const auto &p = ddpm.steps[k], &d = ddim1.steps[k], &z = ddim0.steps[k];
      ASSERT_EQ(d.t, p.t);
      // With x0_hat = x0, eps = (x_t - sqrt(abar) x0) / sqrt(1 - abar): the coefficients of x0 and x_t.
      const double sq = std::sqrt(1.0 - d.alpha_bar), sab = std::sqrt(d.alpha_bar);
      EXPECT_NEAR(d.coef_x0 - d.coef_eps * sab / sq, p.coef_x0, 1e-12);
      EXPECT_NEAR(d.coef_eps / sq, p.coef_x, 1e-12);
      EXPECT_NEAR(d.sigma, p.sigma, 1e-12);
      EXPECT_EQ(z.sigma, 0.0);
      EXPECT_FALSE(z.isStochastic());
      EXPECT_EQ(z.coef_x0, std::sqrt(z.alpha_bar_prev));
      EXPECT_NEAR(z.coef_eps, std::sqrt(1.0 - z.alpha_bar_prev), 1e-15);
      EXPECT_EQ(z.coef_x, 0.0);
    }
    EXPECT_EQ(ddim1.steps.back().sigma, 0.0);
    EXPECT_EQ(ddim1.steps.back().alpha_bar_prev, 1.0);
  }
}

TEST(SamplingPlan, StepAppliesTheUpdateWithClipping) {
  dse::DenoisingStep step{.t = 5,
                          .t_prev = 2,
                          .alpha_bar = 0.64,
                          .alpha_bar_prev = 0.81,
                          .coef_x0 = 0.3,
                          .coef_x = 0.5,
                          .coef_eps = 0.2,
                          .sigma = 0.1};
  Batch<double> x(1, 3), eps(1, 3), z(1, 3), out(1, 3);
  x << 2.0, 0.1, -3.0;
  eps << 0.5, -0.2, 0.4;
  z << 1.0, -1.0, 0.5;
  // x0_hat = (x - 0.6 eps) / 0.8 = (2.125, 0.275, -4.05).
  dse::applyDenoisingStep<double>(step, {}, x, eps, z, out);
  const double x0[3] = {2.125, 0.275, -4.05};
  for (int j = 0; j < 3; ++j)
    EXPECT_NEAR(out(0, j), 0.3 * x0[j] + 0.5 * x(0, j) + 0.2 * eps(0, j) + 0.1 * z(0, j), 1e-15);
  const double clipped[3] = {1.0, 0.275, -1.0};
  dse::applyDenoisingStep<double>(step, {.enabled = true}, x, eps, z, out);
  for (int j = 0; j < 3; ++j)
    EXPECT_NEAR(out(0, j), 0.3 * clipped[j] + 0.5 * x(0, j) + 0.2 * eps(0, j) + 0.1 * z(0, j), 1e-15);
  // In place, and without noise for a deterministic step (the noise argument may then be empty).
  Batch<double> in_place = x;
  dse::applyDenoisingStep<double>(step, {.enabled = true}, in_place, eps, z, in_place);
  EXPECT_EQ(in_place, out);
  step.sigma = 0.0;
  dse::applyDenoisingStep<double>(step, {}, x, eps, Batch<double>(), out);
  for (int j = 0; j < 3; ++j) EXPECT_NEAR(out(0, j), 0.3 * x0[j] + 0.5 * x(0, j) + 0.2 * eps(0, j), 1e-15);
  EXPECT_THROW(dse::applyDenoisingStep<double>(step, {}, x, Batch<double>(2, 3), z, out), dse::DimensionMismatch);
  step.sigma = 0.1;
  EXPECT_THROW(dse::applyDenoisingStep<double>(step, {}, x, eps, Batch<double>(), out), dse::DimensionMismatch);
}

// denoisingStepVjp against central differences of applyDenoisingStep in x_t and in eps.
TEST(SamplingPlan, StepVjpMatchesCentralDifferences) {
  const auto schedule = dse::BetaSchedule::cosine(100);
  const auto ddpm = dse::makeDdpmPlan(schedule, {.num_inference_steps = 20});
  const auto ddim = dse::makeDdimPlan(schedule, {.num_inference_steps = 20, .eta = 0.5});
  dse::Rng rng(11);
  const int rows = 4, cols = 5;
  const auto draw = [&](double scale) {
    Batch<double> b(rows, cols);
    for (int i = 0; i < rows; ++i)
      for (int j = 0; j < cols; ++j) b(i, j) = scale * rng.normal();
    return b;
  };
  for (const auto* plan : {&ddpm, &ddim})
    for (const std::size_t k : {std::size_t{0}, std::size_t{9}, plan->steps.size() - 1})
      for (const bool clip : {false, true}) {
        const auto& step = plan->steps[k];
        const dse::SampleClipping clipping{.enabled = clip, .lower = -0.8, .upper = 0.8};
        const Batch<double> x = draw(1.0), eps = draw(1.0), z = draw(1.0), g = draw(1.0);
        Batch<double> g_x(rows, cols), g_eps(rows, cols);
        dse::denoisingStepVjp<double>(step, clipping, x, eps, g, g_x, g_eps);
        const double h = 1e-6;
        Batch<double> out_p(rows, cols), out_m(rows, cols);
        int clipped = 0;
        for (int i = 0; i < rows; ++i)
          for (int j = 0; j < cols; ++j) {
            const double x0 = (x(i, j) - std::sqrt(1.0 - step.alpha_bar) * eps(i, j)) / std::sqrt(step.alpha_bar);
            clipped += clip && std::abs(x0) > 0.8;
            if (clip && std::abs(std::abs(x0) - 0.8) < 1e-3) continue;  // the kink of the clamp
            for (const bool in_x : {true, false}) {
              Batch<double> xp = x, xm = x, ep = eps, em = eps;
              (in_x ? xp : ep)(i, j) += h;
              (in_x ? xm : em)(i, j) -= h;
              dse::applyDenoisingStep<double>(step, clipping, xp, ep, z, out_p);
              dse::applyDenoisingStep<double>(step, clipping, xm, em, z, out_m);
              const double numeric = (g.array() * (out_p - out_m).array()).sum() / (2 * h);
              EXPECT_NEAR((in_x ? g_x : g_eps)(i, j), numeric, 1e-7 * (1.0 + std::abs(numeric)))
                  << "step " << k << " clip " << clip << (in_x ? " d/dx" : " d/deps");
            }
          }
        if (clip && step.alpha_bar < 0.5) {
          EXPECT_GT(clipped, 0) << "the clipped branch is exercised";
        }
      }
  // In place: g_x and g_eps may be g itself.
  const auto& step = ddim.steps[3];
  Batch<double> x = Batch<double>::Constant(2, 2, 0.3), eps = Batch<double>::Constant(2, 2, -0.1);
  Batch<double> g = Batch<double>::Constant(2, 2, 1.0), g_x(2, 2), g_eps(2, 2);
  dse::denoisingStepVjp<double>(step, {}, x, eps, g, g_x, g_eps);
  Batch<double> shared = g;
  dse::denoisingStepVjp<double>(step, {}, x, eps, shared, shared, g_eps);
  EXPECT_EQ(shared, g_x);
}

TEST(SamplingPlan, ValidationNamesTheBadField) {
  const auto schedule = dse::BetaSchedule::cosine(100);
  const auto good = dse::makeDdpmPlan(schedule, {.num_inference_steps = 10});
  EXPECT_NO_THROW(dse::validatePlan(good));
  const auto expectInvalid = [](const dse::SamplingPlan& plan, const char* fragment) {
    try {
      dse::validatePlan(plan);
      ADD_FAILURE() << "no exception for " << fragment;
    } catch (const dse::InvalidArgument& e) {
      EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
    }
  };
  auto plan = good;
  plan.steps[3].t = 100;
  expectInvalid(plan, "steps[3].t = 100");
  plan = good;
  plan.steps[2].t_prev = 5;
  expectInvalid(plan, "steps[2].t_prev = 5");
  plan = good;
  plan.steps.back().alpha_bar_prev = 0.5;
  expectInvalid(plan, "steps[9].alpha_bar_prev = 0.5");
  plan = good;
  plan.steps[1].alpha_bar = 1.0;
  expectInvalid(plan, "steps[1].alpha_bar = 1");
  plan = good;
  plan.steps[4].sigma = -0.1;
  expectInvalid(plan, "steps[4]");
  plan = good;
  plan.steps[4].coef_x = std::numeric_limits<double>::quiet_NaN();
  expectInvalid(plan, "coef_x = nan");
  plan = good;
  plan.clip = {.enabled = true, .lower = 1.0, .upper = -1.0};
  expectInvalid(plan, "clip range");
  plan = good;
  plan.steps.clear();
  expectInvalid(plan, "no steps");
  plan = good;
  plan.num_train_steps = 0;
  expectInvalid(plan, "num_train_steps = 0");

  EXPECT_THROW(static_cast<void>(dse::makeDdimPlan(schedule, {.eta = 1.5})), dse::InvalidArgument);
  EXPECT_THROW(static_cast<void>(dse::makeDdimPlan(schedule, {.eta = -0.1})), dse::InvalidArgument);
  EXPECT_THROW(static_cast<void>(dse::makeDdimPlan(schedule, {.eta = std::numeric_limits<double>::quiet_NaN()})),
               dse::InvalidArgument);
  EXPECT_THROW(static_cast<void>(dse::makeDdpmPlan(schedule, {.clip = {.enabled = true, .lower = 0.5, .upper = 0.5}})),
               dse::InvalidArgument);
}

}  // namespace
