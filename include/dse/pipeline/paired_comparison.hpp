#pragma once
// Paired comparison of two methods over seeds, for the few-shot tables. Seed s gives both methods
// the same demonstrations, reference and noise tapes, so the per-seed differences a_s - b_s are
// what can tell the methods apart, not the spread of either. Scores are MMD^2_u-FK, whose floor f
// (what a sampler of the skill itself scores, FloorDraws) is near zero and may be negative: a
// relative change is taken of the excess over the floor, never of the raw values.
//
//   difference   mean_s (a_s - b_s), with a bootstrap 95 % percentile interval (seeds resampled)
//   reduction    1 - mean(a - f) / mean(b - f), with its bootstrap interval over the same resamples;
//                NaN when b's mean excess is not positive
//   sign test    the exact two-sided binomial test of the signs of a_s - b_s, ties dropped

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <span>
#include <tuple>
#include <utility>
#include <vector>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/rng.hpp"

namespace dse {

struct PairedComparison {
  static constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  Index seeds = 0;
  double excess_a = kNaN, excess_b = kNaN;  // mean_s (x_s - floor)
  double difference = kNaN, difference_low = kNaN, difference_high = kNaN;
  double reduction = kNaN, reduction_low = kNaN, reduction_high = kNaN;
  Index a_lower = 0, b_lower = 0;  // seeds where a < b, and where a > b
  double sign_p = 1.0;

  // The 95 % interval of the difference excludes zero.
  [[nodiscard]] bool significant() const { return difference_high < 0.0 || difference_low > 0.0; }
};

// P(|X - n/2| >= |k - n/2|) for X ~ Binomial(n, 1/2): the two-sided sign test of k of n.
[[nodiscard]] inline double signTestP(Index k, Index n) {
  if (n == 0) return 1.0;
  const Index tail = std::min(k, n - k);
  double p = 0.0, term = std::pow(0.5, static_cast<double>(n));  // C(n, 0) / 2^n
  for (Index i = 0; i <= tail; ++i) {
    p += term;
    term *= static_cast<double>(n - i) / static_cast<double>(i + 1);
  }
  return std::min(1.0, 2.0 * p);
}

// a and b: one score per seed, same length >= 2. InvalidArgument otherwise, or for a non-finite
// score or floor, or fewer than 100 resamples.
[[nodiscard]] inline PairedComparison comparePaired(std::span<const double> a, std::span<const double> b, double floor,
                                                    Index resamples = 10000, std::uint64_t seed = 0x9a12ed) {
  if (a.size() != b.size() || a.size() < 2)
    throw InvalidArgument(
        formatMessage("comparePaired: ", a.size(), " and ", b.size(), " scores; need two equal lists of >= 2"));
  if (resamples < 100) throw InvalidArgument(formatMessage("comparePaired: ", resamples, " resamples < 100"));
  if (!std::isfinite(floor)) throw InvalidArgument(formatMessage("comparePaired: the floor is ", floor));
  for (std::size_t s = 0; s < a.size(); ++s)
    if (!std::isfinite(a[s]) || !std::isfinite(b[s]))
      throw InvalidArgument(formatMessage("comparePaired: seed ", s, " scores ", a[s], " and ", b[s]));
  const auto n = static_cast<Index>(a.size());
  PairedComparison c;
  c.seeds = n;
  const auto stats = [&](const std::vector<Index>& pick, double& difference, double& reduction) {
    double sa = 0.0, sb = 0.0;
    for (const Index s : pick)
      sa += a[static_cast<std::size_t>(s)] - floor, sb += b[static_cast<std::size_t>(s)] - floor;
    difference = (sa - sb) / static_cast<double>(pick.size());
    reduction = sb > 0.0 ? 1.0 - sa / sb : PairedComparison::kNaN;
    return std::pair{sa / static_cast<double>(pick.size()), sb / static_cast<double>(pick.size())};
  };
  std::vector<Index> pick(static_cast<std::size_t>(n));
  for (Index s = 0; s < n; ++s) pick[static_cast<std::size_t>(s)] = s;
  std::tie(c.excess_a, c.excess_b) = stats(pick, c.difference, c.reduction);
  for (Index s = 0; s < n; ++s) {
    const double d = a[static_cast<std::size_t>(s)] - b[static_cast<std::size_t>(s)];
    c.a_lower += d < 0.0;
    c.b_lower += d > 0.0;
  }
  c.sign_p = signTestP(c.a_lower, c.a_lower + c.b_lower);

  Rng rng(seed);
  std::vector<double> differences, reductions;
  for (Index r = 0; r < resamples; ++r) {
    for (auto& s : pick) s = static_cast<Index>(rng.below(static_cast<std::uint64_t>(n)));
    double d = 0.0, red = 0.0;
    stats(pick, d, red);
    differences.push_back(d);
    if (std::isfinite(red)) reductions.push_back(red);
  }
  const auto percentile = [](std::vector<double>& v, double q) {
    const auto k = static_cast<std::size_t>(
        std::clamp(q * static_cast<double>(v.size() - 1), 0.0, static_cast<double>(v.size() - 1)));
    std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
    return v[k];
  };
  c.difference_low = percentile(differences, 0.025);
  c.difference_high = percentile(differences, 0.975);
  // The reduction's interval only when (nearly) every resample has a positive excess of b.
  if (std::isfinite(c.reduction) && reductions.size() * 100 >= static_cast<std::size_t>(resamples) * 99) {
    c.reduction_low = percentile(reductions, 0.025);
    c.reduction_high = percentile(reductions, 0.975);
  }
  return c;
}

}  // namespace dse
