#pragma once
// The training steps a sampler visits when it takes n of the T training steps.
//
// The three spacings of diffusers' set_timesteps, with T = num_train_steps and n = num_inference_steps:
//   kLeading   t_k = (n - 1 - k) * floor(T / n)                    T=100, n=10: 90, 80, ..., 0
//   kTrailing  t_k = round(T - k * T / n) - 1                       T=100, n=10: 99, 89, ..., 9
//   kLinspace  t_k = round((n - 1 - k) * (T - 1) / (n - 1))         T=100, n=10: 99, 88, ..., 11, 0
// for k = 0..n-1. Rounding is half to even, as NumPy's round. "Leading" never visits T - 1, so its
// first step starts from pure noise at a step where the data still shows (Lin et al. 2023,
// arXiv 2305.08891, Table 2); "trailing" starts at T - 1.

#include <cmath>
#include <vector>

#include "dse/error.hpp"

namespace dse {

enum class TimestepSpacing { kLeading, kTrailing, kLinspace };

// Strictly decreasing steps in [0, T). Throws InvalidArgument unless T >= 1 and 1 <= n <= T.
[[nodiscard]] inline std::vector<int> inferenceTimesteps(int num_train_steps, int num_inference_steps,
                                                         TimestepSpacing spacing = TimestepSpacing::kLeading) {
  const int T = num_train_steps;
  const int n = num_inference_steps;
  if (T < 1) throw InvalidArgument(formatMessage("inferenceTimesteps: num_train_steps = ", T, " < 1"));
  if (n < 1 || n > T)
    throw InvalidArgument(
        formatMessage("inferenceTimesteps: num_inference_steps = ", n, " is outside [1, num_train_steps = ", T, "]"));
  std::vector<int> steps(static_cast<std::size_t>(n));
  // std::nearbyint rounds half to even in the default rounding mode, like numpy.round.
  switch (spacing) {
    case TimestepSpacing::kLeading: {
      const int stride = T / n;
      for (int k = 0; k < n; ++k) steps[k] = (n - 1 - k) * stride;
      break;
    }
    case TimestepSpacing::kTrailing: {
      const double stride = static_cast<double>(T) / n;
      for (int k = 0; k < n; ++k) steps[k] = static_cast<int>(std::nearbyint(T - k * stride)) - 1;
      break;
    }
    case TimestepSpacing::kLinspace: {
      const double stride = n == 1 ? 0.0 : static_cast<double>(T - 1) / (n - 1);
      // NumPy's linspace sets its last entry to the end point exactly.
      for (int k = 0; k < n; ++k) steps[k] = static_cast<int>(std::nearbyint((n - 1 - k) * stride));
      if (n > 1) steps[0] = T - 1;
      break;
    }
    default:
      throw InvalidArgument(formatMessage("inferenceTimesteps: unknown spacing ", static_cast<int>(spacing)));
  }
  return steps;
}

}  // namespace dse
