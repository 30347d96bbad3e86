#pragma once
// DdpmTrainer: trains a TrainableModel to predict the noise of the DDPM forward process.
//
// One step draws a minibatch of B rows from the dataset (indices uniform with replacement), a step
// t_i uniform in [0, T) and a noise eps_i ~ N(0, I) per row (Box-Muller on Rng uniforms), takes
// the gradient of the mean epsilon loss (dse/training/ddpm_loss.hpp), optionally clips its global
// norm, and applies one Adam/AdamW step at the learning rate of a warm-up + cosine schedule over
// `steps`; an optional EMA of the parameters follows. The dataset is given normalised
// (dse::Normalizer): trajectories N x actionDim and observations N x observationDim, one row per
// sample.
//
// Determinism: the minibatch is split into ceil(B / kRowsPerChunk) row chunks with bounds that
// depend only on B. Chunk c of step k draws its rows, steps and noise from its own stream
// Rng(seed, k * chunks + c) and computes its gradient into its own vector with its own workspace;
// the chunks run on dse::currentThreadPool() (DdpmTrainerOptions::pool) and their gradients are summed in chunk order. The
// same seed therefore gives the same parameters bit for bit, whatever the number of threads.
//
// The trainer holds a reference to the model, which must outlive it, and writes the parameters
// into it after every step. It copies the dataset (cast to the model's scalar once). Not
// thread-safe: one trainer per model, driven from one thread.

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>
#include <optional>
#include <sstream>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/diffusion/noise_schedule.hpp"
#include "dse/error.hpp"
#include "dse/rng.hpp"
#include "dse/thread_pool.hpp"
#include "dse/training/adam.hpp"
#include "dse/training/ddpm_loss.hpp"
#include "dse/training/ema.hpp"
#include "dse/training/gradient_clipping.hpp"
#include "dse/training/learning_rate_schedule.hpp"
#include "dse/training/trainable_model.hpp"
#include "dse/training/training_progress.hpp"

namespace dse {

struct DdpmTrainerOptions {
  int steps = 1000;                // optimiser steps of a full run; also the cosine schedule's length
  Index batch_size = 256;          // rows per minibatch
  double learning_rate = 1e-3;     // the schedule's peak
  int warmup_steps = 0;            // linear warm-up, in [0, steps]
  double min_learning_rate = 0.0;  // the cosine floor; = learning_rate for a constant rate
  double weight_decay = 0.0;       // AdamW's decoupled decay; 0 gives Adam
  double beta1 = 0.9, beta2 = 0.999, epsilon = 1e-8;
  double clip_norm = 0.0;          // global-norm clipping threshold; 0 turns clipping off
  double ema_decay = 0.0;          // EMA of the parameters (with warm-up); 0 turns it off
  std::uint64_t seed = 0;
  // Plateau stop: train() ends once the smoothed loss has not fallen below (1 - tolerance) times its
  // best value for `plateau_patience` consecutive steps. 0 turns it off.
  int plateau_patience = 0;
  double plateau_tolerance = 1e-3;
  double loss_smoothing = 0.98;    // smoothed <- s smoothed + (1 - s) loss, started at the first loss
  int progress_every = 0;          // report every k steps (and at the end); 0 for none
  ProgressCallback progress;       // e.g. dse::progressPrinter(); empty for none
  ThreadPool* pool = nullptr;      // the steps (the model's passes too) run on it; nullptr: currentThreadPool()
};

struct TrainingSummary {
  long long steps = 0;             // optimiser steps taken in total
  double final_loss = 0.0;         // of the last minibatch
  double smoothed_loss = 0.0;
  bool stopped_on_plateau = false;
  double seconds = 0.0;            // wall time of the train() call
};

template <TrainableModel M>
class DdpmTrainer {
 public:
  using Scalar = typename M::Scalar;
  static constexpr Index kRowsPerChunk = 128;

