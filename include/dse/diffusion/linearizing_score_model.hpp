#pragma once
// The LinearizingScoreModel concept: a DifferentiableScoreModel whose VJP can reuse its forward
// pass. A reverse pass through a sampler (the weight search's exact gradient) otherwise runs every
// model's forward pass twice: once to sample, once more inside noiseVjp.
//
// A LinearizingScoreModel M provides
//   typename M::Linearization                               default-constructible; grows on first use
//   m.predictNoise(a_t, t, obs, eps, ws, lin)               predictNoise, which also keeps in lin what
//                                                           the VJP at (a_t, t, obs) needs
//   m.noiseVjp(lin, a_t, t, obs, cotangent, grad, ws)       noiseVjp(a_t, t, obs, cotangent, grad, ws)
//                                                           at the point lin was recorded, bit for bit,
//                                                           without the forward pass
// a_t, t and obs of the VJP are those of the recording call; a model may read them or check them
// against lin (InvalidArgument for a lin recorded for another batch, or never recorded).
//
// Call through dse::predictNoise / dse::noiseVjp with a LinearizationOf<M> below: for any other
// DifferentiableScoreModel the linearization is empty and the VJP runs the forward pass again.

#include <type_traits>
#include <utility>

#include "dse/batch.hpp"
#include "dse/diffusion/score_model.hpp"

namespace dse {

struct NoLinearization {};

namespace detail {
template <class M>
struct LinearizationOf {
  using type = NoLinearization;
};
template <class M>
requires requires { typename M::Linearization; }
struct LinearizationOf<M> {
  using type = typename M::Linearization;
};
}  // namespace detail

template <class M>
using LinearizationOf = typename detail::LinearizationOf<std::remove_cvref_t<M>>::type;

template <class M>
concept LinearizingScoreModel = DifferentiableScoreModel<M> && requires {
  typename M::Linearization;
} && requires(const M& m, ConstBatchRef<typename M::Scalar> a_t, int t, ConstBatchRef<typename M::Scalar> obs,
              BatchRef<typename M::Scalar> eps, ConstBatchRef<typename M::Scalar> cotangent,
              BatchRef<typename M::Scalar> grad, WorkspaceOf<M>& ws, typename M::Linearization& lin) {
  m.predictNoise(a_t, t, obs, eps, ws, lin);
  m.noiseVjp(std::as_const(lin), a_t, t, obs, cotangent, grad, ws);
};

// predictNoise that records lin for noiseVjp below (nothing to record for other models).
template <DifferentiableScoreModel M>
void predictNoise(const M& model, ConstBatchRef<typename M::Scalar> a_t, int t, ConstBatchRef<typename M::Scalar> obs,
                  BatchRef<typename M::Scalar> eps, WorkspaceOf<M>& ws, LinearizationOf<M>& lin) {
  if constexpr (LinearizingScoreModel<M>)
    model.predictNoise(a_t, t, obs, eps, ws, lin);
  else
    (void)lin, dse::predictNoise(model, a_t, t, obs, eps, ws);
}

// The VJP at the point where predictNoise recorded lin, from lin when the model linearizes.
template <DifferentiableScoreModel M>
void noiseVjp(const M& model, const LinearizationOf<M>& lin, ConstBatchRef<typename M::Scalar> a_t, int t,
              ConstBatchRef<typename M::Scalar> obs, ConstBatchRef<typename M::Scalar> cotangent,
              BatchRef<typename M::Scalar> grad, WorkspaceOf<M>& ws) {
  if constexpr (LinearizingScoreModel<M>)
    model.noiseVjp(lin, a_t, t, obs, cotangent, grad, ws);
  else
    (void)lin, dse::noiseVjp(model, a_t, t, obs, cotangent, grad, ws);
}

}  // namespace dse
