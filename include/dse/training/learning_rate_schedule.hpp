#pragma once
// The learning rate of optimiser step s = 0, 1, 2, ...: linear warm-up, then cosine decay to a floor.
//
//   s <  W:       lr(s) = peak (s + 1) / W
//   W <= s < S:   lr(s) = floor + (peak - floor) (1 + cos(pi (s - W) / (S - W))) / 2
//   s >= S:       lr(s) = floor
// with W warm-up steps and S total steps. The first step already moves (peak / W, not 0), step W
// runs at the peak, and the rate approaches the floor at the last step. W = 0 skips the warm-up;
// floor = peak gives a constant rate after it.

#include <cmath>
#include <numbers>

#include "dse/error.hpp"

namespace dse {

class WarmupCosineSchedule {
 public:
  // InvalidArgument unless peak > 0, 0 <= floor <= peak (finite), 0 <= warmup_steps <= total_steps
  // and total_steps >= 1.
  WarmupCosineSchedule(double peak, int warmup_steps, int total_steps, double floor = 0.0)
      : peak_(peak), floor_(floor), warmup_(warmup_steps), total_(total_steps) {
    if (!std::isfinite(peak) || peak <= 0.0)
      throw InvalidArgument(formatMessage("WarmupCosineSchedule: peak = ", peak, " is not positive"));
    if (!std::isfinite(floor) || floor < 0.0 || floor > peak)
      throw InvalidArgument(
          formatMessage("WarmupCosineSchedule: floor = ", floor, " is outside [0, peak = ", peak, "]"));
    if (total_steps < 1)
      throw InvalidArgument(formatMessage("WarmupCosineSchedule: total_steps = ", total_steps, " < 1"));
    if (warmup_steps < 0 || warmup_steps > total_steps)
      throw InvalidArgument(formatMessage("WarmupCosineSchedule: warmup_steps = ", warmup_steps,
                                          " is outside [0, total_steps = ", total_steps, "]"));
  }

  // InvalidArgument for a negative step.
  [[nodiscard]] double operator()(long long step) const {
    if (step < 0) throw InvalidArgument(formatMessage("WarmupCosineSchedule: step = ", step, " < 0"));
    if (step < warmup_) return peak_ * static_cast<double>(step + 1) / warmup_;
    if (step >= total_) return floor_;
    const double progress = static_cast<double>(step - warmup_) / (total_ - warmup_);
    return floor_ + (peak_ - floor_) * 0.5 * (1.0 + std::cos(std::numbers::pi * progress));
  }

  [[nodiscard]] double peak() const { return peak_; }
  [[nodiscard]] double floor() const { return floor_; }
  [[nodiscard]] int warmupSteps() const { return warmup_; }
  [[nodiscard]] int totalSteps() const { return total_; }

 private:
  double peak_, floor_;
  int warmup_, total_;
};

}  // namespace dse
