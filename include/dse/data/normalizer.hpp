#pragma once
// Per-dimension affine normalisation of actions and observations: x_normalised = (x - shift) / scale.
//
// Kinds:
//   kMinMax    shift = (max + min) / 2, scale = (max - min) / 2: the data maps onto [-1, 1]
//   kGaussian  shift = mean, scale = standard deviation
//   kIdentity  shift = 0, scale = 1
// A dimension with no spread gets scale 1, so it maps to 0 instead of dividing by zero.
//
// The normaliser is part of a policy: every policy of one composition must use the same one, or
// the weighted sum of their noise predictions adds numbers in different units. `requireSame`
// enforces that (dse::InvalidArgument naming both). Dimensions are per joint: a trajectory batch
// of horizon * dof columns is normalised waypoint by waypoint with the same dof-vector.

#include <cmath>
#include <string>
#include <utility>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"

namespace dse {

class Normalizer {
 public:
  enum class Kind : int { kIdentity = 0, kMinMax = 1, kGaussian = 2 };

  Normalizer() = default;

  Normalizer(Kind kind, Eigen::VectorXd shift, Eigen::VectorXd scale)
      : kind_(kind), shift_(std::move(shift)), scale_(std::move(scale)) {
    if (shift_.size() != scale_.size())
      throw DimensionMismatch(
          formatMessage("Normalizer: shift has ", shift_.size(), " entries, scale has ", scale_.size()));
    for (Index i = 0; i < scale_.size(); ++i) {
      if (!std::isfinite(shift_[i]))
        throw InvalidArgument(formatMessage("Normalizer: shift[", i, "] = ", shift_[i], " is not finite"));
      if (!std::isfinite(scale_[i]) || scale_[i] <= 0.0)
        throw InvalidArgument(formatMessage("Normalizer: scale[", i, "] = ", scale_[i], " is not positive"));
    }
  }

  static Normalizer identity(Index dim) {
    return {Kind::kIdentity, Eigen::VectorXd::Zero(dim), Eigen::VectorXd::Ones(dim)};
  }

  // Fits to `samples`, one row per sample with `dim` columns per waypoint (cols % dim == 0).
  template <class Derived>
  static Normalizer fit(Kind kind, const Eigen::MatrixBase<Derived>& samples, Index dim) {
    if (dim <= 0 || samples.cols() % dim != 0 || samples.rows() == 0)
      throw DimensionMismatch(formatMessage("Normalizer::fit: ", samples.rows(), " x ", samples.cols(),
                                            " samples do not split into waypoints of dimension ", dim));
    if (!samples.allFinite()) throw InvalidArgument("Normalizer::fit: samples contain NaN or Inf");
    if (kind == Kind::kIdentity) return identity(dim);
    const Index waypoints = samples.cols() / dim;
    Eigen::VectorXd lo = Eigen::VectorXd::Constant(dim, INFINITY), hi = -lo;
    Eigen::VectorXd sum = Eigen::VectorXd::Zero(dim), sum2 = Eigen::VectorXd::Zero(dim);
    for (Index r = 0; r < samples.rows(); ++r)
      for (Index k = 0; k < waypoints; ++k)
        for (Index j = 0; j < dim; ++j) {
          const double x = static_cast<double>(samples(r, k * dim + j));
          lo[j] = std::min(lo[j], x), hi[j] = std::max(hi[j], x);
          sum[j] += x, sum2[j] += x * x;
        }
    const double n = static_cast<double>(samples.rows() * waypoints);
    Eigen::VectorXd shift(dim), scale(dim);
    for (Index j = 0; j < dim; ++j) {
      if (kind == Kind::kMinMax) {
        shift[j] = 0.5 * (hi[j] + lo[j]);
        scale[j] = 0.5 * (hi[j] - lo[j]);
      } else {
        shift[j] = sum[j] / n;
        scale[j] = std::sqrt(std::max(0.0, sum2[j] / n - shift[j] * shift[j]));
      }
      if (!(scale[j] > 1e-12 * std::max(1.0, std::abs(shift[j])))) scale[j] = 1.0;
    }
    return {kind, std::move(shift), std::move(scale)};
  }

  [[nodiscard]] Kind kind() const { return kind_; }
  [[nodiscard]] Index dim() const { return shift_.size(); }
  [[nodiscard]] const Eigen::VectorXd& shift() const { return shift_; }
  [[nodiscard]] const Eigen::VectorXd& scale() const { return scale_; }

  // In place, for a batch whose columns are whole waypoints of dim() entries.
  template <class Scalar>
  void normalize(BatchRef<Scalar> batch) const {
    apply(batch, [](Scalar x, Scalar s, Scalar c) { return (x - s) / c; });
  }
  template <class Scalar>
  void denormalize(BatchRef<Scalar> batch) const {
    apply(batch, [](Scalar x, Scalar s, Scalar c) { return x * c + s; });
  }

  friend bool operator==(const Normalizer& a, const Normalizer& b) {
    return a.kind_ == b.kind_ && a.shift_.size() == b.shift_.size() && a.shift_ == b.shift_ && a.scale_ == b.scale_;
  }

  // Throws InvalidArgument unless `other` is this normaliser exactly; `what` names the pair.
  void requireSame(const Normalizer& other, const std::string& what) const {
    if (!(*this == other))
      throw InvalidArgument(formatMessage(what, ": normalisers differ (", describe(), " vs ", other.describe(),
                                          "); all composed policies must share one"));
  }

  [[nodiscard]] std::string describe() const {
    static constexpr const char* kNames[] = {"identity", "min-max", "gaussian"};
    std::string out = formatMessage(kNames[static_cast<int>(kind_)], " dim ", dim());
    if (dim() > 0) out += formatMessage(" shift[0] ", shift_[0], " scale[0] ", scale_[0]);
    return out;
  }

 private:
  template <class Scalar, class Op>
  void apply(BatchRef<Scalar> batch, Op op) const {
    const Index d = dim();
    if (d == 0 || batch.cols() % d != 0)
      throw DimensionMismatch(
          formatMessage("Normalizer: batch has ", batch.cols(), " columns, not a multiple of dim ", d));
    for (Index r = 0; r < batch.rows(); ++r)
      for (Index c = 0; c < batch.cols(); ++c)
        batch(r, c) = op(batch(r, c), static_cast<Scalar>(shift_[c % d]), static_cast<Scalar>(scale_[c % d]));
  }

  Kind kind_ = Kind::kIdentity;
  Eigen::VectorXd shift_;
  Eigen::VectorXd scale_;
};

}  // namespace dse
