#pragma once
// An exponential moving average of a parameter vector, the weights one usually samples with.
//
// Update n = 0, 1, 2, ... with the current parameters theta:
//   ema <- d_n ema + (1 - d_n) theta,   d_n = min(decay, (1 + n) / (10 + n))   (with warm-up)
//                                       d_n = decay                             (without)
// The warm-up (TensorFlow's num_updates rule) keeps the average from lagging far behind in short
// runs such as few-shot fine-tuning, where a fixed 0.999 would still mostly remember the start.
// Not thread-safe: one average per parameter vector.

#include <algorithm>
#include <cmath>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/training/parameter_passes.hpp"

namespace dse {

template <class Scalar>
class ParameterEma {
 public:
  // Starts the average at `initial`. InvalidArgument unless decay is in [0, 1).
  ParameterEma(const Eigen::Ref<const Vector<Scalar>>& initial, double decay, bool warm_up = true)
      : average_(initial), decay_(decay), warm_up_(warm_up) {
    if (!std::isfinite(decay) || decay < 0.0 || decay >= 1.0)
      throw InvalidArgument(formatMessage("ParameterEma: decay = ", decay, " is outside [0, 1)"));
  }

  // The decay used by update number n (0-based).
  [[nodiscard]] double decayAt(long long n) const {
    return warm_up_ ? std::min(decay_, (1.0 + static_cast<double>(n)) / (10.0 + static_cast<double>(n))) : decay_;
  }

  // DimensionMismatch unless params has as many entries as the average.
  void update(const Eigen::Ref<const Vector<Scalar>>& params) {
    if (params.size() != average_.size())
      throw DimensionMismatch(
          formatMessage("ParameterEma::update: got ", params.size(), " parameters, expected ", average_.size()));
    const Scalar d = nextDecay();
    forEachParameterSegment(average_.size(),
                            [&](Index begin, Index length) { blend(begin, length, params.data() + begin, d); });
    countUpdate();
  }

  // update() in pieces, for a pass that has the new parameters at hand block by block (the
  // trainer's Adam pass): blend(begin, n, params + begin, nextDecay()) over every entry, from any
  // threads on disjoint blocks, then countUpdate() once. The same bits as update().
  [[nodiscard]] Scalar nextDecay() const { return static_cast<Scalar>(decayAt(updates_)); }
  void blend(Index begin, Index n, const Scalar* params, Scalar d) {
    average_.segment(begin, n) =
        d * average_.segment(begin, n) + (Scalar(1) - d) * Eigen::Map<const Vector<Scalar>>(params, n);
  }
  void countUpdate() { ++updates_; }

  // Restarts the average at `params`, with the update count at 0.
  void reset(const Eigen::Ref<const Vector<Scalar>>& params) {
    average_ = params;
    updates_ = 0;
  }

  [[nodiscard]] const Vector<Scalar>& parameters() const { return average_; }
  [[nodiscard]] long long numUpdates() const { return updates_; }
  [[nodiscard]] double decay() const { return decay_; }

 private:
  Vector<Scalar> average_;
  double decay_;
  bool warm_up_;
  long long updates_ = 0;
};

}  // namespace dse