  // InvalidArgument / DimensionMismatch for options outside their documented domain, a dataset
  // whose columns differ from the model's actionDim / observationDim, row counts that differ, an
  // empty or non-finite dataset.
  template <NoiseSchedule S>
  DdpmTrainer(M& model, const S& schedule, ConstBatchRef<double> trajectories,
              ConstBatchRef<double> observations, DdpmTrainerOptions options = {})
      : model_(model),
        schedule_(copySchedule(schedule)),
        options_(checked(std::move(options))),
        learning_rate_(options_.learning_rate, options_.warmup_steps, std::max(options_.steps, 1),
                       options_.min_learning_rate),
        adam_(model.numParameters(), AdamOptions{options_.learning_rate, options_.beta1,
                                                 options_.beta2, options_.epsilon,
                                                 options_.weight_decay}),
        params_(model.parameters()),
        grad_(Vector<Scalar>::Zero(model.numParameters())) {
    const Index n = trajectories.rows(), a = model.actionDim(), o = model.observationDim();
    if (n == 0) throw InvalidArgument("DdpmTrainer: the dataset is empty");
    if (trajectories.cols() != a)
      throw DimensionMismatch(detail::message("DdpmTrainer: trajectories have ", trajectories.cols(),
                                              " columns, the model's actionDim is ", a));
    if (observations.cols() != o || (o > 0 && observations.rows() != n))
      throw DimensionMismatch(detail::message("DdpmTrainer: observations are ", observations.rows(), " x ",
                                              observations.cols(), ", expected ", n, " x ", o));
    if (!trajectories.allFinite()) throw InvalidArgument("DdpmTrainer: trajectories contain NaN or Inf");
    if (o > 0 && !observations.allFinite())
      throw InvalidArgument("DdpmTrainer: observations contain NaN or Inf");
    trajectories_ = trajectories.template cast<Scalar>();
    observations_.resize(n, o);
    if (o > 0) observations_ = observations.template cast<Scalar>();
    if (options_.ema_decay > 0.0) ema_.emplace(params_, options_.ema_decay);

    const Index batch = options_.batch_size;
    const Index chunks = (batch + kRowsPerChunk - 1) / kRowsPerChunk;
    chunks_.resize(static_cast<std::size_t>(chunks));
    for (Index c = 0; c < chunks; ++c) {
      Chunk& chunk = chunks_[static_cast<std::size_t>(c)];
      const Index rows = (c + 1) * batch / chunks - c * batch / chunks;
      chunk.a0.resize(rows, a);
      chunk.obs.resize(rows, o);
      chunk.eps.resize(rows, a);
      chunk.uniform_a.resize((rows * a + 1) / 2);
      chunk.uniform_b.resize((rows * a + 1) / 2);
      chunk.t.resize(static_cast<std::size_t>(rows));
      chunk.grad.setZero(model.numParameters());
    }
  }

  // Fine-tuning: continue from `pretrained`'s parameters with a fresh optimiser, EMA and step
  // count. InvalidArgument unless its architecture equals the trained model's.
  void startFrom(const M& pretrained) {
    if (!(pretrained.architecture() == model_.architecture()))
      throw InvalidArgument(detail::message("DdpmTrainer::startFrom: the pretrained model's architecture ",
                                            describe(pretrained.architecture()), " differs from ",
                                            describe(model_.architecture())));
    params_ = pretrained.parameters();
    model_.setParameters(params_);
    adam_.reset();
    if (ema_) ema_->reset(params_);
    steps_ = 0;
    smoothed_ = best_ = std::numeric_limits<double>::quiet_NaN();
    last_improvement_ = 0;
  }

  // One optimiser step; returns the minibatch loss. NumericalError if the loss or the gradient is
  // not finite (the model keeps its previous parameters).
  double step() {
    const auto chunks = static_cast<Index>(chunks_.size());
    const double weight = 1.0 / (static_cast<double>(options_.batch_size) *
                                 static_cast<double>(model_.actionDim()));
    const auto stream0 = static_cast<std::uint64_t>(steps_) * static_cast<std::uint64_t>(chunks);
    const ThreadPoolScope scope(options_.pool);
    currentThreadPool().parallelFor(chunks, [&](Index c, int) {
      Chunk& chunk = chunks_[static_cast<std::size_t>(c)];
      Rng rng(options_.seed, stream0 + static_cast<std::uint64_t>(c));
      drawMinibatch(chunk, rng);
      chunk.grad.setZero();
      chunk.loss = ddpmLoss(model_, schedule_, chunk.a0, chunk.obs, chunk.t, chunk.eps, chunk.ws,
                            &chunk.grad, weight);
    });
    double loss = 0.0;
    for (const Chunk& chunk : chunks_) loss += chunk.loss;
    if (!std::isfinite(loss))
      throw NumericalError(detail::message("DdpmTrainer: the loss of step ", steps_ + 1, " is ", loss));
    reduceGradients();
    last_gradient_norm_ = options_.clip_norm > 0.0
                              ? clipGradientNorm(grad_, options_.clip_norm)
                              : std::sqrt(grad_.template cast<double>().squaredNorm());
    if (!std::isfinite(last_gradient_norm_))
      throw NumericalError(detail::message("DdpmTrainer: the gradient of step ", steps_ + 1, " is not finite"));
    last_learning_rate_ = learning_rate_(steps_);
    adam_.step(params_, grad_, last_learning_rate_);
    model_.setParameters(params_);
    if (ema_) ema_->update(params_);
    ++steps_;
    last_loss_ = loss;
    smoothed_ = std::isnan(smoothed_) ? loss
                                      : options_.loss_smoothing * smoothed_ + (1.0 - options_.loss_smoothing) * loss;
    if (std::isnan(best_) || smoothed_ < best_ * (1.0 - options_.plateau_tolerance)) {
      best_ = smoothed_;
      last_improvement_ = steps_;
    }
    return loss;
  }

