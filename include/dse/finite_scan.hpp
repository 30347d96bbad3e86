#pragma once
// The one scan for non-finite numbers: which entry of a matrix or vector is the first NaN or Inf,
// so that every check of outside numbers (datasets, configurations, features, parameters,
// samples) can name it.

#include <cmath>
#include <optional>
#include <type_traits>

#include <Eigen/Core>

#include "dse/batch.hpp"

namespace dse {

struct MatrixEntry {
  Index row = 0;
  Index col = 0;
};

// The first non-finite entry of m in row-major order, or nullopt when all are finite. Works for
// float, double and ceres::Jet (found by argument-dependent lookup of isfinite).
template <class Derived>
[[nodiscard]] std::optional<MatrixEntry> firstNonFinite(const Eigen::DenseBase<Derived>& m) {
  using Scalar = typename Derived::Scalar;
  if constexpr (std::is_floating_point_v<Scalar>)
    if (m.allFinite()) return std::nullopt;
  using std::isfinite;
  for (Index i = 0; i < m.rows(); ++i)
    for (Index j = 0; j < m.cols(); ++j)
      if (!isfinite(m.derived().coeff(i, j))) return MatrixEntry{i, j};
  return std::nullopt;
}

}  // namespace dse
