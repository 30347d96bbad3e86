#pragma once
// A sampling plan: the reverse-diffusion steps of a DDPM or DDIM sampler, written in one form so
// that the sampler and the reverse-mode (adjoint) pass of the weight search run the same loop.
//
// Step k calls the model at training step t = steps[k].t and maps the state x_t to x_prev:
//   x0_hat = (x_t - sqrt(1 - abar_t) * eps) / sqrt(abar_t)          (epsilon prediction)
//   x0_c   = clamp(x0_hat, clip.lower, clip.upper) if clip.enabled, else x0_hat
//   x_prev = coef_x0 * x0_c + coef_x * x_t + coef_eps * eps + sigma * z,   z ~ N(0, I)
// starting from x_T ~ N(0, I); after the last step x_prev is the sample.
//
// DDPM (Ho et al. 2020, in the form of diffusers >= PR #3006, correct when steps are skipped):
// with abar' = abar_{t_prev} (1 after the last step), alpha~ = abar_t / abar', beta~ = 1 - alpha~,
//   coef_x0 = sqrt(abar') beta~ / (1 - abar_t),  coef_x = sqrt(alpha~) (1 - abar') / (1 - abar_t),
//   coef_eps = 0,  sigma^2 = max((1 - abar') / (1 - abar_t) beta~, 1e-20)  (kFixedSmall)
//                            or beta~                                       (kFixedLarge),
// and sigma = 0 at the last step.
//
// DDIM (Song et al. 2021), t_prev taken from the timestep list, abar' = 1 after the last step:
//   sigma = eta sqrt((1 - abar') / (1 - abar_t)) sqrt(1 - abar_t / abar'),
//   coef_x0 = sqrt(abar'),  coef_x = 0,  coef_eps = sqrt(1 - abar' - sigma^2).
// eta = 0 is deterministic given x_T; eta = 1 has DDPM's fixed-small variance.
//
// Plans are plain values: build them with makeDdpmPlan / makeDdimPlan, or by hand and check them
// with validatePlan. Coefficients are kept in double whatever the sampler's scalar.

#include <algorithm>
#include <cmath>
#include <vector>

#include "dse/batch.hpp"
#include "dse/diffusion/noise_schedule.hpp"
#include "dse/diffusion/score_model_arguments.hpp"
#include "dse/diffusion/timesteps.hpp"
#include "dse/error.hpp"

namespace dse {

// Clamping of the predicted clean sample x0_hat to [lower, upper] before it enters the update.
struct SampleClipping {
  bool enabled = false;
  double lower = -1.0;
  double upper = 1.0;
};

struct DenoisingStep {
  int t = 0;                    // training step the model is called at
  int t_prev = -1;              // training step of x_prev; -1 after the last step
  double alpha_bar = 0.0;       // abar_t
  double alpha_bar_prev = 1.0;  // abar_{t_prev}; 1 after the last step
  double coef_x0 = 0.0;
  double coef_x = 0.0;
  double coef_eps = 0.0;
  double sigma = 0.0;

  // Whether the step draws fresh noise z.
  [[nodiscard]] bool isStochastic() const { return sigma > 0.0; }
};

struct SamplingPlan {
  std::vector<DenoisingStep> steps;  // in sampling order: t strictly decreasing
  SampleClipping clip{};
  int num_train_steps = 0;  // T of the schedule the plan was made for

