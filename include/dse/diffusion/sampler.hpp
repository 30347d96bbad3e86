#pragma once
// The batched reverse-diffusion sampler: runs a SamplingPlan on a ScoreModel with the noise of a
// NoiseTape and writes one sample per row.
//
//   x = tape.initial()                                           B x D, D = model.actionDim()
//   for k = 0..K-1:  eps = model(x, steps[k].t, obs);  x = applyDenoisingStep(steps[k], x, eps, z_k)
//   out = x
//
// Rows are split into chunks whose boundaries depend only on B and the SamplerOptions, never on the
// thread count; each chunk runs the whole plan with its own model workspace and buffers, and the
// chunks are shared among the pool's threads. Samples are therefore bit-identical for any number
// of threads. A Sampler owns its buffers: after the first call with a given B, further calls
// allocate nothing (a policy that replans in real time keeps one Sampler).
//
// With SamplerOptions::corrector, MCMC corrector steps (annealed Langevin, HMC, or MALA for models
// that state their energy) run at each step's t before its denoising update
// (dse/diffusion/corrector.hpp); their numbers come from per-row streams of the tape's seed, so
// corrected samples are bit-identical for any thread count too.
//
// With a LinearConstraint (the inpainting overload of sample), each step's denoised estimate is
// projected onto the row's affine set before the update (dse/diffusion/linear_constraint.hpp), so
// that the samples satisfy the constraint's equations to rounding.
//
// With a SamplerTrace the sampler also records every state x entering a step and the model's eps
// there: what a reverse-mode (adjoint) pass through the plan needs (denoisingStepVjp in
// dse/diffusion/sampling_plan.hpp). For a composition (ComposedScoreModel) the trace can also keep
// every member's eps at every step, weight 0 or not: what d/dw of the composed samples needs; and,
// for a LinearizingComposition, every member's linearization per step and row chunk, so that the
// reverse pass does not run the members' forward passes again. The weight search
// (dse/search/composed_mmd_objective.hpp) samples through this one loop.
//
// Errors: DimensionMismatch for shapes (tape B x D, out B x D, obs B x observationDim or empty
// when observationDim is 0, a constraint on B x D); InvalidArgument for a plan that fails
// validatePlan, corrector options that fail validateCorrector or ask for MALA on a model without
// energy, a trace asked of a corrected run (the trace and its reverse pass are the plain
// sampler's), a tape drawn for another plan, or a model that declares a numTrainSteps() other
// than the plan's; NumericalError if a sample is not finite (the model produced NaN or Inf).
// Exceptions thrown by the model pass through. `out` must not alias the tape or obs.
//
// Thread-safety: a Sampler is not re-entrant (it owns its buffers); distinct Samplers may run at
// the same time on distinct pools.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <utility>
#include <vector>

#include "dse/batch.hpp"
#include "dse/diffusion/composition.hpp"
#include "dse/diffusion/corrector.hpp"
#include "dse/diffusion/energy_score_model.hpp"
#include "dse/diffusion/linear_constraint.hpp"
#include "dse/diffusion/noise_tape.hpp"
#include "dse/diffusion/sampling_plan.hpp"
#include "dse/diffusion/score_model.hpp"
#include "dse/diffusion/score_model_arguments.hpp"
#include "dse/erased_value.hpp"
#include "dse/error.hpp"
#include "dse/finite_scan.hpp"
#include "dse/rng.hpp"
#include "dse/row_chunks.hpp"
#include "dse/thread_pool.hpp"

namespace dse {

template <class Scalar>
struct SamplerTrace {
  std::vector<Batch<Scalar>> states;  // K + 1 of B x D: states[k] enters step k, states[K] is the output
  std::vector<Batch<Scalar>> noise;   // K of B x D: the model's eps at step k
  // Set before sampling a ComposedScoreModel to also fill member_noise[k * N + i], K * N of B x D:
  // member i's eps at step k. Every member is then evaluated, whatever its weight.
  bool record_member_noise = false;
  std::vector<Batch<Scalar>> member_noise;
  // Set with record_member_noise for a LinearizingComposition to also keep member i's
  // linearization at step k for row chunk c (the sampler's RowChunks) in
  // memberLinearization(k, i, c). Their size is the model's: for MlpDenoiser depth x width
  // scalars per row, member and step.
  bool record_member_linearizations = false;
  std::vector<ErasedValue> member_linearizations;  // (k * N + i) * chunks + c
  Index linearization_members = 0, linearization_chunks = 0;

