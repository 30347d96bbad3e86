#pragma once
// Training one diffusion policy of the pipeline: the reference MLP (dse/models/mlp_denoiser.hpp)
// conditioned on a trajectory's initial configuration, trained with the DDPM loss on a dataset
// normalised by the shared normaliser.
//
// The DiT (dse/models/dit_denoiser.hpp) trains as well, but costs far more than the MLP per call,
// and the weight search calls every member at every denoising step hundreds of times; the pipeline
// therefore composes MLPs (docs/design.md, "The pipeline's policy").
//
// policyTrainingConfig() is the full configuration of a training run (options, schedule,
// normaliser, and a fingerprint of the data bytes), the cache key of dse/pipeline/model_cache.hpp.

#include <algorithm>
#include <cstdint>
#include <ostream>
#include <string>
#include <string_view>
#include <vector>

#include "dse/data/normalizer.hpp"
#include "dse/data/temporal_basis.hpp"
#include "dse/data/trajectory_dataset.hpp"
#include "dse/diffusion/noise_schedule.hpp"
#include "dse/error.hpp"
#include "dse/io/crc32.hpp"
#include "dse/models/diffusion_policy.hpp"
#include "dse/models/mlp_denoiser.hpp"
#include "dse/pipeline/config_text.hpp"
#include "dse/rng.hpp"
#include "dse/training/ddpm_trainer.hpp"
#include "dse/training/training_progress.hpp"
#include "dse/version.hpp"

