#pragma once
// DiffusionPolicy: a noise-prediction model together with everything needed to sample from it and
// to read its samples: the noise schedule it was trained on, the normaliser of its data, the
// temporal basis of its actions and the trajectory shape.
//
// Trajectories have `horizon` waypoints of a `dof`-joint robot, one row of horizon * dof entries
// (dse/batch.hpp); the observation is the initial joint configuration (dof entries) or nothing. Both
// are normalised by the same per-joint Normalizer (x - shift) / scale. The model's actions are the
// coefficients of the normalised trajectory in the policy's TemporalBasis (dse/data/temporal_basis.hpp),
// K * dof entries: encode() maps joint trajectories to them and decode() back. With the identity
// basis (the default) the actions are the normalised waypoints.
//
// The schedule is kept as the type given (any NoiseSchedule; BetaSchedule by default): a user's
// schedule is sampled as it is, never re-derived from rounded betas.
//
// The policy is itself a ScoreModel (and a DifferentiableScoreModel or a LinearizingScoreModel when
// its model is one): it
// forwards to the model and declares numTrainSteps(), so a sampler or a composition checks that
// every policy agrees on T (a step outside [0, T) is an InvalidArgument). Immutable once built;
// thread-safety is the model's.

#include <concepts>
#include <utility>

#include "dse/batch.hpp"
#include "dse/data/normalizer.hpp"
#include "dse/data/temporal_basis.hpp"
#include "dse/diffusion/linearizing_score_model.hpp"
#include "dse/diffusion/noise_schedule.hpp"
#include "dse/diffusion/score_model.hpp"
#include "dse/diffusion/score_model_arguments.hpp"
#include "dse/error.hpp"

namespace dse {

template <ScoreModel Model, NoiseSchedule Schedule = BetaSchedule>
class DiffusionPolicy {
 public:
  using Scalar = typename Model::Scalar;
  using ScheduleType = Schedule;
  using Workspace = WorkspaceOf<Model>;
  using Linearization = LinearizationOf<Model>;  // NoLinearization unless the model linearizes

  // DimensionMismatch unless horizon, dof >= 1, the basis (the identity when empty) is of this
  // horizon, model.actionDim() == K * dof for the basis' K coefficients, the model's declared
  // horizon (if any) == K, normalizer.dim() == dof and model.observationDim() is 0 or dof. The
  // horizon check is not implied by the others: a DiT of horizon 16 x dof 14 has the actionDim 224
  // of horizon 32 x dof 7, and the same observation and normaliser sizes.
  DiffusionPolicy(Model model, Schedule schedule, Normalizer normalizer, Index horizon, Index dof,
                  TemporalBasis basis = {})
      : model_(std::move(model)),
        schedule_(std::move(schedule)),
        normalizer_(std::move(normalizer)),
        basis_(std::move(basis)),
        horizon_(horizon),
        dof_(dof) {
    if (horizon < 1 || dof < 1)
      throw DimensionMismatch(
          formatMessage("DiffusionPolicy: horizon = ", horizon, " and dof = ", dof, " must both be >= 1"));
    if (basis_.empty()) basis_ = TemporalBasis::identity(horizon);
    if (basis_.horizon() != horizon)
      throw DimensionMismatch(formatMessage("DiffusionPolicy: the basis (", basis_.describe(),
                                            ") is not of the policy's horizon ", horizon));
    const Index K = basis_.numCoefficients();
    if (model_.actionDim() != K * dof)
      throw DimensionMismatch(formatMessage("DiffusionPolicy: the model's actionDim is ", model_.actionDim(),
                                            ", expected coefficients * dof = ", K, " * ", dof, " (basis ",
                                            basis_.describe(), ")"));
    if (const Index declared = declaredHorizon(model_); declared != 0 && declared != K)
      throw DimensionMismatch(formatMessage("DiffusionPolicy: the model's horizon is ", declared,
                                            ", the policy's horizon is ", horizon, " with ", K, " basis steps (",
                                            basis_.describe(), ")"));
    if (normalizer_.dim() != dof)
      throw DimensionMismatch(
          formatMessage("DiffusionPolicy: the normaliser has dimension ", normalizer_.dim(), ", expected dof = ", dof));
    if (model_.observationDim() != 0 && model_.observationDim() != dof)
      throw DimensionMismatch(formatMessage("DiffusionPolicy: the model's observationDim is ", model_.observationDim(),
                                            ", expected 0 or dof = ", dof));
  }

  [[nodiscard]] const Model& model() const { return model_; }
  [[nodiscard]] const Schedule& schedule() const { return schedule_; }
  [[nodiscard]] const Normalizer& normalizer() const { return normalizer_; }
  [[nodiscard]] const TemporalBasis& basis() const { return basis_; }
  [[nodiscard]] Index horizon() const { return horizon_; }
  [[nodiscard]] Index dof() const { return dof_; }
  [[nodiscard]] Index actionDim() const { return model_.actionDim(); }
  [[nodiscard]] Index observationDim() const { return model_.observationDim(); }
  [[nodiscard]] int numTrainSteps() const { return schedule_.numTrainSteps(); }

  // In place, per joint; DimensionMismatch if the columns are not whole waypoints of dof entries.
  void normalize(BatchRef<Scalar> batch) const { normalizer_.normalize<Scalar>(batch); }
  void denormalize(BatchRef<Scalar> batch) const { normalizer_.denormalize<Scalar>(batch); }

  // Joint trajectories (B x horizon * dof) -> the model's actions (B x K * dof), and back.
  template <class S>
  [[nodiscard]] Batch<S> encode(Batch<S> trajectories) const {
    normalizer_.normalize<S>(trajectories);
    return basis_.encode<S>(trajectories);
  }
  template <class S>
  [[nodiscard]] Batch<S> decode(ConstBatchRef<S> actions) const {
    Batch<S> trajectories = basis_.decode<S>(actions);
    normalizer_.denormalize<S>(trajectories);
    return trajectories;
  }

  void predictNoise(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, BatchRef<Scalar> eps,
                    Workspace& ws) const {
    detail::checkTrainStep("DiffusionPolicy::predictNoise", t, numTrainSteps());
    dse::predictNoise(model_, a_t, t, obs, eps, ws);
  }

  void noiseVjp(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, ConstBatchRef<Scalar> cotangent,
                BatchRef<Scalar> grad, Workspace& ws) const requires DifferentiableScoreModel<Model> {
    detail::checkTrainStep("DiffusionPolicy::noiseVjp", t, numTrainSteps());
    dse::noiseVjp(model_, a_t, t, obs, cotangent, grad, ws);
  }

  void predictNoise(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, BatchRef<Scalar> eps, Workspace& ws,
                    Linearization& lin) const requires LinearizingScoreModel<Model> {
    detail::checkTrainStep("DiffusionPolicy::predictNoise", t, numTrainSteps());
    model_.predictNoise(a_t, t, obs, eps, ws, lin);
  }

  void noiseVjp(const Linearization& lin, ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs,
                ConstBatchRef<Scalar> cotangent, BatchRef<Scalar> grad,
                Workspace& ws) const requires LinearizingScoreModel<Model> {
    detail::checkTrainStep("DiffusionPolicy::noiseVjp", t, numTrainSteps());
    model_.noiseVjp(lin, a_t, t, obs, cotangent, grad, ws);
  }

 private:
  Model model_;
  Schedule schedule_;
  Normalizer normalizer_;
  TemporalBasis basis_;
  Index horizon_;
  Index dof_;
};

}  // namespace dse