  [[nodiscard]] ErasedValue& memberLinearization(Index k, Index i, Index c) {
    return member_linearizations[static_cast<std::size_t>((k * linearization_members + i) * linearization_chunks + c)];
  }
  [[nodiscard]] const ErasedValue& memberLinearization(Index k, Index i, Index c) const {
    return member_linearizations[static_cast<std::size_t>((k * linearization_members + i) * linearization_chunks + c)];
  }
};

struct SamplerOptions {
  // RowChunks::of(B, rows_per_chunk, max_chunks): near-equal chunks (dse/row_chunks.hpp).
  Index rows_per_chunk = 32;
  Index max_chunks = 64;
  ThreadPool* pool = nullptr;    // nullptr: dse::currentThreadPool() at each call; the models run on it too
  CorrectorOptions corrector{};  // none by default

  [[nodiscard]] RowChunks rowChunks(Index rows) const { return RowChunks::of(rows, rows_per_chunk, max_chunks); }
};

template <ScoreModel M>
class Sampler {
 public:
  using Scalar = typename M::Scalar;

  // Throws InvalidArgument if the plan fails validatePlan.
  // Throws InvalidArgument if the plan fails validatePlan or the corrector validateCorrector, or for
  // MALA on a model that is not an EnergyScoreModel.
  explicit Sampler(SamplingPlan plan, SamplerOptions options = {}) : plan_(std::move(plan)), options_(options) {
    validatePlan(plan_);
    validateCorrector(options_.corrector);
    if constexpr (!EnergyScoreModel<M>)
      if (options_.corrector.kind == CorrectorKind::kMala && options_.corrector.enabled())
        throw InvalidArgument("Sampler: the MALA corrector needs a model that states its energy (EnergyScoreModel)");
  }

  [[nodiscard]] const SamplingPlan& plan() const { return plan_; }
  [[nodiscard]] const SamplerOptions& options() const { return options_; }

  // out(i, :) = the sample of row i (see the header comment); records into *trace when given.
  void sample(const M& model, const NoiseTape<Scalar>& tape, ConstBatchRef<Scalar> obs, BatchRef<Scalar> out,
              SamplerTrace<Scalar>* trace = nullptr) {
    check(model, tape, obs, out, trace);
    sampleChecked(model, tape, obs, out, trace, nullptr);
  }

  // The same, each step's x0 projected onto `constraint` (its targets as they are at this call).
  void sample(const M& model, const NoiseTape<Scalar>& tape, ConstBatchRef<Scalar> obs,
              const LinearConstraint<Scalar>& constraint, BatchRef<Scalar> out) {
    check(model, tape, obs, out, nullptr);
    if (constraint.rows() != out.rows() || constraint.dim() != out.cols())
      throw DimensionMismatch(formatMessage("Sampler::sample: a constraint on ", constraint.rows(), " x ",
                                            constraint.dim(), " for samples ", out.rows(), " x ", out.cols()));
    sampleChecked(model, tape, obs, out, nullptr, &constraint);
  }

 private:
  void sampleChecked(const M& model, const NoiseTape<Scalar>& tape, ConstBatchRef<Scalar> obs, BatchRef<Scalar> out,
                     SamplerTrace<Scalar>* trace, const LinearConstraint<Scalar>* constraint) {
    const Index rows = out.rows(), cols = out.cols(), steps = plan_.numSteps();
    const RowChunks row_chunks = options_.rowChunks(rows);
    chunks_.resize(static_cast<std::size_t>(row_chunks.count));
    bad_rows_.assign(static_cast<std::size_t>(row_chunks.count), -1);
    const bool empty_obs = obs.rows() != rows;
    if (empty_obs) no_obs_.resize(rows, 0);
    if (trace) {
      trace->states.resize(static_cast<std::size_t>(steps + 1));
      trace->noise.resize(static_cast<std::size_t>(steps));
      trace->member_noise.resize(trace->record_member_noise ? static_cast<std::size_t>(steps * numMembers(model)) : 0);
      for (auto& s : trace->states) s.resize(rows, cols);
      for (auto& e : trace->noise) e.resize(rows, cols);
      for (auto& e : trace->member_noise) e.resize(rows, cols);
      const bool linearize = trace->record_member_noise && trace->record_member_linearizations;
      trace->linearization_members = linearize ? numMembers(model) : 0;
      trace->linearization_chunks = linearize ? row_chunks.count : 0;
      trace->member_linearizations.resize(
          linearize ? static_cast<std::size_t>(steps * numMembers(model) * row_chunks.count) : 0);
    }
    const ThreadPoolScope scope(options_.pool);
    forEachRowChunk(row_chunks, [&](Index c, Index begin, Index n, int) {
      const ConstBatchRef<Scalar> chunk_obs = empty_obs ? ConstBatchRef<Scalar>(no_obs_.middleRows(begin, n))
                                                        : ConstBatchRef<Scalar>(obs.middleRows(begin, n));
      Chunk& chunk = chunks_[static_cast<std::size_t>(c)];
      run(model, tape, chunk_obs, c, begin, n, chunk, trace, constraint);
      out.middleRows(begin, n) = chunk.x;
      if (const auto bad = firstNonFinite(chunk.x)) bad_rows_[static_cast<std::size_t>(c)] = begin + bad->row;
    });
    for (const Index r : bad_rows_)
      if (r >= 0)
        throw NumericalError(formatMessage("Sampler::sample: sample ", r,
                                           " is not finite (the model's noise prediction produced NaN or Inf)"));
  }