namespace dse {

// The defaults were chosen on the FR3 priors' samples against held-out data (docs/design.md, "The
// pipeline's policy"): a 256-wide layer in front of a 224-wide output is a bottleneck, and the EMA
// of the parameters (decay 0.999, as Diffusion Policy) lowers the priors' MMD-FK at no cost.
struct PolicyTrainingOptions {
  // The temporal basis of the actions (dse/data/temporal_basis.hpp) and its coefficients per joint
  // (ignored for the identity, whose K is the horizon).
  TemporalBasis::Kind basis = TemporalBasis::Kind::kDct;
  Index coefficients = 12;
  // A floor under each coefficient's standardisation scale (normalised units; 0: none). The priors'
  // high-frequency coefficients spread little, so a novel skill with more cycles than any prior lies
  // far out in those units, where x0-clipping and a unit-variance diffusion cannot follow it
  // (docs/design.md, "The pipeline's policy").
  double coefficient_floor = 0.05;
  Index width = 512, depth = 2, time_embedding = 64;
  // 6000 steps: the fewest with which all 11 FR3 priors pass the quality gate (docs/design.md, "The
  // pipeline's policy"). A few-shot policy on a handful of demos is given fewer by its caller.
  int steps = 6000;
  Index batch_size = 256;
  double learning_rate = 3e-3;      // peak, after a linear warm-up over warmup_fraction * steps
  double min_learning_rate = 3e-4;  // the cosine decay's floor
  double warmup_fraction = 0.05;
  double clip_norm = 1.0;
  double ema_decay = 0.999;  // > 0: the policy gets the EMA of the parameters (0: off)
  std::uint64_t seed = 0;    // of the initial parameters and the minibatches
  // The training's products in bfloat16, sums in float (MlpDenoiser::setBfloat16TrainingProducts):
  // fewer cycles a step where the CPU has AVX512_BF16, and another policy (docs/performance.md).
  bool bfloat16_products = false;
};

using PipelinePolicy = DiffusionPolicy<MlpDenoiser<float>>;

// A trained policy with the configuration it was trained from (its cache key): what a fine-tune
// starts from and keys its own entries on.
struct BasePolicy {
  std::string name;
  PipelinePolicy policy;
  ConfigText config;
};

// The basis `o` asks for over `horizon` waypoints, its coefficients standardised (Gaussian) on
// `trajectories` (joint space, normalised here by `normalizer`); the identity is left as it is, in the
// normaliser's units. Every policy of one composition must get the same basis: fit it once, on all
// prior data, as the normaliser. InvalidArgument as TemporalBasis::make.
[[nodiscard]] inline TemporalBasis fitTrainingBasis(const PolicyTrainingOptions& o, const Normalizer& normalizer,
                                                    const Batch<double>& trajectories, Index horizon) {
  if (o.basis == TemporalBasis::Kind::kIdentity) return TemporalBasis::identity(horizon);
  Batch<double> normalized = trajectories;
  normalizer.normalize<double>(normalized);
  const TemporalBasis fitted =
      TemporalBasis::make(o.basis, horizon, o.coefficients).standardizedOn(Normalizer::Kind::kGaussian, normalized);
  if (!(o.coefficient_floor > 0.0)) return fitted;
  const Normalizer& n = fitted.standardization();
  return fitted.withStandardization(Normalizer(n.kind(), n.shift(), n.scale().cwiseMax(o.coefficient_floor)));
}

// How many of a dataset's coefficients in `basis` (its standardised units, the models' space) lie
// beyond +-clip, of how many, and the largest magnitude: the sampler clips x0 there, so a policy
// cannot reproduce a trajectory whose coefficients lie outside.
struct CoefficientRange {
  Index beyond = 0, total = 0;
  double largest = 0.0;
};
[[nodiscard]] inline CoefficientRange coefficientRange(const TrajectoryDataset& data, const Normalizer& normalizer,
                                                       const TemporalBasis& basis, double clip) {
  Batch<double> normalized = data.trajectories();
  normalizer.normalize<double>(normalized);
  const Batch<double> c = basis.encode<double>(normalized);
  CoefficientRange r;
  r.total = c.size();
  r.largest = c.cwiseAbs().maxCoeff();
  r.beyond = clip > 0.0 ? (c.array().abs() > clip).count() : 0;
  return r;
}

// A warning on `log` when some of the data's coefficients lie beyond the clip (returns whether).
inline bool warnOfCoefficientsBeyondTheClip(std::ostream& log, const TrajectoryDataset& data,
                                            const Normalizer& normalizer, const TemporalBasis& basis, double clip,
                                            std::string_view what) {
  const CoefficientRange r = coefficientRange(data, normalizer, basis, clip);
  if (r.beyond == 0) return false;
  log << "warning: " << what << ": " << r.beyond << " of " << r.total << " basis coefficients lie beyond the clip +-"
      << clip << " (largest " << r.largest << "): sampling truncates them, so no policy reproduces these trajectories "
      << "exactly; fit the basis' standardisation on data that covers them (PriorLibraryOptions) or raise --clip\n";
  return true;
}

// CRC-32 of the trajectories' bytes and their shape: any change of the data changes the key.
[[nodiscard]] inline std::string dataFingerprint(const TrajectoryDataset& data) {
  const Batch<double>& x = data.trajectories();
  const std::uint32_t crc = crc32(
      std::string_view(reinterpret_cast<const char*>(x.data()), static_cast<std::size_t>(x.size()) * sizeof(double)));
  return formatMessage(data.count(), "x", data.horizon(), "x", data.dof(), ":", crc);
}

[[nodiscard]] inline ConfigText policyTrainingConfig(const TrajectoryDataset& data, const Normalizer& normalizer,
                                                     const TemporalBasis& basis, const BetaSchedule& schedule,
                                                     const PolicyTrainingOptions& o) {
  ConfigText c;
  c.add("dse_version", kVersionString)
      .add("model", "mlp float32")
      .add("basis", TemporalBasis::kindName(basis.kind()))
      .add("coefficients", basis.numCoefficients())
      .add("basis.standardisation.kind", static_cast<int>(basis.standardization().kind()))
      .add("basis.standardisation.shift", basis.standardization().shift())
      .add("basis.standardisation.scale", basis.standardization().scale())
      .add("width", o.width)
      .add("depth", o.depth)
      .add("time_embedding", o.time_embedding)
      .add("steps", o.steps)
      .add("batch_size", o.batch_size)
      .add("learning_rate", o.learning_rate)
      .add("min_learning_rate", o.min_learning_rate)
      .add("warmup_fraction", o.warmup_fraction)
      .add("clip_norm", o.clip_norm)
      .add("ema_decay", o.ema_decay)
      .add("seed", o.seed);
  if (o.bfloat16_products) c.add("products", "bfloat16");  // absent in float: float keys stay as they were
  c.add("data.skill", data.skill())
      .add("data.robot", data.robot())
      .add("data.bytes", dataFingerprint(data))
      .add("normalizer.kind", static_cast<int>(normalizer.kind()))
      .add("normalizer.shift", normalizer.shift())
      .add("normalizer.scale", normalizer.scale())
      .add("schedule.kind", static_cast<int>(schedule.kind()))
      .add("schedule.betas", Eigen::VectorXd(Eigen::Map<const Eigen::VectorXd>(
                                 schedule.betas().data(), static_cast<Index>(schedule.betas().size()))));
  return c;
}

// Trains a policy on `data` (observations: each trajectory's first waypoint), calling `progress`
// every `progress_every` steps when given (DdpmTrainerOptions::progress). InvalidArgument for bad
// options or an empty dataset; DimensionMismatch if the normaliser is not per joint of the data.
[[nodiscard]] inline PipelinePolicy trainPolicy(const TrajectoryDataset& data, const Normalizer& normalizer,
                                                const TemporalBasis& basis, const BetaSchedule& schedule,
                                                const PolicyTrainingOptions& o, ProgressCallback progress,
                                                int progress_every) {
  if (o.steps < 1 || o.batch_size < 1 || !(o.warmup_fraction >= 0.0 && o.warmup_fraction <= 1.0))
    throw InvalidArgument(formatMessage("trainPolicy: steps = ", o.steps, ", batch_size = ", o.batch_size,
                                        ", warmup_fraction = ", o.warmup_fraction, " (need >= 1, >= 1, in [0, 1])"));
  if (data.count() < 1) throw InvalidArgument("trainPolicy: the dataset is empty");
  if (normalizer.dim() != data.dof())
    throw DimensionMismatch(formatMessage("trainPolicy: the normaliser has dimension ", normalizer.dim(), ", the data ",
                                          data.dof(), " joints"));
  Batch<double> normalized = data.trajectories();
  normalizer.normalize<double>(normalized);
  const Batch<double> obs = normalized.leftCols(data.dof());
  const Batch<double> x = basis.encode<double>(normalized);
  MlpArchitecture arch;
  arch.action_dim = x.cols();
  arch.observation_dim = data.dof();
  arch.width = o.width;
  arch.depth = o.depth;
  arch.time_embedding = o.time_embedding;
  Rng rng(o.seed);
  MlpDenoiser<float> model(arch, rng);
  if (o.bfloat16_products) model.setBfloat16TrainingProducts(true);
  DdpmTrainerOptions t;
  t.steps = o.steps;
  t.batch_size = o.batch_size;
  t.learning_rate = o.learning_rate;
  t.min_learning_rate = o.min_learning_rate;
  t.warmup_steps = static_cast<int>(o.warmup_fraction * o.steps);
  t.clip_norm = o.clip_norm;
  t.ema_decay = o.ema_decay;
  t.seed = o.seed;
  if (progress) {
    t.progress_every = progress_every;
    t.progress = std::move(progress);
  }
  DdpmTrainer<MlpDenoiser<float>> trainer(model, schedule, x, obs, t);
  trainer.train();
  model.setBfloat16TrainingProducts(false);
  if (trainer.hasEma()) model.setParameters(trainer.emaParameters());
  return {std::move(model), schedule, normalizer, data.horizon(), data.dof(), basis};
}

// Fine-tuning a trained policy on new data (e.g. a prior on a few demonstrations). The rate is
// constant after a warm-up of a fixed number of steps, and the minibatch streams, Adam and the EMA
// depend only on the steps taken, so the policy after s steps is the same whatever the run's length:
// one run gives every checkpoint of a step-count search. The EMA is shorter than a prior's: 0.999
// would keep a fine-tune of a few hundred steps close to the base policy (half-life 693 steps).
struct FineTuneOptions {
  double learning_rate = 1e-3;
  int warmup_steps = 50;
  // A few demonstrations fill a batch of 64 many times over: it chose the same step counts as 256 and
  // scored as well on held-out data, at a quarter of the cost (docs/reproduction.md).
  Index batch_size = 64;
  double clip_norm = 1.0;
  double ema_decay = 0.99;         // > 0: each checkpoint is the EMA of the parameters (0: off)
  std::uint64_t seed = 0;          // of the minibatches
  bool bfloat16_products = false;  // as PolicyTrainingOptions'
};

// The configuration of `base` fine-tuned on `data` for `steps` steps: the cache key (base_config is
// the base policy's own configuration, so the key changes with it).
[[nodiscard]] inline ConfigText fineTuneConfig(const ConfigText& base_config, const TrajectoryDataset& data,
                                               const FineTuneOptions& o, int steps) {
  ConfigText c;
  c.add("dse_version", kVersionString)
      .add("fine_tune.base", base_config)
      .add("fine_tune.steps", steps)
      .add("fine_tune.learning_rate", o.learning_rate)
      .add("fine_tune.warmup_steps", o.warmup_steps)
      .add("fine_tune.batch_size", o.batch_size)
      .add("fine_tune.clip_norm", o.clip_norm)
      .add("fine_tune.ema_decay", o.ema_decay)
      .add("fine_tune.seed", o.seed);
  if (o.bfloat16_products) c.add("fine_tune.products", "bfloat16");
  c.add("data.skill", data.skill()).add("data.bytes", dataFingerprint(data));
  return c;
}

// Fine-tunes `base` on `data` and hands the policy after each of `checkpoints` steps (ascending,
// >= 0; 0 is `base` itself) to checkpoint(steps, policy). InvalidArgument for bad options, unsorted
// or negative checkpoints, or an empty dataset; DimensionMismatch if the data do not fit the policy.
template <class Checkpoint>
void fineTunePolicy(const PipelinePolicy& base, const TrajectoryDataset& data, const FineTuneOptions& o,
                    const std::vector<int>& checkpoints, Checkpoint&& checkpoint) {
  if (checkpoints.empty() || !std::is_sorted(checkpoints.begin(), checkpoints.end()) || checkpoints.front() < 0)
    throw InvalidArgument("fineTunePolicy: checkpoints must be ascending step counts >= 0");
  if (data.count() < 1) throw InvalidArgument("fineTunePolicy: the dataset is empty");
  if (data.horizon() != base.horizon() || data.dof() != base.dof())
    throw DimensionMismatch(formatMessage("fineTunePolicy: the data are ", data.horizon(), " x ", data.dof(),
                                          ", the policy ", base.horizon(), " x ", base.dof()));
  Batch<double> normalized = data.trajectories();
  base.normalizer().normalize<double>(normalized);
  const Batch<double> obs = normalized.leftCols(data.dof());
  const Batch<double> x = base.basis().encode<double>(normalized);
  MlpDenoiser<float> model = base.model();
  if (o.bfloat16_products) model.setBfloat16TrainingProducts(true);
  DdpmTrainerOptions t;
  t.steps = std::max(checkpoints.back(), o.warmup_steps);
  t.batch_size = o.batch_size;
  t.learning_rate = o.learning_rate;
  t.min_learning_rate = o.learning_rate;  // constant after the warm-up
  t.warmup_steps = o.warmup_steps;
  t.clip_norm = o.clip_norm;
  t.ema_decay = o.ema_decay;
  t.seed = o.seed;
  DdpmTrainer<MlpDenoiser<float>> trainer(model, base.schedule(), x, obs, t);
  const auto snapshot = [&](int steps) {
    MlpDenoiser<float> m = model;
    m.setBfloat16TrainingProducts(false);
    if (trainer.hasEma()) m.setParameters(trainer.emaParameters());
    checkpoint(steps, PipelinePolicy(std::move(m), base.schedule(), base.normalizer(), base.horizon(), base.dof(),
                                     base.basis()));
  };
  for (const int steps : checkpoints) {
    while (trainer.stepsTaken() < steps) trainer.step();
    snapshot(steps);
  }
}

// The same with progress lines, four in all, written to `progress` when given.
[[nodiscard]] inline PipelinePolicy trainPolicy(const TrajectoryDataset& data, const Normalizer& normalizer,
                                                const TemporalBasis& basis, const BetaSchedule& schedule,
                                                const PolicyTrainingOptions& o, std::ostream* progress = nullptr) {
  if (!progress) return trainPolicy(data, normalizer, basis, schedule, o, ProgressCallback{}, 0);
  return trainPolicy(data, normalizer, basis, schedule, o, progressPrinter(*progress), std::max(1, o.steps / 4));
}

}  // namespace dse
