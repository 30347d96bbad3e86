#pragma once
// The one check of a list of weights (control points, mixture components, composition members):
// every weight finite and >= 0, with a positive sum. Messages name the caller, the list and the
// first offending entry.

#include <cmath>
#include <cstddef>
#include <string_view>

#include "dse/batch.hpp"
#include "dse/error.hpp"

namespace dse {

// How far a list of weights may be from the simplex and still count as on it: |sum - 1| (and, for
// SimplexManifold's points, the most negative entry), absolute. One value for compositions and the
// weight search's manifold, so a point the search moves along the simplex stays a valid composition.
inline constexpr double kSimplexTolerance = 1e-9;

// Returns the sum of w[0 .. size) (an Eigen vector or a std::vector<double>). Throws
// InvalidArgument "<who>: <what>[i] = v is not a finite number >= 0" or "<who>: the <what> sum to
// S, need a positive sum".
template <class Weights>
double checkNonNegativeWeights(std::string_view who, std::string_view what, const Weights& w) {
  double sum = 0.0;
  for (std::size_t i = 0; i < static_cast<std::size_t>(w.size()); ++i) {
    const double v = static_cast<double>(w[static_cast<Index>(i)]);
    if (!(std::isfinite(v) && v >= 0.0))
      throw InvalidArgument(formatMessage(who, ": ", what, "[", i, "] = ", v, " is not a finite number >= 0"));
    sum += v;
  }
  if (!(sum > 0.0)) throw InvalidArgument(formatMessage(who, ": the ", what, " sum to ", sum, ", need a positive sum"));
  return sum;
}

}  // namespace dse