  struct Chunk {
    WorkspaceOf<M> workspace;
    Batch<Scalar> x;       // the chunk's state, in the sampler's own (aligned) storage
    Batch<Scalar> eps;     // the model's prediction
    Batch<Scalar> buffer;  // the composed sum's scratch, when member noise is recorded
    // The corrector's: normals, momenta, proposals and their noise, energies, uniforms.
    Batch<Scalar> z, p, proposal, proposal_eps;
    Eigen::VectorXd energy, proposal_energy, u;
    Batch<Scalar> x0;         // a constraint's projected estimate
    Vector<Scalar> residual;  // and its scratch
  };

  static Index numMembers(const M& model) {
    if constexpr (ComposedScoreModel<M>)
      return model.numMembers();
    else
      return (void)model, 0;
  }

  void check(const M& model, const NoiseTape<Scalar>& tape, ConstBatchRef<Scalar> obs, ConstBatchRef<Scalar> out,
             const SamplerTrace<Scalar>* trace) const {
    constexpr const char* kWho = "Sampler::sample";
    if (trace && options_.corrector.enabled())
      throw InvalidArgument(formatMessage(kWho, ": a trace of a corrected run (the trace is the plain sampler's)"));
    if (trace && trace->record_member_noise && !ComposedScoreModel<M>)
      throw InvalidArgument(formatMessage(kWho, ": the trace asks for member noise, the model is not a composition"));
    if (trace && trace->record_member_linearizations && !(trace->record_member_noise && LinearizingComposition<M>))
      throw InvalidArgument(formatMessage(kWho,
                                          ": the trace asks for member linearizations, which need record_member_noise "
                                          "and a LinearizingComposition"));
    detail::checkBatch(kWho, "out", out.rows(), out.cols(), tape.rows(), model.actionDim());
    detail::checkBatch(kWho, "tape", tape.rows(), tape.cols(), out.rows(), model.actionDim());
    detail::checkObservations(kWho, out.rows(), model.observationDim(), obs.rows(), obs.cols());
    const int declared = declaredTrainSteps(model);
    if (declared != 0 && declared != plan_.num_train_steps)
      throw InvalidArgument(formatMessage(kWho, ": the model was trained with T = ", declared,
                                          " steps, the plan is for T = ", plan_.num_train_steps));
    if (tape.numSteps() != plan_.numSteps())
      throw InvalidArgument(
          formatMessage(kWho, ": the tape has noise for ", tape.numSteps(), " steps, the plan has ", plan_.numSteps()));
    for (Index k = 0; k < plan_.numSteps(); ++k)
      if (tape.hasStepNoise(k) != plan_.steps[static_cast<std::size_t>(k)].isStochastic())
        throw InvalidArgument(formatMessage(kWho, ": step ", k, (tape.hasStepNoise(k) ? " has" : " has no"),
                                            " noise on the tape but is", (tape.hasStepNoise(k) ? " not" : ""),
                                            " stochastic in the plan (a tape drawn for another plan)"));
  }