  // Steps until `steps` have been taken in total or the plateau test fires, reporting progress as
  // configured.
  TrainingSummary train() {
    using Clock = std::chrono::steady_clock;
    const auto start = Clock::now();
    const long long first = steps_;
    TrainingSummary summary;
    while (steps_ < options_.steps) {
      step();
      summary.stopped_on_plateau = onPlateau();
      const bool last = steps_ == options_.steps || summary.stopped_on_plateau;
      if (options_.progress && options_.progress_every > 0 &&
          (steps_ % options_.progress_every == 0 || last)) {
        const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
        const double rate = seconds > 0.0 ? static_cast<double>(steps_ - first) / seconds : 0.0;
        options_.progress(TrainingProgress{steps_, options_.steps, last_loss_, smoothed_,
                                           last_learning_rate_, last_gradient_norm_, rate,
                                           rate > 0.0 ? static_cast<double>(options_.steps - steps_) / rate : 0.0});
      }
      if (summary.stopped_on_plateau) break;
    }
    summary.steps = steps_;
    summary.final_loss = last_loss_;
    summary.smoothed_loss = smoothed_;
    summary.seconds = std::chrono::duration<double>(Clock::now() - start).count();
    return summary;
  }

  // True once the smoothed loss has not improved by the relative tolerance for plateau_patience
  // steps (never when the patience is 0).
  [[nodiscard]] bool onPlateau() const {
    return options_.plateau_patience > 0 && steps_ - last_improvement_ >= options_.plateau_patience;
  }

  [[nodiscard]] long long stepsTaken() const { return steps_; }
  [[nodiscard]] double lastLoss() const { return last_loss_; }
  [[nodiscard]] double smoothedLoss() const { return smoothed_; }
  [[nodiscard]] double lastGradientNorm() const { return last_gradient_norm_; }
  [[nodiscard]] double lastLearningRate() const { return last_learning_rate_; }
  [[nodiscard]] const DdpmTrainerOptions& options() const { return options_; }
  [[nodiscard]] Index numChunks() const { return static_cast<Index>(chunks_.size()); }
  [[nodiscard]] bool hasEma() const { return ema_.has_value(); }

  // The EMA of the parameters (set them into a copy of the model to sample with it).
  // InvalidArgument when ema_decay is 0.
  [[nodiscard]] const Vector<Scalar>& emaParameters() const {
    if (!ema_) throw InvalidArgument("DdpmTrainer::emaParameters: the EMA is off (ema_decay = 0)");
    return ema_->parameters();
  }

 private:
  struct Chunk {
    Batch<Scalar> a0, obs, eps;
    Vector<Scalar> uniform_a, uniform_b;  // Box-Muller inputs
    std::vector<int> t;
    Vector<Scalar> grad;
    DdpmLossWorkspace<M> ws;
    double loss = 0.0;
  };

  template <NoiseSchedule S>
  static BetaSchedule copySchedule(const S& schedule) {
    if constexpr (std::is_same_v<S, BetaSchedule>) {
      return schedule;
    } else {
      std::vector<double> betas(static_cast<std::size_t>(schedule.numTrainSteps()));
      for (int t = 0; t < schedule.numTrainSteps(); ++t) betas[static_cast<std::size_t>(t)] = schedule.beta(t);
      return BetaSchedule(std::move(betas));
    }
  }