  [[nodiscard]] Index numSteps() const { return static_cast<Index>(steps.size()); }
};

enum class DdpmVariance { kFixedSmall, kFixedLarge };

struct DdpmOptions {
  int num_inference_steps = 0;  // 0: every training step
  TimestepSpacing spacing = TimestepSpacing::kLeading;
  DdpmVariance variance = DdpmVariance::kFixedSmall;
  SampleClipping clip{};
};

struct DdimOptions {
  int num_inference_steps = 0;  // 0: every training step
  TimestepSpacing spacing = TimestepSpacing::kLeading;
  double eta = 0.0;  // in [0, 1]
  SampleClipping clip{};
};

namespace detail {

inline void checkClipping(const char* who, const SampleClipping& clip) {
  if (clip.enabled && !(std::isfinite(clip.lower) && std::isfinite(clip.upper) && clip.lower < clip.upper))
    throw InvalidArgument(
        formatMessage(who, ": clip range [", clip.lower, ", ", clip.upper, "] must be finite with lower < upper"));
}

// abar_t of a schedule, checked to lie in (0, 1): the plan divides by abar_t and by 1 - abar_t.
template <NoiseSchedule S>
double checkedAlphaBar(const char* who, const S& schedule, int t) {
  const double ab = schedule.alphaBar(t);
  if (!(ab > 0.0 && ab < 1.0))
    throw InvalidArgument(formatMessage(who, ": schedule alphaBar(", t, ") = ", ab, " is outside (0, 1)"));
  return ab;
}

template <NoiseSchedule S>
std::vector<int> planTimesteps(const char* who, const S& schedule, int num_inference_steps, TimestepSpacing spacing) {
  const int T = schedule.numTrainSteps();
  if (num_inference_steps < 0)
    throw InvalidArgument(formatMessage(who, ": num_inference_steps = ", num_inference_steps, " < 0"));
  return inferenceTimesteps(T, num_inference_steps == 0 ? T : num_inference_steps, spacing);
}

}  // namespace detail

// Throws InvalidArgument naming the step and field unless: T >= 1; at least one step; every t in
// [0, T) and strictly decreasing, t_prev the next step's t (-1 after the last); abar_t in (0, 1),
// abar' in (abar_t, 1] (exactly 1 after the last step); coefficients finite; sigma >= 0; a valid
// clip range when clipping.
inline void validatePlan(const SamplingPlan& plan) {
  if (plan.num_train_steps < 1)
    throw InvalidArgument(formatMessage("SamplingPlan: num_train_steps = ", plan.num_train_steps, " < 1"));
  if (plan.steps.empty()) throw InvalidArgument("SamplingPlan: the plan has no steps");
  detail::checkClipping("SamplingPlan", plan.clip);
  for (std::size_t k = 0; k < plan.steps.size(); ++k)
    if (plan.steps[k].t < 0 || plan.steps[k].t >= plan.num_train_steps)
      throw InvalidArgument(formatMessage("SamplingPlan: steps[", k, "].t = ", plan.steps[k].t, " is outside [0, ",
                                          plan.num_train_steps, ")"));
  for (std::size_t k = 0; k < plan.steps.size(); ++k) {
    const DenoisingStep& s = plan.steps[k];
    const bool last = k + 1 == plan.steps.size();
    const int expected_prev = last ? -1 : plan.steps[k + 1].t;
    if (s.t_prev != expected_prev || (!last && s.t_prev >= s.t))
      throw InvalidArgument(formatMessage("SamplingPlan: steps[", k, "].t_prev = ", s.t_prev, " but the next step is ",
                                          expected_prev, " (steps must be strictly decreasing, -1 after the last)"));
    if (!(s.alpha_bar > 0.0 && s.alpha_bar < 1.0))
      throw InvalidArgument(
          formatMessage("SamplingPlan: steps[", k, "].alpha_bar = ", s.alpha_bar, " is outside (0, 1)"));
    if (!(s.alpha_bar_prev > s.alpha_bar && s.alpha_bar_prev <= 1.0) || (last && s.alpha_bar_prev != 1.0))
      throw InvalidArgument(formatMessage("SamplingPlan: steps[", k, "].alpha_bar_prev = ", s.alpha_bar_prev,
                                          " must be in (alpha_bar = ", s.alpha_bar, ", 1], and 1 after the last step"));
    if (!(std::isfinite(s.coef_x0) && std::isfinite(s.coef_x) && std::isfinite(s.coef_eps) && std::isfinite(s.sigma) &&
          s.sigma >= 0.0))
      throw InvalidArgument(formatMessage("SamplingPlan: steps[", k, "] has coefficients coef_x0 = ", s.coef_x0,
                                          ", coef_x = ", s.coef_x, ", coef_eps = ", s.coef_eps, ", sigma = ", s.sigma,
                                          " (must be finite, sigma >= 0)"));
  }
}

namespace detail {

// The plan over the inference timesteps, each step's t, t_prev and alpha bars filled in and its
// coefficients set by fill(step). The part every sampler shares.
template <NoiseSchedule S, class Fill>
[[nodiscard]] SamplingPlan buildPlan(const char* who, const S& schedule, int num_inference_steps,
                                     TimestepSpacing spacing, const SampleClipping& clip, Fill&& fill) {
  checkClipping(who, clip);
  const std::vector<int> ts = planTimesteps(who, schedule, num_inference_steps, spacing);
  SamplingPlan plan;
  plan.num_train_steps = schedule.numTrainSteps();
  plan.clip = clip;
  plan.steps.reserve(ts.size());
  for (std::size_t k = 0; k < ts.size(); ++k) {
    DenoisingStep s;
    s.t = ts[k];
    s.t_prev = k + 1 < ts.size() ? ts[k + 1] : -1;
    s.alpha_bar = checkedAlphaBar(who, schedule, s.t);
    s.alpha_bar_prev = s.t_prev >= 0 ? checkedAlphaBar(who, schedule, s.t_prev) : 1.0;
    fill(s);
    plan.steps.push_back(s);
  }
  validatePlan(plan);
  return plan;
}

}  // namespace detail

// The DDPM ancestral sampler of the header comment. Throws InvalidArgument for a step count outside
// [0, T], a schedule with abar outside (0, 1) or an invalid clip range.
template <NoiseSchedule S>
[[nodiscard]] SamplingPlan makeDdpmPlan(const S& schedule, const DdpmOptions& options = {}) {
  return detail::buildPlan(
      "makeDdpmPlan", schedule, options.num_inference_steps, options.spacing, options.clip, [&](DenoisingStep& s) {
        const double alpha_tilde = s.alpha_bar / s.alpha_bar_prev;
        const double beta_tilde = 1.0 - alpha_tilde;
        const double one_minus = 1.0 - s.alpha_bar;
        s.coef_x0 = std::sqrt(s.alpha_bar_prev) * beta_tilde / one_minus;
        s.coef_x = std::sqrt(alpha_tilde) * (1.0 - s.alpha_bar_prev) / one_minus;
        s.coef_eps = 0.0;
        if (s.t_prev >= 0) {
          const double variance = options.variance == DdpmVariance::kFixedSmall
                                      ? std::max((1.0 - s.alpha_bar_prev) / one_minus * beta_tilde, 1e-20)
                                      : beta_tilde;
          s.sigma = std::sqrt(variance);
        }
      });
}

// The DDIM sampler of the header comment. Throws InvalidArgument for eta outside [0, 1], a step
// count outside [0, T], a schedule with abar outside (0, 1) or an invalid clip range.
template <NoiseSchedule S>
[[nodiscard]] SamplingPlan makeDdimPlan(const S& schedule, const DdimOptions& options = {}) {
  if (!(options.eta >= 0.0 && options.eta <= 1.0))
    throw InvalidArgument(formatMessage("makeDdimPlan: eta = ", options.eta, " is outside [0, 1]"));
  return detail::buildPlan("makeDdimPlan", schedule, options.num_inference_steps, options.spacing, options.clip,
                           [&](DenoisingStep& s) {
                             s.sigma = options.eta * std::sqrt((1.0 - s.alpha_bar_prev) / (1.0 - s.alpha_bar)) *
                                       std::sqrt(1.0 - s.alpha_bar / s.alpha_bar_prev);
                             s.coef_x0 = std::sqrt(s.alpha_bar_prev);
                             s.coef_x = 0.0;
                             // 1 - abar' - sigma^2 = (1 - abar') abar_t (1 / abar' - 1) / (1 - abar_t) >= 0;
                             // clamp the rounding.
                             s.coef_eps = std::sqrt(std::max(0.0, 1.0 - s.alpha_bar_prev - s.sigma * s.sigma));
                           });
}

namespace detail {

// x_prev = coef_x0 x0 + coef_x x_t + coef_eps eps (+ sigma noise): `x0` an array expression.
template <class Scalar, class X0>
void denoisingUpdate(const DenoisingStep& step, const X0& x0, ConstBatchRef<Scalar> x_t, ConstBatchRef<Scalar> eps,
                     ConstBatchRef<Scalar> noise, BatchRef<Scalar> x_prev) {
  const Scalar c0 = Scalar(step.coef_x0), cx = Scalar(step.coef_x), ce = Scalar(step.coef_eps);
  if (step.isStochastic())
    x_prev.array() = c0 * x0 + cx * x_t.array() + ce * eps.array() + Scalar(step.sigma) * noise.array();
  else
    x_prev.array() = c0 * x0 + cx * x_t.array() + ce * eps.array();
}

template <class Scalar>
void checkStepShapes(const char* who, const DenoisingStep& step, ConstBatchRef<Scalar> x_t, ConstBatchRef<Scalar> eps,
                     ConstBatchRef<Scalar> noise, ConstBatchRef<Scalar> x_prev) {
  const Index rows = x_t.rows(), cols = x_t.cols();
  checkBatch(who, "eps", eps.rows(), eps.cols(), rows, cols);
  checkBatch(who, "x_prev", x_prev.rows(), x_prev.cols(), rows, cols);
  if (step.isStochastic()) checkBatch(who, "noise", noise.rows(), noise.cols(), rows, cols);
}

}  // namespace detail

// One step of the plan on a batch (rows are samples): x_prev = step(x_t, eps, noise).
// x_t, eps and x_prev are B x D; noise is B x D when step.isStochastic() and is not read otherwise
// (it may then be empty). x_prev may be x_t itself (the update is coefficient-wise). Throws
// DimensionMismatch on sizes.
template <class Scalar>
void applyDenoisingStep(const DenoisingStep& step, const SampleClipping& clip, ConstBatchRef<Scalar> x_t,
                        ConstBatchRef<Scalar> eps, ConstBatchRef<Scalar> noise, BatchRef<Scalar> x_prev) {
  detail::checkStepShapes<Scalar>("applyDenoisingStep", step, x_t, eps, noise, x_prev);
  const Scalar inv_sqrt_ab = Scalar(1.0 / std::sqrt(step.alpha_bar));
  const Scalar sqrt_one_minus_ab = Scalar(std::sqrt(1.0 - step.alpha_bar));
  const auto x0_hat = (x_t.array() - sqrt_one_minus_ab * eps.array()) * inv_sqrt_ab;
  if (clip.enabled)
    detail::denoisingUpdate<Scalar>(step, x0_hat.max(Scalar(clip.lower)).min(Scalar(clip.upper)), x_t, eps, noise,
                                    x_prev);
  else
    detail::denoisingUpdate<Scalar>(step, x0_hat, x_t, eps, noise, x_prev);
}

// The same step with the clipped x0_hat written to `x0` (B x D scratch) and handed to project(x0),
// which may change it, before the update: how the sampler imposes a LinearConstraint.
template <class Scalar, class Project>
void applyDenoisingStep(const DenoisingStep& step, const SampleClipping& clip, ConstBatchRef<Scalar> x_t,
                        ConstBatchRef<Scalar> eps, ConstBatchRef<Scalar> noise, BatchRef<Scalar> x_prev,
                        BatchRef<Scalar> x0, Project&& project) {
  constexpr const char* kWho = "applyDenoisingStep";
  detail::checkStepShapes<Scalar>(kWho, step, x_t, eps, noise, x_prev);
  detail::checkBatch(kWho, "x0", x0.rows(), x0.cols(), x_t.rows(), x_t.cols());
  const Scalar inv_sqrt_ab = Scalar(1.0 / std::sqrt(step.alpha_bar));
  const Scalar sqrt_one_minus_ab = Scalar(std::sqrt(1.0 - step.alpha_bar));
  x0.array() = (x_t.array() - sqrt_one_minus_ab * eps.array()) * inv_sqrt_ab;
  if (clip.enabled) x0.array() = x0.array().max(Scalar(clip.lower)).min(Scalar(clip.upper));
  project(x0);
  detail::denoisingUpdate<Scalar>(step, x0.array(), x_t, eps, noise, x_prev);
}

// The vector-Jacobian product of applyDenoisingStep. For the cotangent g = dL/dx_prev it writes
//   g_x   = dL/dx_t with eps held fixed  = (coef_x0 m / sqrt(abar_t) + coef_x) g
//   g_eps = dL/deps                      = (coef_eps - coef_x0 m sqrt(1 - abar_t) / sqrt(abar_t)) g
// with m = 0 where clipping is on and x0_hat lies outside [lower, upper], else 1. The total
// dL/dx_t adds the model's noiseVjp(x_t, t, g_eps). All arguments are B x D; g_x and g_eps may be g.
// Throws DimensionMismatch on sizes.
template <class Scalar>
void denoisingStepVjp(const DenoisingStep& step, const SampleClipping& clip, ConstBatchRef<Scalar> x_t,
                      ConstBatchRef<Scalar> eps, ConstBatchRef<Scalar> g, BatchRef<Scalar> g_x,
                      BatchRef<Scalar> g_eps) {
  constexpr const char* kWho = "denoisingStepVjp";
  const Index rows = x_t.rows(), cols = x_t.cols();
  detail::checkBatch(kWho, "eps", eps.rows(), eps.cols(), rows, cols);
  detail::checkBatch(kWho, "g", g.rows(), g.cols(), rows, cols);
  detail::checkBatch(kWho, "g_x", g_x.rows(), g_x.cols(), rows, cols);
  detail::checkBatch(kWho, "g_eps", g_eps.rows(), g_eps.cols(), rows, cols);
  const Scalar inv_sqrt_ab = Scalar(1.0 / std::sqrt(step.alpha_bar));
  const Scalar sqrt_one_minus_ab = Scalar(std::sqrt(1.0 - step.alpha_bar));
  const Scalar c0 = Scalar(step.coef_x0), cx = Scalar(step.coef_x), ce = Scalar(step.coef_eps);
  if (!clip.enabled) {
    // Coefficient-wise and read before written, so g_x and g_eps may alias g.
    const Scalar ax = c0 * inv_sqrt_ab + cx, ae = ce - c0 * sqrt_one_minus_ab * inv_sqrt_ab;
    for (Index i = 0; i < rows; ++i)
      for (Index j = 0; j < cols; ++j) {
        const Scalar gij = g(i, j);
        g_x(i, j) = ax * gij;
        g_eps(i, j) = ae * gij;
      }
    return;
  }
  const Scalar lo = Scalar(clip.lower), hi = Scalar(clip.upper);
  for (Index i = 0; i < rows; ++i)
    for (Index j = 0; j < cols; ++j) {
      const Scalar x0 = (x_t(i, j) - sqrt_one_minus_ab * eps(i, j)) * inv_sqrt_ab;
      const Scalar gij = g(i, j);
      const Scalar through_x0 = (x0 >= lo && x0 <= hi) ? c0 * gij : Scalar(0);
      g_x(i, j) = through_x0 * inv_sqrt_ab + cx * gij;
      g_eps(i, j) = ce * gij - through_x0 * sqrt_one_minus_ab * inv_sqrt_ab;
    }
}

}  // namespace dse
