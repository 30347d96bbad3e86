#pragma once
// The ComposedScoreModel concept: a composition whose members can be evaluated one by one, with
// the composition's workspace: what the sampler's member trace and the weight search read
// (dse/diffusion/composition.hpp, dse/diffusion/dynamic_composition.hpp).

#include <concepts>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/diffusion/score_model.hpp"

namespace dse {

// A composition whose members can be evaluated one by one, with the composition's workspace.
template <class M>
concept ComposedScoreModel = ScoreModel<M> &&
    requires(const M& m, Index i, ConstBatchRef<typename M::Scalar> a_t, int t, ConstBatchRef<typename M::Scalar> obs,
             BatchRef<typename M::Scalar> eps, WorkspaceOf<M>& ws) {
  { m.numMembers() } -> std::convertible_to<Index>;
  { m.weights() } -> std::convertible_to<const Eigen::VectorXd&>;
  m.predictMemberNoise(i, a_t, t, obs, eps, ws);
};

}  // namespace dse
