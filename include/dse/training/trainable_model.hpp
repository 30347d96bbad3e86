#pragma once
// The TrainableModel concept: what a trainer needs from a noise-prediction network.
//
// A TrainableModel M is a ScoreModel (dse/diffusion/score_model.hpp) that also provides
//   M::Architecture            its hyper-parameters, equality comparable: two models with equal
//                              architectures have the same parameter layout (fine-tuning checks it)
//   m.architecture()           -> const M::Architecture&
//   m.numParameters()          -> Index   P, the length of the flat parameter vector
//   m.parameters()             -> const Vector<Scalar>&   all P parameters, in one contiguous vector
//   m.setParameters(p)         replaces them; p has P finite entries (DimensionMismatch /
//                              InvalidArgument otherwise)
//   M::TrainingWorkspace       default-constructible scratch of one training forward/backward
//   m.trainingForward(a_t, t, obs, eps, ws)
//        eps(i, :) = eps_theta(a_t(i, :), t[i], obs(i, :)): like predictNoise, but every row has its
//        own diffusion step t[i] (a minibatch mixes steps). Keeps in `ws` whatever backward needs,
//        including copies of the inputs, so the caller may reuse its buffers afterwards.
//   m.trainingBackward(d_eps, grad, ws)
//        grad += (d L / d theta) given d_eps = d L / d eps of the last trainingForward on `ws`
//        (same rows). grad has P entries, in the layout of parameters(); it is accumulated into,
//        not overwritten, so minibatch chunks can share one vector or be reduced later.
// Optional: m.trainingBackwardInto(d_eps, grad, ws) writes the gradient instead of adding it, every
// entry (the bits of trainingBackward onto zeros); a trainer's chunks then skip zeroing their
// vectors (dse::ddpmLoss, GradientWrite::kOverwrite).
// trainingForward and trainingBackward are const and run on the calling thread: several threads
// may train-forward one model at once with distinct workspaces (the trainer splits a minibatch
// into row chunks that way). An MLP and a DiT-style transformer both fit: the flat vector is the
// optimiser's and the file's view of any parameter set, and per-row steps serve any embedding.

#include <concepts>
#include <span>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/diffusion/score_model.hpp"

namespace dse {

template <class M>
concept TrainableModel = ScoreModel<M> && std::copy_constructible<M> &&
    std::default_initializable<typename M::TrainingWorkspace> && std::equality_comparable<typename M::Architecture> &&
    requires(M& m, const M& cm, typename M::TrainingWorkspace& ws, const Vector<typename M::Scalar>& p,
             ConstBatchRef<typename M::Scalar> a_t, std::span<const int> t, ConstBatchRef<typename M::Scalar> obs,
             BatchRef<typename M::Scalar> eps, ConstBatchRef<typename M::Scalar> d_eps,
             Eigen::Ref<Vector<typename M::Scalar>> grad) {
  { cm.architecture() } -> std::convertible_to<const typename M::Architecture&>;
  { cm.numParameters() } -> std::convertible_to<Index>;
  { cm.parameters() } -> std::convertible_to<const Vector<typename M::Scalar>&>;
  m.setParameters(p);
  cm.trainingForward(a_t, t, obs, eps, ws);
  cm.trainingBackward(d_eps, grad, ws);
};

}  // namespace dse
