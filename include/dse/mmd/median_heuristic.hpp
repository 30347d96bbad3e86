#pragma once
// The median heuristic for the kernel width of MMD-FK (Gretton et al. 2012 use the median distance
// of the pooled sample).
//
// The median is taken over the horizon-averaged squared distances d2_m(z_i, z_j) of
// dse/mmd/fk_kernel.hpp, for every unordered pair i < j of the pooled set Z = X u Y and every
// control point m of positive weight: the same numbers the kernel is applied to. For an even count
// it is the mean of the two middle values.
//
// The suggested width is the rule  gamma = 2 / median(d2),  i.e. gamma / 2 * d2 = 1 at the median
// distance: the rational quadratic kernel is (1 + 1)^-2 = 1/4 there and the Gaussian e^-1, so
// about half of the pairs see each side of the kernel's shoulder. Choose gamma once (e.g. on the
// pooled demonstrations and baseline samples) and use the same value for every method compared.

#include <algorithm>
#include <cmath>
#include <vector>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/mmd/fk_features.hpp"

namespace dse {

namespace detail {
inline void requireSameLayout(const FkFeatures& a, const FkFeatures& b, const char* who) {
  if (a.horizon != b.horizon || a.weights.size() != b.weights.size() || a.weights != b.weights ||
      a.positions.cols() != b.positions.cols())
    throw DimensionMismatch(formatMessage(who, ": the two feature sets differ in layout (horizon ", a.horizon, " vs ",
                                          b.horizon, ", ", a.weights.size(), " vs ", b.weights.size(),
                                          " control points, or their weights)"));
}

inline void requireLayout(const FkFeatures& f, const char* who) {
  if (f.horizon < 1 || f.weights.size() < 1 || f.positions.cols() != f.weights.size() * f.horizon * 3)
    throw DimensionMismatch(formatMessage(who, ": features have ", f.positions.cols(),
                                          " columns, expected M * H * 3 = ", f.weights.size(), " * ", f.horizon,
                                          " * 3"));
  if (!f.positions.allFinite()) throw InvalidArgument(formatMessage(who, ": features are not all finite"));
}
}  // namespace detail

// The median of d2_m(z_i, z_j) over the pooled rows of x and y (as above). Throws DimensionMismatch
// if the layouts differ or are inconsistent, InvalidArgument for fewer than two pooled rows, no
// control point of positive weight, or non-finite features. Allocates one buffer of the distances.
[[nodiscard]] inline double medianSquaredDistance(const FkFeatures& x, const FkFeatures& y) {
  detail::requireLayout(x, "medianSquaredDistance");
  detail::requireLayout(y, "medianSquaredDistance");
  detail::requireSameLayout(x, y, "medianSquaredDistance");
  const Index total = x.count() + y.count();
  if (total < 2)
    throw InvalidArgument(formatMessage("medianSquaredDistance: needs at least 2 trajectories, got ", total));
  const Index block = x.horizon * 3;
  std::vector<Index> points;
  for (Index m = 0; m < x.numControlPoints(); ++m)
    if (x.weights[m] > 0.0) points.push_back(m);
  if (points.empty()) throw InvalidArgument("medianSquaredDistance: no control point has a positive weight");

  auto row = [&](Index i) { return i < x.count() ? x.positions.row(i) : y.positions.row(i - x.count()); };
  std::vector<double> d2;
  d2.reserve(static_cast<std::size_t>(total * (total - 1) / 2) * points.size());
  const double inv_h = 1.0 / static_cast<double>(x.horizon);
  for (Index i = 0; i < total; ++i)
    for (Index j = i + 1; j < total; ++j)
      for (const Index m : points)
        d2.push_back((row(i).segment(m * block, block) - row(j).segment(m * block, block)).squaredNorm() * inv_h);

  const auto middle = d2.begin() + static_cast<std::ptrdiff_t>(d2.size() / 2);
  std::nth_element(d2.begin(), middle, d2.end());
  if (d2.size() % 2 == 1) return *middle;
  return 0.5 * (*middle + *std::max_element(d2.begin(), middle));
}

// The median over the rows of one (already pooled) feature set.
[[nodiscard]] inline double medianSquaredDistance(const FkFeatures& pooled) {
  FkFeatures empty;
  empty.positions.resize(0, pooled.positions.cols());
  empty.weights = pooled.weights;
  empty.horizon = pooled.horizon;
  return medianSquaredDistance(pooled, empty);
}

// gamma = 2 / median(d2) from a median squared distance; throws NumericalError unless the median is
// positive and finite (all pooled trajectories coincide).
[[nodiscard]] inline double medianHeuristicGamma(double median_squared_distance) {
  if (!(median_squared_distance > 0.0) || !std::isfinite(median_squared_distance))
    throw NumericalError(formatMessage("medianHeuristicGamma: the median squared distance is ", median_squared_distance,
                                       "; the median heuristic needs distinct trajectories"));
  return 2.0 / median_squared_distance;
}

// gamma = 2 / medianSquaredDistance(x, y), over the pooled set x u y. Never pass one set twice:
// pooled with itself a set's zero self-distances lower the median; use the one-set form below.
[[nodiscard]] inline double medianHeuristicGamma(const FkFeatures& x, const FkFeatures& y) {
  return medianHeuristicGamma(medianSquaredDistance(x, y));
}

// gamma = 2 / the median over the distinct pairs of one set.
[[nodiscard]] inline double medianHeuristicGamma(const FkFeatures& set) {
  return medianHeuristicGamma(medianSquaredDistance(set));
}

}  // namespace dse
