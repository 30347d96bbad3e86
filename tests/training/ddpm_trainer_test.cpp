#include "dse/training/ddpm_trainer.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include "dse/data/normalizer.hpp"
#include "dse/diffusion/composition.hpp"
#include "dse/diffusion/noise_tape.hpp"
#include "dse/diffusion/sampler.hpp"
#include "dse/diffusion/sampling_plan.hpp"
#include "dse/models/diffusion_policy.hpp"
#include "dse/models/mlp_denoiser.hpp"
#include "dse/thread_pool.hpp"
#include "dse/training/ema.hpp"
#include "dse/training/gradient_clipping.hpp"

namespace {

using dse::Batch;
using dse::BetaSchedule;
using dse::DdpmTrainer;
using dse::DdpmTrainerOptions;
using dse::Index;
using dse::MlpArchitecture;
using dse::MlpDenoiser;
using dse::Rng;
using dse::Vector;

Batch<double> gaussianSamples(Index rows, Index cols, double mean, double stddev, std::uint64_t seed) {
  Rng rng(seed);
  Batch<double> out(rows, cols);
  for (Index i = 0; i < out.size(); ++i) out.data()[i] = rng.normal(mean, stddev);
  return out;
}

// A small conditional dataset: trajectories of 4 waypoints x 2 joints whose waypoints drift from the
// observation (the initial configuration), so the model has something to learn from it.
struct Dataset {
  Batch<double> trajectories, observations;
};
Dataset smallDataset(Index rows, std::uint64_t seed) {
  Rng rng(seed);
  Dataset d{Batch<double>(rows, 8), Batch<double>(rows, 2)};
  for (Index i = 0; i < rows; ++i) {
    const double q0 = rng.uniform(-1, 1), q1 = rng.uniform(-1, 1), v = rng.uniform(-0.3, 0.3);
    d.observations.row(i) << q0, q1;
    for (Index k = 0; k < 4; ++k) d.trajectories.row(i).segment(2 * k, 2) << q0 + v * k, q1 - v * k;
  }
  return d;
}

const MlpArchitecture kSmall{8, 2, 16, 2, 8};

TEST(DdpmLoss, IsTheMeanSquaredNoiseErrorAndItsGradientIsExact) {
  const BetaSchedule schedule = BetaSchedule::cosine(100);
  Rng rng(1);
  MlpDenoiser<double> model(kSmall, rng);
  const Dataset data = smallDataset(11, 2);
  const Batch<double> eps = gaussianSamples(11, 8, 0.0, 1.0, 3);
  const std::vector<int> t{0, 5, 99, 42, 42, 17, 3, 64, 80, 1, 30};
  dse::DdpmLossWorkspace<MlpDenoiser<double>> ws;
  Vector<double> grad = Vector<double>::Zero(model.numParameters());
  const double loss = dse::ddpmLoss(model, schedule, data.trajectories, data.observations, t, eps, ws, &grad);

  // Oracle: noise each row by hand and call predictNoise one row (one step) at a time.
  double sum = 0.0;
  MlpDenoiser<double>::Workspace pws;
  for (Index i = 0; i < 11; ++i) {
    const double ab = schedule.alphaBar(t[static_cast<std::size_t>(i)]);
    const Batch<double> noisy = std::sqrt(ab) * data.trajectories.row(i) + std::sqrt(1 - ab) * eps.row(i);
    Batch<double> pred(1, 8);
    model.predictNoise(noisy, t[static_cast<std::size_t>(i)], data.observations.row(i), pred, pws);
    sum += (pred - eps.row(i)).squaredNorm();
  }
  EXPECT_NEAR(loss, sum / (11 * 8), 1e-13);

  const Vector<double> theta = model.parameters();
  const double h = 1e-6;
  Vector<double> fd(theta.size());
  for (Index k = 0; k < theta.size(); ++k) {
    Vector<double> shifted = theta;
    shifted[k] += h;
    model.setParameters(shifted);
    const double up = dse::ddpmLoss(model, schedule, data.trajectories, data.observations, t, eps, ws);
    shifted[k] -= 2 * h;
    model.setParameters(shifted);
    fd[k] = (up - dse::ddpmLoss(model, schedule, data.trajectories, data.observations, t, eps, ws)) / (2 * h);
  }
  EXPECT_LT((grad - fd).norm() / fd.norm(), 1e-6);
  const std::vector<int> past_the_end(11, 100);
  EXPECT_THROW(dse::ddpmLoss(model, schedule, data.trajectories, data.observations, past_the_end, eps, ws),
               dse::InvalidArgument);
}

// The denoiser without its trainingBackwardInto: ddpmLoss's overwrite then zeroes and adds.
struct AddingBackwardOnly : MlpDenoiser<float> {
  using MlpDenoiser<float>::MlpDenoiser;
  void trainingBackwardInto(dse::ConstBatchRef<float>, Eigen::Ref<Vector<float>>, Workspace&) const = delete;
};
static_assert(dse::TrainableModel<AddingBackwardOnly>);

// Written over a vector of any contents, the gradient has the bits of the gradient added to zeros,
// with and without the model's trainingBackwardInto, at one and several row blocks.
template <class Model>
void checkOverwrittenGradient() {
  const BetaSchedule schedule = BetaSchedule::cosine(100);
  Rng rng(21);
  const Model model(kSmall, rng);
  for (const Index rows : {Index{1}, Index{11}, Index{40}}) {
    const Dataset data = smallDataset(rows, 22);
    const Batch<float> a0 = data.trajectories.cast<float>(), obs = data.observations.cast<float>();
    const Batch<float> eps = gaussianSamples(rows, 8, 0.0, 1.0, 23).cast<float>();
    std::vector<int> t(static_cast<std::size_t>(rows));
    for (Index i = 0; i < rows; ++i) t[static_cast<std::size_t>(i)] = static_cast<int>((37 * i) % 100);
    dse::DdpmLossWorkspace<Model> ws;
    const Index params = model.numParameters();
    Vector<float> added = Vector<float>::Zero(params);
    Vector<float> written = gaussianSamples(params, 1, 0.0, 1.0, 24).cast<float>();
    const double loss_added = dse::ddpmLoss(model, schedule, a0, obs, t, eps, ws, &added, 0.0);
    const double loss_written =
        dse::ddpmLoss(model, schedule, a0, obs, t, eps, ws, &written, 0.0, dse::GradientWrite::kOverwrite);
    EXPECT_EQ(loss_added, loss_written);
    EXPECT_EQ(std::memcmp(added.data(), written.data(), sizeof(float) * added.size()), 0) << rows << " rows";
    EXPECT_GT(added.cwiseAbs().maxCoeff(), 0.0f);
  }
}

TEST(DdpmLoss, AnOverwrittenGradientHasTheBitsOfOneAddedToZeros) {
  checkOverwrittenGradient<MlpDenoiser<float>>();
  checkOverwrittenGradient<AddingBackwardOnly>();
}

DdpmTrainerOptions quickOptions(std::uint64_t seed) {
  DdpmTrainerOptions o;
  o.steps = 12;
  o.batch_size = 256;  // two chunks of 128
  o.learning_rate = 3e-3;
  o.warmup_steps = 2;
  o.weight_decay = 1e-4;
  o.clip_norm = 0.5;
  o.ema_decay = 0.99;
  o.seed = seed;
  return o;
}

Vector<float> trainedParameters(std::uint64_t seed, const Dataset& data, dse::ThreadPool* pool = nullptr) {
  Rng init(5);
  MlpDenoiser<float> model(kSmall, init);
  DdpmTrainerOptions options = quickOptions(seed);
  options.pool = pool;
  DdpmTrainer trainer(model, BetaSchedule::cosine(100), data.trajectories, data.observations, options);
  trainer.train();
  return model.parameters();
}

TEST(DdpmTrainer, SameSeedSameParameters) {
  const Dataset data = smallDataset(300, 7);
  const Vector<float> a = trainedParameters(1, data), b = trainedParameters(1, data), c = trainedParameters(2, data);
  EXPECT_EQ(std::memcmp(a.data(), b.data(), sizeof(float) * a.size()), 0);
  EXPECT_GT((a - c).cwiseAbs().maxCoeff(), 1e-4f);
}

TEST(DdpmTrainer, OneAndTwoThreadsGiveIdenticalBits) {
  const Dataset data = smallDataset(300, 8);
  // The pool passed in the options runs every step, the model's passes included; the default pool
  // runs nothing.
  dse::ThreadPool one_thread(1), two_threads(2);
  const std::uint64_t default_before = dse::defaultThreadPool().numDispatches();
  const Vector<float> one = trainedParameters(3, data, &one_thread);
  const Vector<float> two = trainedParameters(3, data, &two_threads);
  EXPECT_EQ(dse::defaultThreadPool().numDispatches(), default_before);
  EXPECT_GT(two_threads.numDispatches(), 0u);
  EXPECT_EQ(std::memcmp(one.data(), two.data(), sizeof(float) * one.size()), 0);
  // The comparison can fail: another seed trains other bits.
  const Vector<float> other = trainedParameters(4, data, &two_threads);
  EXPECT_NE(std::memcmp(one.data(), other.data(), sizeof(float) * one.size()), 0);
}

// A step of one row chunk runs on the calling thread: the pool passed in the options gets no
// dispatch from it (a two-chunk step does), and its bits are those of a one-thread pool.
TEST(DdpmTrainer, AStepOfOneChunkRunsOnTheCallingThread) {
  const Dataset data = smallDataset(300, 8);
  dse::ThreadPool one_thread(1), two_threads(2);
  const auto train = [&](Index batch, dse::ThreadPool& pool) {
    Rng init(5);
    MlpDenoiser<float> model(kSmall, init);
    DdpmTrainerOptions options = quickOptions(3);
    options.batch_size = batch;
    options.pool = &pool;
    DdpmTrainer trainer(model, BetaSchedule::cosine(100), data.trajectories, data.observations, options);
    const std::uint64_t before = pool.numDispatches();
    trainer.train();
    return std::pair{model.parameters(), pool.numDispatches() - before};
  };
  const auto [small_one, small_one_dispatches] = train(64, one_thread);
  const auto [small_two, small_two_dispatches] = train(64, two_threads);
  EXPECT_EQ(small_two_dispatches, 0u) << "a one-chunk step dispatched to the pool";
  EXPECT_EQ(std::memcmp(small_one.data(), small_two.data(), sizeof(float) * small_one.size()), 0);
  const auto [large_two, large_two_dispatches] = train(256, two_threads);
  EXPECT_GT(large_two_dispatches, 0u) << "two chunks run on the pool";
}

// One step is, to the bit: the chunks' loss gradients summed in chunk order, clipped by
// clipGradientNorm, then one Adam step at the schedule's first rate. The trainer applies the clip
// factor inside Adam's pass instead of to a stored gradient, and with one chunk reads its gradient
// where the chunk wrote it; this holds it to the stored form.
void checkFirstStep(Index batch_size, Index expected_chunks, std::uint64_t seed) {
  const Dataset data = smallDataset(300, 11);
  Rng init(5);
  MlpDenoiser<float> model(kSmall, init);
  const MlpDenoiser<float> start = model;
  DdpmTrainerOptions o = quickOptions(seed);
  o.batch_size = batch_size;
  o.clip_norm = 1e-3;  // below the gradient's norm, so that the step clips
  o.ema_decay = 0.0;
  const BetaSchedule schedule = BetaSchedule::cosine(100);
  DdpmTrainer trainer(model, schedule, data.trajectories, data.observations, o);
  trainer.step();

  const Index a = kSmall.action_dim, obs = kSmall.observation_dim, params = start.numParameters();
  const dse::MinibatchSampler<float> sampler(data.trajectories, data.observations, schedule.numTrainSteps());
  const dse::RowChunks chunks = dse::RowChunks::of(o.batch_size, DdpmTrainer<MlpDenoiser<float>>::kRowsPerChunk);
  ASSERT_EQ(chunks.count, expected_chunks);
  ASSERT_EQ(trainer.numChunks(), expected_chunks);
  Vector<float> grad;
  for (Index c = 0; c < chunks.count; ++c) {
    dse::Minibatch<float> batch;
    batch.resize(chunks.size(c), a, obs);
    Rng rng(o.seed, static_cast<std::uint64_t>(c));  // step 0's stream of chunk c
    sampler.draw(batch, rng);
    dse::DdpmLossWorkspace<MlpDenoiser<float>> ws;
    Vector<float> part = Vector<float>::Zero(params);
    dse::ddpmLoss(start, schedule, batch.a0, batch.obs, batch.t, batch.eps, ws, &part,
                  1.0 / (static_cast<double>(o.batch_size) * static_cast<double>(a)));
    if (c == 0)
      grad = part;
    else
      grad += part;
  }
  const double norm = dse::clipGradientNorm(grad, o.clip_norm);
  EXPECT_EQ(norm, trainer.lastGradientNorm());
  ASSERT_GT(norm, o.clip_norm);
  dse::Adam<float> adam(params, dse::AdamOptions{o.learning_rate, o.beta1, o.beta2, o.epsilon, o.weight_decay});
  Vector<float> expected = start.parameters();
  adam.step(expected, grad,
            dse::WarmupCosineSchedule(o.learning_rate, o.warmup_steps, o.steps, o.min_learning_rate)(0));
  EXPECT_EQ(std::memcmp(expected.data(), model.parameters().data(), sizeof(float) * params), 0);
  EXPECT_GT((expected - start.parameters()).cwiseAbs().maxCoeff(), 0.0f);
}

TEST(DdpmTrainer, AStepIsTheChunkGradientsSummedClippedThenAdam) { checkFirstStep(256, 2, 6); }
TEST(DdpmTrainer, AOneChunkStepIsThatChunksGradientClippedThenAdam) { checkFirstStep(64, 1, 7); }

// The EMA, blended inside Adam's pass, is ParameterEma::update applied to every step's parameters,
// to the bit, with one row chunk and with two.
TEST(DdpmTrainer, TheEmaIsItsUpdateOfEveryStepsParameters) {
  const Dataset data = smallDataset(300, 13);
  for (const Index batch : {Index{40}, Index{256}}) {
    Rng init(5);
    MlpDenoiser<float> model(kSmall, init);
    DdpmTrainerOptions o = quickOptions(8);
    o.batch_size = batch;
    o.ema_decay = 0.9;
    dse::ThreadPool pool(2);
    o.pool = &pool;
    DdpmTrainer trainer(model, BetaSchedule::cosine(100), data.trajectories, data.observations, o);
    dse::ParameterEma<float> expected(model.parameters(), o.ema_decay);
    for (int k = 0; k < 6; ++k) {
      trainer.step();
      expected.update(model.parameters());
    }
    EXPECT_EQ(std::memcmp(expected.parameters().data(), trainer.emaParameters().data(),
                          sizeof(float) * expected.parameters().size()),
              0)
        << "batch " << batch;
    EXPECT_GT((expected.parameters() - model.parameters()).cwiseAbs().maxCoeff(), 0.0f);
  }
}

// A TrainableModel with setParameters alone (no updateParametersInPlace) is trained through a copy
// of its parameters: the same bits as dse's denoiser updated in place, its EMA included.
struct SetParametersOnly : MlpDenoiser<float> {
  using MlpDenoiser<float>::MlpDenoiser;
  template <class Update>
  void updateParametersInPlace(Update&&) = delete;
  void setParameters(const Eigen::Ref<const Vector<float>>& p) {
    ++calls;
    MlpDenoiser<float>::setParameters(p);
  }
  int calls = 0;
};
static_assert(dse::TrainableModel<SetParametersOnly>);

TEST(DdpmTrainer, AModelWithSetParametersAloneTrainsToTheSameBits) {
  const Dataset data = smallDataset(300, 14);
  for (const Index batch : {Index{64}, Index{256}}) {
    DdpmTrainerOptions o = quickOptions(9);
    o.batch_size = batch;
    Rng init_a(5), init_b(5);
    MlpDenoiser<float> in_place(kSmall, init_a);
    SetParametersOnly copied(kSmall, init_b);
    DdpmTrainer a(in_place, BetaSchedule::cosine(100), data.trajectories, data.observations, o);
    DdpmTrainer b(copied, BetaSchedule::cosine(100), data.trajectories, data.observations, o);
    a.train();
    b.train();
    EXPECT_EQ(copied.calls, o.steps);  // the copy path ran
    const auto same = [](const Vector<float>& x, const Vector<float>& y) {
      return x.size() == y.size() && std::memcmp(x.data(), y.data(), sizeof(float) * x.size()) == 0;
    };
    EXPECT_TRUE(same(in_place.parameters(), copied.parameters())) << "batch " << batch;
    EXPECT_TRUE(same(a.emaParameters(), b.emaParameters())) << "batch " << batch;
  }
}

// A rate beyond float's range makes the first update infinite: the in-place update names it, and a
// model with setParameters alone rejects it there and keeps its parameters.
TEST(DdpmTrainer, AnUpdateThatLeavesANonFiniteParameterIsAnError) {
  const Dataset data = smallDataset(100, 15);
  DdpmTrainerOptions o = quickOptions(10);
  o.learning_rate = 1e300;
  o.warmup_steps = 0;
  Rng init_a(5), init_b(5);
  MlpDenoiser<float> in_place(kSmall, init_a);
  DdpmTrainer a(in_place, BetaSchedule::cosine(100), data.trajectories, data.observations, o);
  try {
    a.step();
    ADD_FAILURE() << "no error";
  } catch (const dse::NumericalError& e) {
    EXPECT_NE(std::string(e.what()).find("step 1 left a parameter that is not finite"), std::string::npos) << e.what();
  }
  SetParametersOnly copied(kSmall, init_b);
  const Vector<float> before = copied.parameters();
  DdpmTrainer b(copied, BetaSchedule::cosine(100), data.trajectories, data.observations, o);
  EXPECT_THROW(b.step(), dse::InvalidArgument);
  EXPECT_EQ(copied.parameters(), before);
}

TEST(DdpmTrainer, StopsWithNumericalErrorOnANonFiniteLoss) {
  // A learning rate of 1e30 sends the parameters to infinity in the first step; the next loss is
  // not finite. The trainer names the step and keeps the previous (already broken) parameters out
  // of any file: nothing saves on the way.
  const Dataset data = smallDataset(300, 8);
  Rng init(5);
  MlpDenoiser<float> model(kSmall, init);
  DdpmTrainerOptions o = quickOptions(1);
  o.learning_rate = 1e30;
  o.warmup_steps = 0;
  o.clip_norm = 0.0;
  DdpmTrainer trainer(model, BetaSchedule::cosine(100), data.trajectories, data.observations, o);
  try {
    trainer.train();
    ADD_FAILURE() << "trained " << trainer.stepsTaken() << " steps without an error";
  } catch (const dse::NumericalError& e) {
    EXPECT_NE(std::string(e.what()).find("DdpmTrainer: the"), std::string::npos) << e.what();
    EXPECT_LT(trainer.stepsTaken(), o.steps);
  }
}

TEST(DdpmTrainer, LossFallsAndEmaTrailsTheParameters) {
  const Dataset data = smallDataset(500, 9);
  Rng init(5);
  MlpDenoiser<float> model(kSmall, init);
  DdpmTrainerOptions o = quickOptions(4);
  o.steps = 300;
  o.clip_norm = 0.0;
  DdpmTrainer trainer(model, BetaSchedule::cosine(100), data.trajectories, data.observations, o);
  const double first = trainer.step();
  const dse::TrainingSummary summary = trainer.train();
  EXPECT_EQ(summary.steps, 300);
  EXPECT_FALSE(summary.stopped_on_plateau);
  EXPECT_LT(summary.smoothed_loss, 0.6 * first);
  EXPECT_EQ(trainer.numChunks(), 2);
  EXPECT_NEAR(trainer.lastLearningRate(), dse::WarmupCosineSchedule(3e-3, 2, 300)(299), 1e-18);
  const Vector<float>& ema = trainer.emaParameters();
  EXPECT_GT((ema - model.parameters()).cwiseAbs().maxCoeff(), 0.0f);
  EXPECT_LT((ema - model.parameters()).norm(), 0.2 * model.parameters().norm());
}

TEST(DdpmTrainer, PlateauStopTriggers) {
  const Dataset data = smallDataset(200, 10);
  Rng init(5);
  MlpDenoiser<float> model(kSmall, init);
  DdpmTrainerOptions o;
  o.steps = 1000;
  o.batch_size = 64;
  o.learning_rate = 1e-12;  // the loss cannot improve
  o.plateau_patience = 40;
  o.plateau_tolerance = 0.25;
  DdpmTrainer trainer(model, BetaSchedule::cosine(100), data.trajectories, data.observations, o);
  const dse::TrainingSummary summary = trainer.train();
  EXPECT_TRUE(summary.stopped_on_plateau);
  EXPECT_EQ(summary.steps, 41);  // best set at step 1, then 40 steps without a 25% improvement

  o.plateau_patience = 0;
  o.steps = 60;
  MlpDenoiser<float> again(kSmall, init);
  DdpmTrainer no_stop(again, BetaSchedule::cosine(100), data.trajectories, data.observations, o);
  EXPECT_EQ(no_stop.train().steps, 60);
}

TEST(DdpmTrainer, ReportsProgress) {
  const Dataset data = smallDataset(100, 11);
  Rng init(5);
  MlpDenoiser<float> model(kSmall, init);
  DdpmTrainerOptions o;
  o.steps = 25;
  o.batch_size = 32;
  o.progress_every = 10;
  std::vector<dse::TrainingProgress> reports;
  o.progress = [&](const dse::TrainingProgress& p) { reports.push_back(p); };
  DdpmTrainer trainer(model, BetaSchedule::cosine(100), data.trajectories, data.observations, o);
  trainer.train();
  ASSERT_EQ(reports.size(), 3u);
  EXPECT_EQ(reports[0].step, 10);
  EXPECT_EQ(reports[1].step, 20);
  EXPECT_EQ(reports[2].step, 25);
  EXPECT_EQ(reports[2].total_steps, 25);
  EXPECT_EQ(reports[2].eta_seconds, 0.0);
  EXPECT_GT(reports[0].steps_per_second, 0.0);
  EXPECT_GT(reports[0].eta_seconds, 0.0);

  std::ostringstream out;
  dse::progressPrinter(out)(reports[1]);
  EXPECT_TRUE(std::regex_match(out.str(), std::regex("step +20/25  loss [0-9.]+  smoothed [0-9.]+  lr [0-9.e+-]+  "
                                                     "\\|g\\| [0-9.e+-]+  [0-9.]+ steps/s  ETA [0-9.]+s\n")))
      << out.str();
  EXPECT_EQ(dse::formatDuration(3725.0), "1h02m");
  EXPECT_EQ(dse::formatDuration(187.0), "3m07s");
}

TEST(DdpmTrainer, FineTuningStartsFromThePretrainedParameters) {
  const Dataset data = smallDataset(100, 12);
  Rng init(5);
  const MlpDenoiser<float> pretrained(kSmall, init);
  MlpDenoiser<float> model(kSmall);  // zeros
  DdpmTrainerOptions o;
  o.steps = 5;
  o.batch_size = 16;
  o.ema_decay = 0.5;
  DdpmTrainer trainer(model, BetaSchedule::cosine(100), data.trajectories, data.observations, o);
  trainer.step();
  trainer.startFrom(pretrained);
  EXPECT_EQ(model.parameters(), pretrained.parameters());
  EXPECT_EQ(trainer.emaParameters(), pretrained.parameters());
  EXPECT_EQ(trainer.stepsTaken(), 0);
  trainer.train();
  EXPECT_EQ(trainer.stepsTaken(), 5);
  EXPECT_GT((model.parameters() - pretrained.parameters()).cwiseAbs().maxCoeff(), 0.0f);
  MlpArchitecture wider = kSmall;
  wider.width = 17;
  EXPECT_THROW(trainer.startFrom(MlpDenoiser<float>(wider)), dse::InvalidArgument);
}

TEST(DdpmTrainer, RejectsBadSetup) {
  const Dataset data = smallDataset(20, 13);
  MlpDenoiser<float> model(kSmall);
  const BetaSchedule schedule = BetaSchedule::cosine(100);
  DdpmTrainerOptions o;
  EXPECT_THROW(DdpmTrainer(model, schedule, data.trajectories.leftCols(6), data.observations, o),
               dse::DimensionMismatch);
  EXPECT_THROW(DdpmTrainer(model, schedule, data.trajectories, data.observations.topRows(5), o),
               dse::DimensionMismatch);
  Batch<double> bad = data.trajectories;
  bad(3, 3) = std::nan("");
  EXPECT_THROW(DdpmTrainer(model, schedule, bad, data.observations, o), dse::InvalidArgument);
  o.batch_size = 0;
  EXPECT_THROW(DdpmTrainer(model, schedule, data.trajectories, data.observations, o), dse::InvalidArgument);
  o.batch_size = 8;
  o.warmup_steps = 2000;  // more than the 1000 steps
  EXPECT_THROW(DdpmTrainer(model, schedule, data.trajectories, data.observations, o), dse::InvalidArgument);
  o.warmup_steps = 0;
  o.ema_decay = 1.0;
  EXPECT_THROW(DdpmTrainer(model, schedule, data.trajectories, data.observations, o), dse::InvalidArgument);
  o.ema_decay = 0.0;
  DdpmTrainer no_ema(model, schedule, data.trajectories, data.observations, o);
  EXPECT_THROW(static_cast<void>(no_ema.emaParameters()), dse::InvalidArgument);
}

// The paper's Fig. 2: two diffusion models trained on 2-D unit Gaussians at (5, 5) and (-5, -5),
// sampled alone and composed 1:1 with DDPM (cosine schedule, T = 100).
TEST(DdpmTrainer, LearnsTwoGaussiansAndTheirCompositionLandsBetween) {
  using Model = MlpDenoiser<float>;
  using Policy = dse::DiffusionPolicy<Model>;
  const BetaSchedule schedule = BetaSchedule::cosine(100);
  const Batch<double> upper = gaussianSamples(4000, 2, 5.0, 1.0, 21);
  const Batch<double> lower = gaussianSamples(4000, 2, -5.0, 1.0, 22);
  Batch<double> pooled(8000, 2);
  pooled << upper, lower;
  // One normaliser for both, as composition requires: each cluster lands near +-1 with spread 0.2.
  const dse::Normalizer normalizer = dse::Normalizer::fit(dse::Normalizer::Kind::kGaussian, pooled, 2);
  DdpmTrainerOptions o;
  o.steps = 2000;
  o.batch_size = 256;
  o.learning_rate = 2e-3;
  o.warmup_steps = 100;
  o.min_learning_rate = 1e-5;
  o.seed = 5;
  const MlpArchitecture arch{2, 0, 64, 3, 16};
  const auto train = [&](const Batch<double>& data, std::uint64_t seed) {
    Batch<double> normalised = data;
    normalizer.normalize<double>(normalised);
    Rng init(seed);
    Model model(arch, init);
    DdpmTrainer trainer(model, schedule, normalised, Batch<double>(normalised.rows(), 0), o);
    trainer.train();
    return Policy(model, schedule, normalizer, 1, 2);
  };
  const Policy a = train(upper, 1), b = train(lower, 2);

  const dse::SamplingPlan plan = dse::makeDdpmPlan(schedule);
  const dse::NoiseTape<float> tape(plan, 2000, 2, 77);
  const auto meanOf = [&](const auto& model) {
    Batch<float> out(2000, 2);
    dse::sample(model, plan, tape, Batch<float>(0, 0), out);
    normalizer.denormalize<float>(out);
    return Eigen::Vector2d(out.cast<double>().colwise().mean().transpose());
  };
  const Eigen::Vector2d mean_a = meanOf(a), mean_b = meanOf(b);
  EXPECT_LT((mean_a - Eigen::Vector2d(5, 5)).cwiseAbs().maxCoeff(), 0.2) << mean_a.transpose();
  EXPECT_LT((mean_b - Eigen::Vector2d(-5, -5)).cwiseAbs().maxCoeff(), 0.2) << mean_b.transpose();
  // Measured: means (5.05, 5.05) and (-4.94, -4.95). 1:1 lands between the two (0.14, 0.14); 2:1
  // and 1:2 shift towards the heavier one (1.90, 1.91) and (-1.65, -1.65): the interpolation of the
  // paper's Fig. 2.
  const Eigen::Vector2d mean_ab = meanOf(dse::Composition<Policy, Policy>(Eigen::Vector2d(0.5, 0.5), a, b));
  EXPECT_LT(mean_ab.cwiseAbs().maxCoeff(), 0.5) << mean_ab.transpose();
  const Eigen::Vector2d mean_2a = meanOf(dse::Composition<Policy, Policy>(Eigen::Vector2d(2.0 / 3, 1.0 / 3), a, b));
  const Eigen::Vector2d mean_2b = meanOf(dse::Composition<Policy, Policy>(Eigen::Vector2d(1.0 / 3, 2.0 / 3), a, b));
  EXPECT_GT(mean_2a.minCoeff(), 0.75) << mean_2a.transpose();
  EXPECT_LT(mean_2a.maxCoeff(), 3.5) << mean_2a.transpose();
  EXPECT_LT(mean_2b.maxCoeff(), -0.75) << mean_2b.transpose();
  EXPECT_GT(mean_2b.minCoeff(), -3.5) << mean_2b.transpose();
}

}  // namespace
