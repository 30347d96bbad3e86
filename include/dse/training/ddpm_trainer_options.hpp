#pragma once
// The options of a DdpmTrainer (dse/training/ddpm_trainer.hpp), their check, and the summary of a
// train() call.

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/thread_pool.hpp"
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
  double clip_norm = 0.0;  // global-norm clipping threshold; 0 turns clipping off
  double ema_decay = 0.0;  // EMA of the parameters (with warm-up); 0 turns it off
  std::uint64_t seed = 0;
  // Plateau stop (dse/training/plateau_detector.hpp): train() ends once the smoothed loss has not
  // fallen below (1 - tolerance) times its best value for `plateau_patience` consecutive steps. 0
  // turns it off.
  int plateau_patience = 0;
  double plateau_tolerance = 1e-3;
  double loss_smoothing = 0.98;  // smoothed <- s smoothed + (1 - s) loss, started at the first loss
  int progress_every = 0;        // report every k steps (and at the end); 0 for none
  ProgressCallback progress;     // e.g. dse::progressPrinter(); empty for none
  ThreadPool* pool = nullptr;    // the steps (the model's passes too) run on it; nullptr: currentThreadPool()
};

struct TrainingSummary {
  long long steps = 0;      // optimiser steps taken in total
  double final_loss = 0.0;  // of the last minibatch
  double smoothed_loss = 0.0;
  bool stopped_on_plateau = false;
  double seconds = 0.0;  // wall time of the train() call
};

// `o` if every option is inside its documented domain; InvalidArgument naming the first that is not.
inline DdpmTrainerOptions checkedDdpmTrainerOptions(DdpmTrainerOptions o) {
  const auto fail = [](const char* field, double value, const char* domain) {
    throw InvalidArgument(formatMessage("DdpmTrainer: option ", field, " = ", value, " is ", domain));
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
  if (!(o.clip_norm >= 0.0) || !std::isfinite(o.clip_norm)) fail("clip_norm", o.clip_norm, "not finite and >= 0");
  if (!(o.ema_decay >= 0.0 && o.ema_decay < 1.0)) fail("ema_decay", o.ema_decay, "outside [0, 1)");
  if (o.plateau_patience < 0) fail("plateau_patience", o.plateau_patience, "negative");
  if (!(o.plateau_tolerance >= 0.0 && o.plateau_tolerance < 1.0))
    fail("plateau_tolerance", o.plateau_tolerance, "outside [0, 1)");
  if (!(o.loss_smoothing >= 0.0 && o.loss_smoothing < 1.0)) fail("loss_smoothing", o.loss_smoothing, "outside [0, 1)");
  if (o.progress_every < 0) fail("progress_every", o.progress_every, "negative");
  return o;
}

}  // namespace dse
