#pragma once
// DdpmTrainer: trains a TrainableModel to predict the noise of the DDPM forward process.
//
// One step draws a minibatch of B rows from the dataset (indices uniform with replacement), a step
// t_i uniform in [0, T) and a noise eps_i ~ N(0, I) per row (dse/training/minibatch_sampler.hpp),
// takes the gradient of the mean epsilon loss (dse/training/ddpm_loss.hpp), optionally clips its
// global norm, and applies one Adam/AdamW step at the learning rate of a warm-up + cosine schedule over
// `steps`; an optional EMA of the parameters follows. The dataset is given normalised
// (dse::Normalizer): trajectories N x actionDim and observations N x observationDim, one row per
// sample. Options: dse/training/ddpm_trainer_options.hpp; the plateau stop:
// dse/training/plateau_detector.hpp.
//
// Determinism: the minibatch is split into ceil(B / kRowsPerChunk) near-equal row chunks
// (dse/row_chunks.hpp) with bounds that depend only on B. Chunk c of step k draws its rows, steps
// and noise from its own stream Rng(seed, k * chunks + c) and writes its gradient into its own
// vector with its own workspace; the chunks run on dse::currentThreadPool()
// (DdpmTrainerOptions::pool) and their gradients are summed in chunk order. The same seed therefore
// gives the same parameters bit for bit, whatever the number of threads. A step of one chunk
// (B <= kRowsPerChunk) runs on the calling thread: split inside its layers across cores, a small
// step moved its activations and gradient between them and took longer (docs/performance.md).
//
// The trainer holds a reference to the model, which must outlive it, and updates its parameters at
// every step: where they are when the model offers updateParametersInPlace (dse's denoisers), else
// through a copy and setParameters. It copies the dataset (cast to the model's scalar once). Not
// thread-safe: one trainer per model, driven from one thread.

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/diffusion/noise_schedule.hpp"
#include "dse/error.hpp"
#include "dse/finite_scan.hpp"
#include "dse/rng.hpp"
#include "dse/row_chunks.hpp"
#include "dse/squared_norm.hpp"
#include "dse/thread_pool.hpp"
#include "dse/training/adam.hpp"
#include "dse/training/ddpm_loss.hpp"
#include "dse/training/ddpm_trainer_options.hpp"
#include "dse/training/ema.hpp"
#include "dse/training/learning_rate_schedule.hpp"
#include "dse/training/minibatch_sampler.hpp"
#include "dse/training/plateau_detector.hpp"
#include "dse/training/trainable_model.hpp"
#include "dse/training/training_progress.hpp"

namespace dse {

template <TrainableModel M, NoiseSchedule Schedule = BetaSchedule>
class DdpmTrainer {
 public:
  using Scalar = typename M::Scalar;
  static constexpr Index kRowsPerChunk = 128;

  // InvalidArgument / DimensionMismatch for options outside their documented domain, a dataset
  // whose columns differ from the model's actionDim / observationDim, row counts that differ, an
  // empty or non-finite dataset.
  DdpmTrainer(M& model, Schedule schedule, ConstBatchRef<double> trajectories, ConstBatchRef<double> observations,
              DdpmTrainerOptions options = {})
      : model_(model),
        schedule_(std::move(schedule)),
        options_(checkedDdpmTrainerOptions(std::move(options))),
        learning_rate_(options_.learning_rate, options_.warmup_steps, std::max(options_.steps, 1),
                       options_.min_learning_rate),
        adam_(model.numParameters(), AdamOptions{options_.learning_rate, options_.beta1, options_.beta2,
                                                 options_.epsilon, options_.weight_decay}),
        params_(kUpdatesInPlace ? Vector<Scalar>() : model.parameters()),
        plateau_(options_.plateau_patience, options_.plateau_tolerance, options_.loss_smoothing) {
    const Index n = trajectories.rows(), a = model.actionDim(), o = model.observationDim();
    if (n == 0) throw InvalidArgument("DdpmTrainer: the dataset is empty");
    if (trajectories.cols() != a)
      throw DimensionMismatch(formatMessage("DdpmTrainer: trajectories have ", trajectories.cols(),
                                            " columns, the model's actionDim is ", a));
    if (observations.cols() != o || (o > 0 && observations.rows() != n))
      throw DimensionMismatch(formatMessage("DdpmTrainer: observations are ", observations.rows(), " x ",
                                            observations.cols(), ", expected ", n, " x ", o));
    if (!trajectories.allFinite()) throw InvalidArgument("DdpmTrainer: trajectories contain NaN or Inf");
    if (o > 0 && !observations.allFinite()) throw InvalidArgument("DdpmTrainer: observations contain NaN or Inf");
    sampler_ = MinibatchSampler<Scalar>(trajectories, observations, schedule_.numTrainSteps());
    if (options_.ema_decay > 0.0) ema_.emplace(model.parameters(), options_.ema_decay);

    row_chunks_ = RowChunks::of(options_.batch_size, kRowsPerChunk);
    if (row_chunks_.count > 1) grad_.setZero(model.numParameters());  // one chunk's gradient is used where it is
    gradient_segments_ = RowChunks::of(model.numParameters(), kGradientSegment);
    segment_squared_norms_.assign(static_cast<std::size_t>(gradient_segments_.count), 0.0);
    chunks_.resize(static_cast<std::size_t>(row_chunks_.count));
    for (Index c = 0; c < row_chunks_.count; ++c) {
      Chunk& chunk = chunks_[static_cast<std::size_t>(c)];
      chunk.batch.resize(row_chunks_.size(c), a, o);
      chunk.grad.setZero(model.numParameters());
    }
  }

