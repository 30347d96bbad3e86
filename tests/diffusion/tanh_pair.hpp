#pragma once
// A two-member composition written from scratch for the composition suites' tests, each of its
// faults breaking one property: member i predicts eps_i = c_i tanh(a_t + b_i), (c, b) = (1, 0) and
// (-2, 1), and keeps its slopes c_i (1 - tanh^2) as its linearization.

#include <cstdint>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/diffusion/linearizing_composition.hpp"
#include "dse/erased_value.hpp"
#include "dse/error.hpp"

namespace dse::test {

struct TanhPair {
  using Scalar = double;
  enum class Fault {
    kNone,
    kIgnoresWeights,          // predictNoise sums the members with weights 1/2, 1/2
    kOffSimplex,              // weights (0.7, 0.7)
    kMoreWeightsThanMembers,  // three weights for two members
    kMemberNoiseDrifts,       // every member call adds 1e-12 more
    kOtherMembersVjp,         // memberNoiseVjp(i, lin) returns the other member's VJP
    kStaleLinearization,      // memberNoiseVjp(i, lin) reads the slopes the workspace last computed
  };
  struct Workspace {
    Batch<double> slopes;
    Batch<double> buffer;
  };

  explicit TanhPair(Fault f = Fault::kNone) : fault(f) {
    // Filled in place: GCC 12 misreads a fixed-size vector's copy into a dynamic one under AVX-512
    // as out of bounds (-Warray-bounds).
    if (f == Fault::kOffSimplex) w << 0.7, 0.7;
    if (f == Fault::kMoreWeightsThanMembers) {
      w.resize(3);
      w << 0.5, 0.25, 0.25;
    }
  }

  Fault fault = Fault::kNone;
  Eigen::VectorXd w = (Eigen::VectorXd(2) << 0.7, 0.3).finished();
  mutable std::uint64_t calls = 0;

  [[nodiscard]] Index actionDim() const { return 3; }
  [[nodiscard]] Index observationDim() const { return 0; }
  [[nodiscard]] Index numMembers() const { return 2; }
  [[nodiscard]] const Eigen::VectorXd& weights() const { return w; }
  static double scale(Index i) { return i == 0 ? 1.0 : -2.0; }
  static double shift(Index i) { return i == 0 ? 0.0 : 1.0; }

  void predictMemberNoise(Index i, ConstBatchRef<double> a_t, int, ConstBatchRef<double>, BatchRef<double> eps,
                          Workspace& ws) const {
    if (i < 0 || i >= 2) throw InvalidArgument("TanhPair: no such member");
    const auto th = (a_t.array() + shift(i)).tanh();
    eps = (scale(i) * th).matrix();
    if (fault == Fault::kMemberNoiseDrifts) eps.array() += 1e-12 * static_cast<double>(++calls);
    ws.slopes = (scale(i) * (1.0 - th.square())).matrix();
  }
  void predictNoise(ConstBatchRef<double> a_t, int t, ConstBatchRef<double> obs, BatchRef<double> eps,
                    Workspace& ws) const {
    const Eigen::Vector2d used =
        fault == Fault::kIgnoresWeights ? Eigen::Vector2d(0.5, 0.5) : Eigen::Vector2d(w.head<2>());
    eps.setZero();
    ws.buffer.resize(a_t.rows(), a_t.cols());
    for (Index i = 0; i < 2; ++i) {
      predictMemberNoise(i, a_t, t, obs, ws.buffer, ws);
      eps += used[i] * ws.buffer;
    }
  }
  void memberNoiseVjp(Index i, ConstBatchRef<double> a_t, int t, ConstBatchRef<double> obs,
                      ConstBatchRef<double> cotangent, BatchRef<double> grad, Workspace& ws) const {
    Batch<double> eps(a_t.rows(), a_t.cols());
    predictMemberNoise(i, a_t, t, obs, eps, ws);
    grad = (cotangent.array() * ws.slopes.array()).matrix();
  }
  void predictMemberNoise(Index i, ConstBatchRef<double> a_t, int t, ConstBatchRef<double> obs, BatchRef<double> eps,
                          Workspace& ws, ErasedValue& lin) const {
    predictMemberNoise(i, a_t, t, obs, eps, ws);
    lin.get<Batch<double>>() = ws.slopes;
  }
  void memberNoiseVjp(Index i, const ErasedValue& lin, ConstBatchRef<double> a_t, int t, ConstBatchRef<double> obs,
                      ConstBatchRef<double> cotangent, BatchRef<double> grad, Workspace& ws) const {
    if (fault == Fault::kOtherMembersVjp) return memberNoiseVjp(1 - i, a_t, t, obs, cotangent, grad, ws);
    const Batch<double>* slopes = lin.find<Batch<double>>();
    if (!slopes) throw InvalidArgument("TanhPair: no linearization recorded");
    grad = (cotangent.array() * (fault == Fault::kStaleLinearization ? ws.slopes : *slopes).array()).matrix();
  }
};
static_assert(LinearizingComposition<TanhPair>);

}  // namespace dse::test