  static DdpmTrainerOptions checked(DdpmTrainerOptions o) {
    const auto fail = [](const char* field, double value, const char* domain) {
      throw InvalidArgument(detail::message("DdpmTrainer: option ", field, " = ", value, " is ", domain));
    };
    if (o.steps < 0) fail("steps", o.steps, "negative");
    if (o.batch_size < 1) fail("batch_size", static_cast<double>(o.batch_size), "below 1");
    if (!(o.learning_rate > 0.0) || !std::isfinite(o.learning_rate))
      fail("learning_rate", o.learning_rate, "not finite and > 0");
    if (!(o.min_learning_rate >= 0.0 && o.min_learning_rate <= o.learning_rate))
      fail("min_learning_rate", o.min_learning_rate, "outside [0, learning_rate]");
    if (o.warmup_steps < 0 || o.warmup_steps > std::max(o.steps, 1))
      fail("warmup_steps", o.warmup_steps, "outside [0, steps]");
    if (!(o.weight_decay >= 0.0) || !std::isfinite(o.weight_decay))
      fail("weight_decay", o.weight_decay, "not finite and >= 0");
    if (!(o.clip_norm >= 0.0) || !std::isfinite(o.clip_norm))
      fail("clip_norm", o.clip_norm, "not finite and >= 0");
    if (!(o.ema_decay >= 0.0 && o.ema_decay < 1.0)) fail("ema_decay", o.ema_decay, "outside [0, 1)");
    if (o.plateau_patience < 0) fail("plateau_patience", o.plateau_patience, "negative");
    if (!(o.plateau_tolerance >= 0.0 && o.plateau_tolerance < 1.0))
      fail("plateau_tolerance", o.plateau_tolerance, "outside [0, 1)");
    if (!(o.loss_smoothing >= 0.0 && o.loss_smoothing < 1.0))
      fail("loss_smoothing", o.loss_smoothing, "outside [0, 1)");
    if (o.progress_every < 0) fail("progress_every", o.progress_every, "negative");
    return o;
  }

  template <class A>
  static std::string describe(const A& architecture) {
    if constexpr (requires(std::ostream& os) { os << architecture; }) {
      std::ostringstream out;
      out << architecture;
      return out.str();
    } else {
      return "(unprintable)";
    }
  }

  void drawMinibatch(Chunk& chunk, Rng& rng) const {
    const auto n = static_cast<std::uint64_t>(trajectories_.rows());
    const auto num_steps = static_cast<std::uint64_t>(schedule_.numTrainSteps());
    const bool has_obs = observations_.cols() > 0;
    for (Index i = 0; i < chunk.a0.rows(); ++i) {
      const auto row = static_cast<Index>(rng.below(n));
      chunk.a0.row(i) = trajectories_.row(row);
      if (has_obs) chunk.obs.row(i) = observations_.row(row);
      chunk.t[static_cast<std::size_t>(i)] = static_cast<int>(rng.below(num_steps));
    }
    drawNoise(chunk, rng);
  }

  // eps ~ N(0, I) by the Box-Muller transform of pairs of Rng uniforms, evaluated on whole arrays
  // with Eigen's vectorised log, sin and cos: drawn one at a time by Rng::normal(), the noise took
  // a quarter of a reference training step.
  static void drawNoise(Chunk& chunk, Rng& rng) {
    const Index n = chunk.eps.size(), pairs = (n + 1) / 2;
    auto radius = chunk.uniform_a.head(pairs).array();
    auto angle = chunk.uniform_b.head(pairs).array();
    for (Index k = 0; k < pairs; ++k) {
      radius[k] = static_cast<Scalar>(1.0 - rng.uniform());  // (0, 1]: the log stays finite
      angle[k] = static_cast<Scalar>(rng.uniform());
    }
    radius = (Scalar(-2) * radius.log()).sqrt();
    angle *= static_cast<Scalar>(2.0 * std::numbers::pi);
    Eigen::Map<Vector<Scalar>> eps(chunk.eps.data(), n);
    eps.head(pairs).array() = radius * angle.cos();
    eps.tail(n - pairs).array() = radius.head(n - pairs) * angle.head(n - pairs).sin();
  }

  // grad_ = sum of the chunk gradients in chunk order, element-wise; the parameter range is split
  // in fixed segments only to use every core.
  void reduceGradients() {
    constexpr Index kSegment = Index{1} << 14;
    const Index size = grad_.size();
    const Index segments = (size + kSegment - 1) / kSegment;
    currentThreadPool().parallelFor(segments, [&](Index s, int) {
      const Index begin = s * kSegment, length = std::min(kSegment, size - begin);
      auto out = grad_.segment(begin, length);
      out = chunks_[0].grad.segment(begin, length);
      for (std::size_t c = 1; c < chunks_.size(); ++c) out += chunks_[c].grad.segment(begin, length);
    });
  }

  M& model_;
  BetaSchedule schedule_;
  DdpmTrainerOptions options_;
  WarmupCosineSchedule learning_rate_;
  Adam<Scalar> adam_;
  std::optional<ParameterEma<Scalar>> ema_;
  Vector<Scalar> params_, grad_;
  Batch<Scalar> trajectories_, observations_;
  std::vector<Chunk> chunks_;
  long long steps_ = 0;
  long long last_improvement_ = 0;
  double last_loss_ = std::numeric_limits<double>::quiet_NaN();
  double smoothed_ = std::numeric_limits<double>::quiet_NaN();
  double best_ = std::numeric_limits<double>::quiet_NaN();
  double last_gradient_norm_ = 0.0;
  double last_learning_rate_ = 0.0;
};

}  // namespace dse