  // Fine-tuning: continue from `pretrained`'s parameters with a fresh optimiser, EMA and step
  // count. InvalidArgument unless its architecture equals the trained model's.
  void startFrom(const M& pretrained) {
    if (!(pretrained.architecture() == model_.architecture()))
      throw InvalidArgument(formatMessage("DdpmTrainer::startFrom: the pretrained model's architecture ",
                                          describe(pretrained.architecture()), " differs from ",
                                          describe(model_.architecture())));
    model_.setParameters(pretrained.parameters());
    if constexpr (!kUpdatesInPlace) params_ = pretrained.parameters();
    adam_.reset();
    if (ema_) ema_->reset(pretrained.parameters());
    steps_ = 0;
    plateau_.reset();
  }

  // One optimiser step; returns the minibatch loss. NumericalError if the loss or the gradient is
  // not finite (the model keeps its previous parameters), or if the update leaves a parameter that
  // is not finite (a model updated in place then holds it; one with setParameters alone throws
  // InvalidArgument from there and keeps its previous parameters).
  double step() {
    const auto chunks = static_cast<Index>(chunks_.size());
    const double weight = 1.0 / (static_cast<double>(options_.batch_size) * static_cast<double>(model_.actionDim()));
    const auto stream0 = static_cast<std::uint64_t>(steps_) * static_cast<std::uint64_t>(chunks);
    const ThreadPoolScope scope(options_.pool);
    const ThreadPoolScope one_chunk_inline(chunks == 1 ? &serialThreadPool() : nullptr);
    forEachRowChunk(row_chunks_, [&](Index c, Index, Index, int) {
      Chunk& chunk = chunks_[static_cast<std::size_t>(c)];
      Rng rng(options_.seed, stream0 + static_cast<std::uint64_t>(c));
      sampler_.draw(chunk.batch, rng);
      const Minibatch<Scalar>& b = chunk.batch;
      chunk.loss = ddpmLoss(model_, schedule_, b.a0, b.obs, b.t, b.eps, chunk.ws, &chunk.grad, weight,
                            GradientWrite::kOverwrite);
    });
    double loss = 0.0;
    for (const Chunk& chunk : chunks_) loss += chunk.loss;
    if (!std::isfinite(loss))
      throw NumericalError(formatMessage("DdpmTrainer: the loss of step ", steps_ + 1, " is ", loss));
    last_gradient_norm_ = reduceGradients();
    if (!std::isfinite(last_gradient_norm_))
      throw NumericalError(formatMessage("DdpmTrainer: the gradient of step ", steps_ + 1, " is not finite"));
    // clipGradientNorm's rule and norm, the factor applied block by block inside Adam's pass (the
    // same multiplication, one pass fewer). The finite norm has checked every entry of grad_.
    const bool clip = options_.clip_norm > 0.0 && last_gradient_norm_ > options_.clip_norm;
    const auto factor = clip ? static_cast<Scalar>(options_.clip_norm / last_gradient_norm_) : Scalar(1);
    last_learning_rate_ = learning_rate_(steps_);
    const Scalar* gradient = chunks_.size() == 1 ? chunks_[0].grad.data() : grad_.data();
    const auto gradient_block = [&](Index begin, Index n, Scalar* buffer) {
      const Scalar* g = gradient + begin;
      if (!clip) return g;
      Eigen::Map<Vector<Scalar>>(buffer, n) = Eigen::Map<const Vector<Scalar>>(g, n) * factor;
      return static_cast<const Scalar*>(buffer);
    };
    // One pass over the parameters: Adam's update, then, while each block is in L1, the EMA's blend
    // and (in place) the finite check that setParameters would make.
    const Scalar decay = ema_ ? ema_->nextDecay() : Scalar(0);
    if constexpr (kUpdatesInPlace) {
      std::atomic<bool> finite = true;
      model_.updateParametersInPlace([&](Eigen::Ref<Vector<Scalar>> params) {
        adam_.stepOnFiniteBlocks(params, last_learning_rate_, gradient_block, [&](Index begin, Index n) {
          const Scalar* p = params.data() + begin;
          if (firstNonFinite(Eigen::Map<const Vector<Scalar>>(p, n)))  // vectorised, unlike allFinite()
            finite.store(false, std::memory_order_relaxed);
          if (ema_) ema_->blend(begin, n, p, decay);
        });
      });
      if (!finite.load())
        throw NumericalError(formatMessage("DdpmTrainer: step ", steps_ + 1,
                                           " left a parameter that is not finite; the model holds it"));
    } else {
      adam_.stepOnFiniteBlocks(params_, last_learning_rate_, gradient_block, [&](Index begin, Index n) {
        if (ema_) ema_->blend(begin, n, params_.data() + begin, decay);
      });
      model_.setParameters(params_);
    }
    if (ema_) ema_->countUpdate();
    ++steps_;
    last_loss_ = loss;
    plateau_.update(loss, steps_);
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
      if (options_.progress && options_.progress_every > 0 && (steps_ % options_.progress_every == 0 || last)) {
        const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
        const double rate = seconds > 0.0 ? static_cast<double>(steps_ - first) / seconds : 0.0;
        options_.progress(TrainingProgress{steps_, options_.steps, last_loss_, plateau_.smoothedLoss(),
                                           last_learning_rate_, last_gradient_norm_, rate,
                                           rate > 0.0 ? static_cast<double>(options_.steps - steps_) / rate : 0.0});
      }
      if (summary.stopped_on_plateau) break;
    }
    summary.steps = steps_;
    summary.final_loss = last_loss_;
    summary.smoothed_loss = plateau_.smoothedLoss();
    summary.seconds = std::chrono::duration<double>(Clock::now() - start).count();
    return summary;
  }

