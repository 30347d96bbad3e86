#pragma once
// EnergyScoreModel: a ScoreModel that also states its energy per row,
//   E(x, t) = -log q_t(x) + const,   consistent with its noise: eps(x, t) = sqrt(1 - abar_t) grad_x E(x, t).
// A Metropolis-adjusted corrector (MALA, dse/diffusion/corrector.hpp) needs it to accept or reject;
// the Gaussian models' closed forms state it, and a static Composition of such models states
// sum_i w_i E_i, the energy of the product its weighted noise is the score of.
//   m.energy(a_t, t, obs, e[, ws])   e: one entry per row of a_t, in double

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/diffusion/score_model.hpp"

namespace dse {

template <class M>
concept EnergyScoreModel = ScoreModel<M> &&(
    requires(const M& m, ConstBatchRef<typename M::Scalar> a_t, int t, ConstBatchRef<typename M::Scalar> obs,
             Eigen::Ref<Eigen::VectorXd> e, WorkspaceOf<M>& ws) { m.energy(a_t, t, obs, e, ws); } ||
    requires(const M& m, ConstBatchRef<typename M::Scalar> a_t, int t, ConstBatchRef<typename M::Scalar> obs,
             Eigen::Ref<Eigen::VectorXd> e) { m.energy(a_t, t, obs, e); });

template <EnergyScoreModel M>
void energy(const M& model, ConstBatchRef<typename M::Scalar> a_t, int t, ConstBatchRef<typename M::Scalar> obs,
            Eigen::Ref<Eigen::VectorXd> e, WorkspaceOf<M>& ws) {
  if constexpr (requires { model.energy(a_t, t, obs, e, ws); })
    model.energy(a_t, t, obs, e, ws);
  else
    model.energy(a_t, t, obs, e);
}

}  // namespace dse
