#pragma once
// The LinearizingComposition concept: a ComposedScoreModel whose members' VJPs can reuse the
// forward passes, so that the weight search's reverse pass does not run them again.

#include <utility>

#include "dse/batch.hpp"
#include "dse/diffusion/composed_score_model.hpp"
#include "dse/erased_value.hpp"

namespace dse {

// A composition whose members' VJPs can reuse the forward passes: lin, one per member and call,
// keeps member i's linearization from predictMemberNoise for memberNoiseVjp.
template <class M>
concept LinearizingComposition = ComposedScoreModel<M> &&
    requires(const M& m, Index i, ConstBatchRef<typename M::Scalar> a_t, int t, ConstBatchRef<typename M::Scalar> obs,
             BatchRef<typename M::Scalar> eps, ConstBatchRef<typename M::Scalar> cotangent,
             BatchRef<typename M::Scalar> grad, WorkspaceOf<M>& ws, ErasedValue& lin) {
  m.predictMemberNoise(i, a_t, t, obs, eps, ws, lin);
  m.memberNoiseVjp(i, std::as_const(lin), a_t, t, obs, cotangent, grad, ws);
};

}  // namespace dse
