#pragma once
// Common random numbers for a sampling plan: the initial noise x_T and the noise z_k of every
// stochastic step, drawn once from a seed and replayed by the sampler. A sample set is then a
// deterministic function of (model and its weights, tape, observations), so an objective of the
// composition weights changes only with the weights (common random numbers).
//
// Row i of every block comes from its own stream Rng(seed, i): x_T(i, :) first, then z_k(i, :) for
// each stochastic step k in plan order. Rows are therefore independent of the batch size (the
// first 50 rows of a 100-row tape equal a 50-row tape of the same seed and plan) and of the
// number of threads that fill them.
//
// Thread-safety: const access is safe from any number of threads; redraw() is not.

#include <algorithm>
#include <cstdint>
#include <vector>

#include "dse/batch.hpp"
#include "dse/diffusion/sampling_plan.hpp"
#include "dse/error.hpp"
#include "dse/rng.hpp"
#include "dse/thread_pool.hpp"

namespace dse {

template <class Scalar>
class NoiseTape {
 public:
  // A tape of `rows` samples of `cols` entries for `plan` (validated; InvalidArgument if invalid).
  // Throws InvalidArgument unless rows >= 1 and cols >= 1.
  NoiseTape(const SamplingPlan& plan, Index rows, Index cols, std::uint64_t seed,
            ThreadPool& pool = currentThreadPool())
      : initial_(checkedRows(rows), checkedCols(cols)) {
    validatePlan(plan);
    stochastic_.reserve(plan.steps.size());
    steps_.resize(plan.steps.size());
    for (std::size_t k = 0; k < plan.steps.size(); ++k) {
      stochastic_.push_back(plan.steps[k].isStochastic());
      if (stochastic_.back()) steps_[k].resize(rows, cols);
    }
    redraw(seed, pool);
  }

  // Draws new numbers from `seed` into the same buffers (no allocation).
  void redraw(std::uint64_t seed, ThreadPool& pool = currentThreadPool()) {
    seed_ = seed;
    const Index n = rows();
    const Index tasks = (n + kRowsPerTask - 1) / kRowsPerTask;
    pool.parallelFor(tasks, [&](Index task, int) {
      const Index end = std::min(n, (task + 1) * kRowsPerTask);
      for (Index i = task * kRowsPerTask; i < end; ++i) drawRow(i);
    });
  }

  [[nodiscard]] Index rows() const { return initial_.rows(); }
  [[nodiscard]] Index cols() const { return initial_.cols(); }
  [[nodiscard]] Index numSteps() const { return static_cast<Index>(steps_.size()); }
  [[nodiscard]] std::uint64_t seed() const { return seed_; }

  // x_T, rows() x cols().
  [[nodiscard]] const Batch<Scalar>& initial() const { return initial_; }

  // Whether plan step k draws noise. Throws InvalidArgument for k outside [0, numSteps()).
  [[nodiscard]] bool hasStepNoise(Index k) const { return stochastic_[index(k)]; }

  // z_k, rows() x cols() if step k is stochastic, else empty (0 x 0). Throws InvalidArgument for
  // k outside [0, numSteps()).
  [[nodiscard]] const Batch<Scalar>& stepNoise(Index k) const { return steps_[index(k)]; }

 private:
  static constexpr Index kRowsPerTask = 64;

  static Index checkedRows(Index rows) {
    if (rows < 1) throw InvalidArgument(formatMessage("NoiseTape: rows = ", rows, " < 1"));
    return rows;
  }
  static Index checkedCols(Index cols) {
    if (cols < 1) throw InvalidArgument(formatMessage("NoiseTape: cols = ", cols, " < 1"));
    return cols;
  }

  std::size_t index(Index k) const {
    if (k < 0 || k >= numSteps())
      throw InvalidArgument(formatMessage("NoiseTape: step ", k, " is outside [0, ", numSteps(), ")"));
    return static_cast<std::size_t>(k);
  }

  void drawRow(Index i) {
    Rng rng(seed_, static_cast<std::uint64_t>(i));
    const Index d = cols();
    for (Index j = 0; j < d; ++j) initial_(i, j) = static_cast<Scalar>(rng.normal());
    for (std::size_t k = 0; k < steps_.size(); ++k)
      if (stochastic_[k])
        for (Index j = 0; j < d; ++j) steps_[k](i, j) = static_cast<Scalar>(rng.normal());
  }

  Batch<Scalar> initial_;
  std::vector<Batch<Scalar>> steps_;
  std::vector<char> stochastic_;
  std::uint64_t seed_ = 0;
};

}  // namespace dse
