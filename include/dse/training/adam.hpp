#pragma once
// Adam and AdamW (Kingma & Ba 2015; Loshchilov & Hutter 2019) on a flat parameter vector.
//
// Step k = 1, 2, ... with gradient g and learning rate lr:
//   theta <- theta (1 - lr lambda)                                  decoupled weight decay (AdamW)
//   m     <- beta1 m + (1 - beta1) g
//   v     <- beta2 v + (1 - beta2) g^2                              (element-wise)
//   theta <- theta - lr / (1 - beta1^k) * m / (sqrt(v / (1 - beta2^k)) + epsilon)
// which is PyTorch's torch.optim.AdamW (and torch.optim.Adam when lambda = 0). The moments are kept
// in Scalar, the bias corrections in double. Not thread-safe: one optimiser per parameter vector.

#include <algorithm>
#include <cmath>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/finite_scan.hpp"
#include "dse/training/parameter_passes.hpp"

namespace dse {

struct AdamOptions {
  double learning_rate = 1e-3;  // used by step() without an explicit rate
  double beta1 = 0.9;
  double beta2 = 0.999;
  double epsilon = 1e-8;
  double weight_decay = 0.0;  // lambda, decoupled; 0 gives plain Adam
};

namespace detail {
struct NoBlockHook {
  void operator()(Index, Index) const {}
};
}  // namespace detail

template <class Scalar>
class Adam {
 public:
  // InvalidArgument unless learning_rate >= 0, beta1 and beta2 in [0, 1), epsilon > 0,
  // weight_decay >= 0 (all finite) and num_parameters >= 0.
  explicit Adam(Index num_parameters, const AdamOptions& options = {}) : options_(options) {
    const auto finite = [](double x) { return std::isfinite(x); };
    if (num_parameters < 0) throw InvalidArgument(formatMessage("Adam: num_parameters = ", num_parameters, " < 0"));
    checkRate(options.learning_rate);
    if (!finite(options.beta1) || options.beta1 < 0.0 || options.beta1 >= 1.0)
      throw InvalidArgument(formatMessage("Adam: beta1 = ", options.beta1, " is outside [0, 1)"));
    if (!finite(options.beta2) || options.beta2 < 0.0 || options.beta2 >= 1.0)
      throw InvalidArgument(formatMessage("Adam: beta2 = ", options.beta2, " is outside [0, 1)"));
    if (!finite(options.epsilon) || options.epsilon <= 0.0)
      throw InvalidArgument(formatMessage("Adam: epsilon = ", options.epsilon, " is not positive"));
    if (!finite(options.weight_decay) || options.weight_decay < 0.0)
      throw InvalidArgument(formatMessage("Adam: weight_decay = ", options.weight_decay, " is negative"));
    m_.setZero(num_parameters);
    v_.setZero(num_parameters);
  }

  void step(Eigen::Ref<Vector<Scalar>> params, const Eigen::Ref<const Vector<Scalar>>& grad) {
    step(params, grad, options_.learning_rate);
  }

  // One step at `learning_rate` (e.g. a schedule's value). DimensionMismatch unless params and grad
  // have numParameters() entries; NumericalError if grad is not finite (state unchanged).
  void step(Eigen::Ref<Vector<Scalar>> params, const Eigen::Ref<const Vector<Scalar>>& grad, double learning_rate) {
    checkCall(params.size(), grad.size(), learning_rate);
    if (firstNonFinite(grad))
      throw NumericalError(formatMessage("Adam::step: the gradient of step ", steps_ + 1, " is not finite"));
    stepOnFiniteBlocks(params, learning_rate, [&](Index begin, Index, Scalar*) { return grad.data() + begin; });
  }

  // The same step with the gradient formed block by block, for a gradient kept as parts (a
  // trainer's row chunks) that is then never stored whole: gradient(begin, n, buffer) returns a
  // pointer to entries [begin, begin + n) of the gradient, written into buffer (kBlock entries, one
  // per thread) or kept elsewhere; n <= kBlock. The gradient must be finite, which the caller has
  // checked (the trainer by its norm): step() checks it. Same bits as step() on the whole gradient.
  //
  // after(begin, n), when given, runs on each block once it is updated, while the block is in L1: a
  // trainer's EMA and finite check ride on this pass instead of making passes of their own.
  template <class GradientBlock, class AfterBlock = detail::NoBlockHook>
  void stepOnFiniteBlocks(Eigen::Ref<Vector<Scalar>> params, double learning_rate, const GradientBlock& gradient,
                          const AfterBlock& after = {}) {
    checkCall(params.size(), m_.size(), learning_rate);
    ++steps_;
    const double k = static_cast<double>(steps_);
    const auto b1 = static_cast<Scalar>(options_.beta1), b2 = static_cast<Scalar>(options_.beta2);
    const auto step_size = static_cast<Scalar>(learning_rate / (1.0 - std::pow(options_.beta1, k)));
    const auto inv_correction2 = static_cast<Scalar>(1.0 / (1.0 - std::pow(options_.beta2, k)));
    const auto eps = static_cast<Scalar>(options_.epsilon);
    const auto decay = static_cast<Scalar>(1.0 - learning_rate * options_.weight_decay);
    // Block by block, so that the four vector passes over a block run while it is in L1 cache; the
    // blocks are shared out on currentThreadPool() (element-wise: the same bits on any pool).
    const Index size = m_.size();
    forEachParameterSegment(size, [&](Index first, Index length) {
      alignas(64) Scalar buffer[kBlock];
      for (Index begin = first; begin < first + length; begin += kBlock) {
        const Index n = std::min(kBlock, first + length - begin);
        auto p = params.segment(begin, n).array();
        const auto g = Eigen::Map<const Eigen::Array<Scalar, Eigen::Dynamic, 1>>(gradient(begin, n, buffer), n);
        auto m = m_.segment(begin, n).array();
        auto v = v_.segment(begin, n).array();
        if (options_.weight_decay > 0.0) p *= decay;
        m = b1 * m + (Scalar(1) - b1) * g;
        v = b2 * v + (Scalar(1) - b2) * g.square();
        p -= step_size * m / ((v * inv_correction2).sqrt() + eps);
        after(begin, n);
      }
    });
  }

  // Zeroes the moments and the step count.
  void reset() {
    m_.setZero();
    v_.setZero();
    steps_ = 0;
  }

  // The largest block stepOnFiniteBlocks asks for.
  static constexpr Index kBlock = 2048;

  [[nodiscard]] Index numParameters() const { return m_.size(); }
  [[nodiscard]] long long stepCount() const { return steps_; }
  [[nodiscard]] const Vector<Scalar>& firstMoment() const { return m_; }
  [[nodiscard]] const Vector<Scalar>& secondMoment() const { return v_; }
  [[nodiscard]] const AdamOptions& options() const { return options_; }

 private:
  void checkCall(Index params, Index grad, double learning_rate) const {
    if (params != m_.size() || grad != m_.size())
      throw DimensionMismatch(
          formatMessage("Adam::step: params has ", params, " and grad ", grad, " entries, expected ", m_.size()));
    checkRate(learning_rate);
  }
  static void checkRate(double rate) {
    if (!std::isfinite(rate) || rate < 0.0)
      throw InvalidArgument(formatMessage("Adam: learning rate = ", rate, " is not a finite number >= 0"));
  }

  AdamOptions options_;
  Vector<Scalar> m_, v_;
  long long steps_ = 0;
};

}  // namespace dse
