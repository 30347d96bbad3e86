#pragma once
// What a trainer reports while it runs, and a default printer of one line per report.

#include <cmath>
#include <cstdio>
#include <functional>
#include <iostream>
#include <string>

namespace dse {

struct TrainingProgress {
  long long step = 0;             // optimiser steps taken so far
  long long total_steps = 0;      // steps the run is set up for
  double loss = 0.0;              // of the last minibatch
  double smoothed_loss = 0.0;     // exponentially smoothed, the plateau test's input
  double learning_rate = 0.0;     // of the last step
  double gradient_norm = 0.0;     // global norm before clipping
  double steps_per_second = 0.0;  // over the current run so far
  double eta_seconds = 0.0;       // to total_steps at that rate
};

using ProgressCallback = std::function<void(const TrainingProgress&)>;

// "1h02m", "3m07s", "12.4s"
inline std::string formatDuration(double seconds) {
  char buffer[32];
  if (!std::isfinite(seconds) || seconds < 0.0) return "?";
  const auto whole = static_cast<long long>(seconds);
  if (whole >= 3600)
    std::snprintf(buffer, sizeof buffer, "%lldh%02lldm", whole / 3600, whole / 60 % 60);
  else if (whole >= 60)
    std::snprintf(buffer, sizeof buffer, "%lldm%02llds", whole / 60, whole % 60);
  else
    std::snprintf(buffer, sizeof buffer, "%.1fs", seconds);
  return buffer;
}

// A callback printing, for example,
//   step   400/2000  loss 0.04123  smoothed 0.04518  lr 9.05e-04  |g| 0.412  812.3 steps/s  ETA 2.0s
// to `out` (which must outlive the callback).
inline ProgressCallback progressPrinter(std::ostream& out = std::cerr) {
  return [&out](const TrainingProgress& p) {
    char line[200];
    std::snprintf(line, sizeof line,
                  "step %6lld/%lld  loss %.5f  smoothed %.5f  lr %.2e  |g| %.3g  %.1f steps/s  ETA %s\n", p.step,
                  p.total_steps, p.loss, p.smoothed_loss, p.learning_rate, p.gradient_norm, p.steps_per_second,
                  formatDuration(p.eta_seconds).c_str());
    out << line << std::flush;
  };
}

}  // namespace dse