  // True once the smoothed loss has not improved by the relative tolerance for plateau_patience
  // steps (never when the patience is 0).
  [[nodiscard]] bool onPlateau() const { return plateau_.onPlateau(steps_); }

  [[nodiscard]] long long stepsTaken() const { return steps_; }
  [[nodiscard]] double lastLoss() const { return last_loss_; }
  [[nodiscard]] double smoothedLoss() const { return plateau_.smoothedLoss(); }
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
    Minibatch<Scalar> batch;
    Vector<Scalar> grad;
    DdpmLossWorkspace<M> ws;
    double loss = 0.0;
  };

  template <class A>
  static std::string describe(const A& architecture) {
    if constexpr (requires(std::ostream & os) { os << architecture; }) {
      std::ostringstream out;
      out << architecture;
      return out.str();
    } else {
      return "(unprintable)";
    }
  }

  // Whether the model lets the trainer update its parameters where they are
  // (DenoiserBase::updateParametersInPlace); a model with setParameters alone gets a copy each step.
  static constexpr bool kUpdatesInPlace = requires(M & m) {
    m.updateParametersInPlace([](Eigen::Ref<Vector<Scalar>>) {});
  };

  // grad_ = sum of the chunk gradients in chunk order, element-wise (one chunk's is used where it
  // is); returns its norm (in double: the segments' squared norms added in segment order). The
  // parameter range is split in segments of a fixed size only to use every core, so the result has
  // the same bits on any pool.
  double reduceGradients() {
    forEachRowChunk(
        gradient_segments_,
        [&](Index s, Index begin, Index length, int) {
          const auto chunk = [&](std::size_t c) { return chunks_[c].grad.segment(begin, length); };
          if (chunks_.size() == 1) {
            segment_squared_norms_[static_cast<std::size_t>(s)] = squaredNormInDouble(chunk(0).data(), length);
            return;
          }
          auto out = grad_.segment(begin, length);
          out = chunk(0) + chunk(1);  // one pass for the usual two chunks, with the same additions
          for (std::size_t c = 2; c < chunks_.size(); ++c) out += chunk(c);
          segment_squared_norms_[static_cast<std::size_t>(s)] = squaredNormInDouble(out.data(), length);
        },
        TaskSchedule::kContiguous);
    double sum = 0.0;
    for (const double v : segment_squared_norms_) sum += v;
    return std::sqrt(sum);
  }

  M& model_;
  Schedule schedule_;  // as given: a user's schedule is trained on as it is
  DdpmTrainerOptions options_;
  WarmupCosineSchedule learning_rate_;
  Adam<Scalar> adam_;
  std::optional<ParameterEma<Scalar>> ema_;
  Vector<Scalar> params_;  // the parameters Adam updates when the model has no in-place update
  Vector<Scalar> grad_;    // the chunks' gradients summed, with more than one chunk
  MinibatchSampler<Scalar> sampler_;
  RowChunks row_chunks_;
  static constexpr Index kGradientSegment = Index{1} << 14;
  RowChunks gradient_segments_;
  std::vector<double> segment_squared_norms_;  // one per gradient segment
  std::vector<Chunk> chunks_;                  // one per row chunk
  PlateauDetector plateau_;
  long long steps_ = 0;
  double last_loss_ = std::numeric_limits<double>::quiet_NaN();
  double last_gradient_norm_ = 0.0;
  double last_learning_rate_ = 0.0;
};

}  // namespace dse