  void run(const M& model, const NoiseTape<Scalar>& tape, ConstBatchRef<Scalar> obs, Index c, Index begin, Index n,
           Chunk& chunk, SamplerTrace<Scalar>* trace, const LinearConstraint<Scalar>* constraint) const {
    chunk.x = tape.initial().middleRows(begin, n);
    chunk.eps.resize(n, tape.cols());
    if (constraint) chunk.x0.resize(n, tape.cols());
    for (std::size_t k = 0; k < plan_.steps.size(); ++k) {
      const DenoisingStep& step = plan_.steps[k];
      if (options_.corrector.enabled()) correct(model, step, k, tape.seed(), obs, begin, n, chunk);
      if (trace) trace->states[k].middleRows(begin, n) = chunk.x;
      if (trace && trace->record_member_noise)
        predictRecordingMembers(model, chunk, step.t, obs, *trace, k, c, begin, n);
      else
        dse::predictNoise(model, chunk.x, step.t, obs, chunk.eps, chunk.workspace);
      if (trace) trace->noise[k].middleRows(begin, n) = chunk.eps;
      const Batch<Scalar>& noise = tape.stepNoise(static_cast<Index>(k));  // empty for deterministic steps
      const ConstBatchRef<Scalar> z =
          step.isStochastic() ? ConstBatchRef<Scalar>(noise.middleRows(begin, n)) : ConstBatchRef<Scalar>(noise);
      if (constraint)
        applyDenoisingStep<Scalar>(step, plan_.clip, chunk.x, chunk.eps, z, chunk.x, chunk.x0,
                                   [&](BatchRef<Scalar> x0) { constraint->project(begin, x0, chunk.residual); });
      else
        applyDenoisingStep<Scalar>(step, plan_.clip, chunk.x, chunk.eps, z, chunk.x);
    }
    if (trace) trace->states.back().middleRows(begin, n) = chunk.x;
  }

  // The corrector's steps at step k's t on the chunk's rows (dse/diffusion/corrector.hpp for the
  // formulas). With sd = sqrt(1 - abar_t) the score is -eps / sd, so eta s(x) = -c sd eps.
  void correct(const M& model, const DenoisingStep& step, std::size_t k, std::uint64_t seed, ConstBatchRef<Scalar> obs,
               Index begin, Index n, Chunk& chunk) const {
    const CorrectorOptions& c = options_.corrector;
    const double sd = std::sqrt(1.0 - step.alpha_bar), eta = c.step_size * sd * sd;
    const auto drift = Scalar(-c.step_size * sd), diffusion = Scalar(std::sqrt(2.0 * eta));
    const Index cols = chunk.x.cols();
    chunk.z.resize(n, cols);
    chunk.u.resize(n);
    for (int l = 0; l < c.steps; ++l) {
      const std::uint64_t level_seed =
          Rng(seed, correctorStream(k, static_cast<std::uint64_t>(l), static_cast<std::uint64_t>(c.steps)))();
      for (Index i = 0; i < n; ++i) {
        Rng rng(level_seed, static_cast<std::uint64_t>(begin + i));
        for (Index j = 0; j < cols; ++j) chunk.z(i, j) = Scalar(rng.normal());
        chunk.u[i] = rng.uniform();
      }
      switch (c.kind) {
        case CorrectorKind::kLangevin:
          dse::predictNoise(model, chunk.x, step.t, obs, chunk.eps, chunk.workspace);
          chunk.x += drift * chunk.eps + diffusion * chunk.z;
          break;
        case CorrectorKind::kHmc: {
          // Leapfrog of step h = sqrt(2 c) sd, unit mass; a kick p += a s(x) is p -= (a / sd) eps.
          const double h = std::sqrt(2.0 * c.step_size) * sd;
          const auto half_kick = Scalar(0.5 * h / sd), kick = Scalar(h / sd), move = Scalar(h);
          chunk.p = chunk.z;
          dse::predictNoise(model, chunk.x, step.t, obs, chunk.eps, chunk.workspace);
          chunk.p -= half_kick * chunk.eps;
          for (int j = 0; j < c.leapfrog; ++j) {
            chunk.x += move * chunk.p;
            dse::predictNoise(model, chunk.x, step.t, obs, chunk.eps, chunk.workspace);
            chunk.p -= (j + 1 < c.leapfrog ? kick : half_kick) * chunk.eps;
          }
          break;
        }
        case CorrectorKind::kMala:
          if constexpr (EnergyScoreModel<M>) malaStep(model, step.t, sd, eta, obs, chunk);
          break;
        case CorrectorKind::kNone:
          break;
      }
    }
  }

