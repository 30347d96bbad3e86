#pragma once
// Noise schedules of the forward diffusion q(a_t | a_{t-1}) = N(sqrt(alpha_t) a_{t-1}, beta_t I).
//
// A NoiseSchedule S provides, for training steps t in [0, T):
//   s.numTrainSteps() -> int      T
//   s.beta(t)         -> double   beta_t in (0, 1)
//   s.alpha(t)        -> double   1 - beta_t
//   s.alphaBar(t)     -> double   prod_{k <= t} alpha_k
// Schedules are kept in double whatever the sampler's scalar: the coefficients of 100 or 1000
// products lose digits in float.
//
// BetaSchedule is the schedule given by its betas, with the two standard constructions:
//   linear(T, beta_start, beta_end)  betas = linspace(beta_start, beta_end, T)          (DDPM)
//   cosine(T, max_beta)              beta_t = min(1 - f(t+1)/f(t), max_beta),
//                                    f(t) = cos^2((t/T + 0.008)/1.008 * pi/2)  (squaredcos_cap_v2)

#include <algorithm>
#include <cmath>
#include <concepts>
#include <numbers>
#include <string>
#include <utility>
#include <vector>

#include "dse/error.hpp"

namespace dse {

template <class S>
concept NoiseSchedule = requires(const S& s, int t) {
  { s.numTrainSteps() } -> std::convertible_to<int>;
  { s.beta(t) } -> std::convertible_to<double>;
  { s.alpha(t) } -> std::convertible_to<double>;
  { s.alphaBar(t) } -> std::convertible_to<double>;
};

class BetaSchedule {
 public:
  enum class Kind { kLinear, kCosine, kCustom };

  // A schedule from explicit betas; every beta must be finite and in (0, 1).
  explicit BetaSchedule(std::vector<double> betas, Kind kind = Kind::kCustom) : betas_(std::move(betas)), kind_(kind) {
    if (betas_.empty()) throw InvalidArgument("BetaSchedule: betas must not be empty");
    alpha_bars_.resize(betas_.size());
    double product = 1.0;
    for (std::size_t t = 0; t < betas_.size(); ++t) {
      const double b = betas_[t];
      if (!std::isfinite(b) || b <= 0.0 || b >= 1.0)
        throw InvalidArgument(formatMessage("BetaSchedule: betas[", t, "] = ", b, " is outside (0, 1)"));
      product *= 1.0 - b;
      alpha_bars_[t] = product;
    }
  }

  static BetaSchedule linear(int num_train_steps, double beta_start = 1e-4, double beta_end = 0.02) {
    checkSteps(num_train_steps);
    std::vector<double> betas(static_cast<std::size_t>(num_train_steps));
    for (int t = 0; t < num_train_steps; ++t)
      betas[t] = num_train_steps == 1 ? beta_start : beta_start + (beta_end - beta_start) * t / (num_train_steps - 1);
    return BetaSchedule(std::move(betas), Kind::kLinear);
  }

  static BetaSchedule cosine(int num_train_steps, double max_beta = 0.999) {
    checkSteps(num_train_steps);
    if (!(max_beta > 0.0 && max_beta < 1.0))
      throw InvalidArgument(formatMessage("BetaSchedule::cosine: max_beta = ", max_beta, " is outside (0, 1)"));
    const auto f = [](double s) {
      const double c = std::cos((s + 0.008) / 1.008 * std::numbers::pi / 2.0);
      return c * c;
    };
    std::vector<double> betas(static_cast<std::size_t>(num_train_steps));
    const double T = num_train_steps;
    for (int t = 0; t < num_train_steps; ++t) betas[t] = std::min(1.0 - f((t + 1) / T) / f(t / T), max_beta);
    return BetaSchedule(std::move(betas), Kind::kCosine);
  }

  [[nodiscard]] int numTrainSteps() const { return static_cast<int>(betas_.size()); }
  [[nodiscard]] double beta(int t) const { return betas_[index(t)]; }
  [[nodiscard]] double alpha(int t) const { return 1.0 - betas_[index(t)]; }
  [[nodiscard]] double alphaBar(int t) const { return alpha_bars_[index(t)]; }
  [[nodiscard]] const std::vector<double>& betas() const { return betas_; }
  [[nodiscard]] Kind kind() const { return kind_; }

  friend bool operator==(const BetaSchedule& a, const BetaSchedule& b) { return a.betas_ == b.betas_; }

 private:
  static void checkSteps(int n) {
    if (n < 1) throw InvalidArgument(formatMessage("BetaSchedule: num_train_steps = ", n, " < 1"));
  }
  std::size_t index(int t) const {
    if (t < 0 || t >= numTrainSteps())
      throw InvalidArgument(formatMessage("BetaSchedule: step t = ", t, " is outside [0, ", numTrainSteps(), ")"));
    return static_cast<std::size_t>(t);
  }

  std::vector<double> betas_;
  std::vector<double> alpha_bars_;
  Kind kind_;
};

static_assert(NoiseSchedule<BetaSchedule>);

}  // namespace dse
