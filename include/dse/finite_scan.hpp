#pragma once
// The one scan for non-finite numbers: which entry of a matrix or vector is the first NaN or Inf,
// so that every check of outside numbers (datasets, configurations, features, parameters,
// samples) can name it.

#include <cmath>
#include <limits>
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
  if constexpr (std::is_floating_point_v<Scalar>) {
    // Counting |x| <= max along the storage order vectorises; NaN and infinity are not counted.
    const Derived& d = m.derived();
    const Index outer = Derived::IsRowMajor ? d.rows() : d.cols(), inner = Derived::IsRowMajor ? d.cols() : d.rows();
    Index finite = 0;
    for (Index o = 0; o < outer; ++o)
      for (Index i = 0; i < inner; ++i)
        finite += std::abs(Derived::IsRowMajor ? d.coeff(o, i) : d.coeff(i, o)) <= std::numeric_limits<Scalar>::max();
    if (finite == d.size()) return std::nullopt;
  }
  using std::isfinite;
  for (Index i = 0; i < m.rows(); ++i)
    for (Index j = 0; j < m.cols(); ++j)
      if (!isfinite(m.derived().coeff(i, j))) return MatrixEntry{i, j};
  return std::nullopt;
}

}  // namespace dse