  // x' = x + eta s(x) + sqrt(2 eta) z, kept where u < min(1, exp(E(x) - E(x') - (|x - x' - eta s(x')|^2 -
  // |x' - x - eta s(x)|^2) / (4 eta))), per row.
  void malaStep(const M& model, int t, double sd, double eta, ConstBatchRef<Scalar> obs,
                Chunk& chunk) const requires EnergyScoreModel<M> {
    const double c = eta / (sd * sd);
    const Index n = chunk.x.rows();
    chunk.energy.resize(n);
    chunk.proposal_energy.resize(n);
    dse::predictNoise(model, chunk.x, t, obs, chunk.eps, chunk.workspace);
    dse::energy(model, chunk.x, t, obs, chunk.energy, chunk.workspace);
    chunk.proposal = chunk.x + Scalar(-c * sd) * chunk.eps + Scalar(std::sqrt(2.0 * eta)) * chunk.z;
    chunk.proposal_eps.resize(n, chunk.x.cols());
    dse::predictNoise(model, chunk.proposal, t, obs, chunk.proposal_eps, chunk.workspace);
    dse::energy(model, chunk.proposal, t, obs, chunk.proposal_energy, chunk.workspace);
    for (Index i = 0; i < n; ++i) {
      double forward = 0.0, backward = 0.0;  // |x' - x - eta s(x)|^2, |x - x' - eta s(x')|^2
      for (Index j = 0; j < chunk.x.cols(); ++j) {
        const double dx = static_cast<double>(chunk.proposal(i, j)) - static_cast<double>(chunk.x(i, j));
        const double f = dx + c * sd * static_cast<double>(chunk.eps(i, j));
        const double b = -dx + c * sd * static_cast<double>(chunk.proposal_eps(i, j));
        forward += f * f;
        backward += b * b;
      }
      const double log_accept = chunk.energy[i] - chunk.proposal_energy[i] - (backward - forward) / (4.0 * eta);
      if (std::log(chunk.u[i]) < log_accept) chunk.x.row(i) = chunk.proposal.row(i);
    }
  }

  // chunk.eps = the composition's eps, summed as the composition sums it (bit for bit), from every
  // member's eps written to trace.member_noise[k * N + i] (with linearizations if asked for).
  static void predictRecordingMembers(const M& model, Chunk& chunk, int t, ConstBatchRef<Scalar> obs,
                                      SamplerTrace<Scalar>& trace, std::size_t k, Index c, Index begin, Index n) {
    if constexpr (ComposedScoreModel<M>) {
      const auto N = static_cast<std::size_t>(model.numMembers());
      for (std::size_t i = 0; i < N; ++i) {
        auto eps_i = trace.member_noise[k * N + i].middleRows(begin, n);
        if constexpr (LinearizingComposition<M>) {
          if (trace.linearization_chunks > 0) {
            model.predictMemberNoise(static_cast<Index>(i), chunk.x, t, obs, eps_i, chunk.workspace,
                                     trace.memberLinearization(static_cast<Index>(k), static_cast<Index>(i), c));
            continue;
          }
        }
        model.predictMemberNoise(static_cast<Index>(i), chunk.x, t, obs, eps_i, chunk.workspace);
      }
      detail::weightedSum<Scalar>(model.weights(), chunk.eps, chunk.buffer, [&](Index i, BatchRef<Scalar> dst) {
        dst = trace.member_noise[k * N + static_cast<std::size_t>(i)].middleRows(begin, n);
      });
    }
  }

  SamplingPlan plan_;
  SamplerOptions options_;
  std::vector<Chunk> chunks_;
  std::vector<Index> bad_rows_;
  Batch<Scalar> no_obs_;  // B x 0, for models without observations called with an empty obs
};

// One-shot form: builds a Sampler for this call (its buffers are freed on return).
template <ScoreModel M>
void sample(const M& model, const SamplingPlan& plan, const NoiseTape<typename M::Scalar>& tape,
            ConstBatchRef<typename M::Scalar> obs, BatchRef<typename M::Scalar> out,
            SamplerTrace<typename M::Scalar>* trace = nullptr, const SamplerOptions& options = {}) {
  Sampler<M>(plan, options).sample(model, tape, obs, out, trace);
}

}  // namespace dse
