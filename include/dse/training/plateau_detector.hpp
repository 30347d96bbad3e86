#pragma once
// When training has stopped making progress: an exponentially smoothed loss and the step of its
// last relative improvement. The smoothed loss starts at the first loss; it improves when it falls
// below (1 - tolerance) times its best value so far, and the run is on a plateau once `patience`
// steps have passed without an improvement (never with patience 0).

#include <cmath>
#include <limits>

namespace dse {

class PlateauDetector {
 public:
  PlateauDetector(int patience, double tolerance, double smoothing)
      : patience_(patience), tolerance_(tolerance), smoothing_(smoothing) {}

  // Records the loss of optimiser step `step` (1 for the first).
  void update(double loss, long long step) {
    smoothed_ = std::isnan(smoothed_) ? loss : smoothing_ * smoothed_ + (1.0 - smoothing_) * loss;
    if (std::isnan(best_) || smoothed_ < best_ * (1.0 - tolerance_)) {
      best_ = smoothed_;
      last_improvement_ = step;
    }
  }

  // True once `step` is `patience` or more steps after the last improvement.
  [[nodiscard]] bool onPlateau(long long step) const { return patience_ > 0 && step - last_improvement_ >= patience_; }

  // NaN before the first update.
  [[nodiscard]] double smoothedLoss() const { return smoothed_; }

  // Forgets every loss seen.
  void reset() {
    smoothed_ = best_ = std::numeric_limits<double>::quiet_NaN();
    last_improvement_ = 0;
  }

 private:
  int patience_;
  double tolerance_, smoothing_;
  double smoothed_ = std::numeric_limits<double>::quiet_NaN();
  double best_ = std::numeric_limits<double>::quiet_NaN();
  long long last_improvement_ = 0;
};

}  // namespace dse
