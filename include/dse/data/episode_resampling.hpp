#pragma once
// Recorded episodes of different lengths resampled to one horizon: the rule of python/dse/
// episodes.py's resample (dse.resample_episode), so that the C++ readers (dse/hdf5) and the Python
// ones give the same trajectories.
//
// An episode is T >= 1 samples of dof joint positions (T x dof, row-major), with T time stamps or
// without. resampleEpisode returns `horizon` waypoints evenly spaced from its first sample to its
// last, in s: the time stamps (resampled "in time") or the sample index 0..T-1 ("in phase"):
//   grid_k = s_0 + k * (s_{T-1} - s_0) / (horizon - 1), the last exactly s_{T-1} (numpy.linspace);
//   each joint interpolated linearly between the two samples around grid_k (numpy.interp);
//   waypoint 0 and waypoint horizon-1 are the first and the last sample exactly (with horizon 1,
//   the one waypoint is the last sample, as in Python).
// Linear interpolation of a twice differentiable q(s) errs by at most h^2/8 max|q''| with h the
// longest step between samples. The arithmetic is numpy's, operation for operation, with every
// product rounded before it is added to (no fused multiply-add, which GCC would otherwise emit
// under -march=native): the same bits as numpy's x86-64 build (tests/hdf5 measure 0 difference).

#include <algorithm>
#include <cmath>
#include <span>
#include <string_view>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/finite_scan.hpp"
#include "dse/memory_budget.hpp"

namespace dse {

namespace detail {
// a * b rounded to a double before anything is added to it: the compiler may not fuse it with the
// addition that follows (numpy's own loops, built for baseline x86-64, do not either).
inline double roundedProduct(double a, double b) {
  volatile double product = a * b;
  return product;
}
}  // namespace detail

// How recorded episodes are resampled: kTime when every episode has time stamps, else kPhase
// (kAutomatic), or always one of them. A reader's result says which it used (kTime or kPhase).
enum class EpisodeTiming { kAutomatic, kTime, kPhase };

[[nodiscard]] inline const char* episodeTimingName(EpisodeTiming timing) {
  switch (timing) {
    case EpisodeTiming::kTime:
      return "time";
    case EpisodeTiming::kPhase:
      return "phase";
    case EpisodeTiming::kAutomatic:
      break;
  }
  return "automatic";
}

// "automatic", "time" or "phase"; InvalidArgument for another name.
[[nodiscard]] inline EpisodeTiming episodeTimingByName(std::string_view name) {
  for (const EpisodeTiming t : {EpisodeTiming::kAutomatic, EpisodeTiming::kTime, EpisodeTiming::kPhase})
    if (name == episodeTimingName(t)) return t;
  throw InvalidArgument(formatMessage("episode timing '", name, "' is not automatic, time or phase"));
}

// `horizon` waypoints (horizon x dof) of the episode `positions` (T x dof): in time when `times`
// (T strictly increasing finite stamps) is given, in phase when it is empty. InvalidArgument,
// its message starting with `who`, for an empty episode, a non-finite position, horizon < 1, one
// sample resampled to more than one waypoint, or time stamps of another count or not strictly
// increasing.
[[nodiscard]] inline Batch<double> resampleEpisode(ConstBatchRef<double> positions, Index horizon,
                                                   std::span<const double> times = {},
                                                   std::string_view who = "resampleEpisode") {
  const Index samples = positions.rows(), dof = positions.cols();
  if (samples < 1 || dof < 1)
    throw InvalidArgument(
        formatMessage(who, ": positions of shape (", samples, ", ", dof, "), expected (samples, dof)"));
  if (const auto bad = firstNonFinite(positions))
    throw InvalidArgument(
        formatMessage(who, ": sample ", bad->row, ", joint ", bad->col, " is ", positions(bad->row, bad->col)));
  if (horizon < 1) throw InvalidArgument(formatMessage(who, ": horizon = ", horizon, " < 1"));
  if (samples == 1) {
    if (horizon != 1)
      throw InvalidArgument(formatMessage(who, ": one sample cannot be resampled to ", horizon, " waypoints"));
    return positions;
  }
  checkMemoryBudget(who, "waypoints", horizon, dof * static_cast<Index>(sizeof(double)));
  Vector<double> source(samples);
  if (times.empty()) {
    for (Index i = 0; i < samples; ++i) source[i] = static_cast<double>(i);
  } else {
    if (static_cast<Index>(times.size()) != samples)
      throw InvalidArgument(formatMessage(who, ": ", times.size(), " time stamps for ", samples, " samples"));
    for (Index i = 0; i < samples; ++i) source[i] = times[static_cast<std::size_t>(i)];
    for (Index i = 1; i < samples; ++i)
      if (!std::isfinite(source[i]) || !(source[i] - source[i - 1] > 0.0))
        throw InvalidArgument(formatMessage(who, ": time stamps must increase strictly, sample ", i, " has ", source[i],
                                            " after ", source[i - 1]));
    if (!std::isfinite(source[0]))
      throw InvalidArgument(formatMessage(who, ": time stamps must be finite, sample 0 has ", source[0]));
  }

  // numpy.linspace(start, stop, horizon): k * step + start, the last exactly stop.
  const double start = source[0], stop = source[samples - 1], delta = stop - start;
  const Index div = horizon - 1;
  const double step = div > 0 ? delta / static_cast<double>(div) : 0.0;
  const auto grid = [&](Index k) {
    if (div == 0) return detail::roundedProduct(static_cast<double>(k), delta) + start;
    if (k == div) return stop;
    const double kk = static_cast<double>(k);
    if (step == 0.0) return detail::roundedProduct(kk / static_cast<double>(div), delta) + start;  // denormal steps
    return detail::roundedProduct(kk, step) + start;
  };
  // numpy.interp(grid, source, q_j), joint by joint.
  const double* s = source.data();
  Batch<double> out(horizon, dof);
  for (Index k = 0; k < horizon; ++k) {
    const double x = grid(k);
    // j with s[j] <= x < s[j+1]; -1 below the first sample, samples - 1 at or beyond the last.
    const Index j = static_cast<Index>(std::upper_bound(s, s + samples, x) - s) - 1;
    for (Index d = 0; d < dof; ++d) {
      if (j < 0) {
        out(k, d) = positions(0, d);
      } else if (j >= samples - 1) {
        out(k, d) = positions(samples - 1, d);
      } else if (s[j] == x) {
        out(k, d) = positions(j, d);
      } else {
        const double y0 = positions(j, d), y1 = positions(j + 1, d);
        const double slope = (y1 - y0) / (s[j + 1] - s[j]);
        double y = detail::roundedProduct(slope, x - s[j]) + y0;
        if (std::isnan(y)) {  // numpy: if nan in one direction, try the other
          y = detail::roundedProduct(slope, x - s[j + 1]) + y1;
          if (std::isnan(y) && y0 == y1) y = y0;
        }
        out(k, d) = y;
      }
    }
  }
  out.row(0) = positions.row(0);
  out.row(horizon - 1) = positions.row(samples - 1);
  return out;
}

}  // namespace dse
