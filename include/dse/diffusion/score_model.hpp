#pragma once
// The ScoreModel concept: anything that predicts the noise of a batch of noisy actions.
//
// A ScoreModel M with scalar type M::Scalar provides
//   m.actionDim()       -> Index   columns of an action batch (horizon * dof for trajectories)
//   m.observationDim()  -> Index   columns of an observation batch (0 for unconditional models)
//   m.predictNoise(a_t, t, obs, eps [, ws])
// which writes eps(i, :) = eps_theta(a_t(i, :), t, obs(i, :)) for every row i of the batch in one
// call. a_t and eps are B x actionDim, obs is B x observationDim, t in [0, T) is the diffusion step
// of the training schedule. By Tweedie's formula eps_theta = -sqrt(1 - alphaBar_t) * grad log q_t.
//
// Models that need scratch memory declare a default-constructible M::Workspace and take it as the
// last argument; the model itself is then immutable and `predictNoise` is const and safe to call
// from several threads with distinct workspaces (the Model/Data split of Pinocchio). A workspace
// grows on first use and is reused without allocation for batches of the same size.
//
// DifferentiableScoreModel refines ScoreModel with the vector-Jacobian product in a_t:
//   m.noiseVjp(a_t, t, obs, cotangent, grad [, ws])
// writes grad(i, :) = cotangent(i, :) * d eps(i, :) / d a_t(i, :)  (rows are independent samples).
// The compositional-weight search uses it for exact reverse-mode gradients through the sampler.
//
// Always call through dse::predictNoise / dse::noiseVjp below, which supply the workspace argument
// only to models that take one.

#include <concepts>
#include <type_traits>

#include "dse/batch.hpp"

namespace dse {

struct NoWorkspace {};

namespace detail {
template <class M>
struct WorkspaceOf {
  using type = NoWorkspace;
};
template <class M>
requires requires { typename M::Workspace; }
struct WorkspaceOf<M> {
  using type = typename M::Workspace;
};
}  // namespace detail

template <class M>
using WorkspaceOf = typename detail::WorkspaceOf<std::remove_cvref_t<M>>::type;

namespace detail {
// The parts of the concepts below, named so that each concept is a plain conjunction.
template <class M>
concept HasScoreModelDims = requires(const M& m) {
  typename M::Scalar;
  { m.actionDim() } -> std::convertible_to<Index>;
  { m.observationDim() } -> std::convertible_to<Index>;
};
template <class M>
concept PredictsNoiseInWorkspace = requires(const M& m, ConstBatchRef<typename M::Scalar> a_t, int t,
                                            ConstBatchRef<typename M::Scalar> obs, BatchRef<typename M::Scalar> eps,
                                            dse::WorkspaceOf<M>& ws) {
  m.predictNoise(a_t, t, obs, eps, ws);
};
template <class M>
concept PredictsNoiseAlone = requires(const M& m, ConstBatchRef<typename M::Scalar> a_t, int t,
                                      ConstBatchRef<typename M::Scalar> obs, BatchRef<typename M::Scalar> eps) {
  m.predictNoise(a_t, t, obs, eps);
};
template <class M>
concept PredictsNoise = PredictsNoiseInWorkspace<M> || PredictsNoiseAlone<M>;
template <class M>
concept NoiseVjpInWorkspace = requires(const M& m, ConstBatchRef<typename M::Scalar> a_t, int t,
                                       ConstBatchRef<typename M::Scalar> obs,
                                       ConstBatchRef<typename M::Scalar> cotangent, BatchRef<typename M::Scalar> grad,
                                       dse::WorkspaceOf<M>& ws) {
  m.noiseVjp(a_t, t, obs, cotangent, grad, ws);
};
template <class M>
concept NoiseVjpAlone = requires(const M& m, ConstBatchRef<typename M::Scalar> a_t, int t,
                                 ConstBatchRef<typename M::Scalar> obs, ConstBatchRef<typename M::Scalar> cotangent,
                                 BatchRef<typename M::Scalar> grad) {
  m.noiseVjp(a_t, t, obs, cotangent, grad);
};
template <class M>
concept HasNoiseVjp = NoiseVjpInWorkspace<M> || NoiseVjpAlone<M>;
}  // namespace detail

template <class M>
concept ScoreModel = detail::HasScoreModelDims<M> && detail::PredictsNoise<M>;

template <class M>
concept DifferentiableScoreModel = ScoreModel<M> && detail::HasNoiseVjp<M>;

template <ScoreModel M>
void predictNoise(const M& model, ConstBatchRef<typename M::Scalar> a_t, int t, ConstBatchRef<typename M::Scalar> obs,
                  BatchRef<typename M::Scalar> eps, WorkspaceOf<M>& ws) {
  if constexpr (requires { model.predictNoise(a_t, t, obs, eps, ws); })
    model.predictNoise(a_t, t, obs, eps, ws);
  else
    model.predictNoise(a_t, t, obs, eps);
}

template <DifferentiableScoreModel M>
void noiseVjp(const M& model, ConstBatchRef<typename M::Scalar> a_t, int t, ConstBatchRef<typename M::Scalar> obs,
              ConstBatchRef<typename M::Scalar> cotangent, BatchRef<typename M::Scalar> grad, WorkspaceOf<M>& ws) {
  if constexpr (requires { model.noiseVjp(a_t, t, obs, cotangent, grad, ws); })
    model.noiseVjp(a_t, t, obs, cotangent, grad, ws);
  else
    model.noiseVjp(a_t, t, obs, cotangent, grad);
}

}  // namespace dse
