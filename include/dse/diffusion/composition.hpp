#pragma once
// Compositions of score models: the weighted sum of their noise predictions, itself a ScoreModel
// (paper §4, "Diffusion Score Equilibrium"):
//   eps_comp(a_t, t, obs) = sum_i w_i eps_i(a_t, t, obs),   w on the simplex.
// The weights are finite, >= 0 and sum to 1 within kSimplexTolerance (dse/weights.hpp) (InvalidArgument naming the
// weights otherwise). Members of weight 0 are not evaluated, and w = e_i reproduces member i bit for bit. A composition
// is a DifferentiableScoreModel when its members are: VJP = sum_i w_i VJP_i.
//
//   Composition<M1, M2, ...>   a compile-time pack of heterogeneous member types, held by value (here)
//   DynamicComposition<S>      a runtime list of AnyScoreModel<S> (dse/diffusion/dynamic_composition.hpp)
//
// All members must agree on actionDim() and observationDim() (DimensionMismatch), and on
// numTrainSteps() where they declare it (InvalidArgument); the composition declares the common T.
// Members that declare a normaliser (dse/diffusion/score_model_arguments.hpp) must declare the
// same one (InvalidArgument naming both), and so must members that declare a temporal basis; the
// composition declares both in turn.
// The weight search reads each member separately through predictMemberNoise / memberNoiseVjp,
// which take the composition's Workspace (the ComposedScoreModel concept, dse/diffusion/composed_score_model.hpp). Its
// probes leave the simplex (f(w) is defined for any real weights): DynamicComposition::setAnyWeights takes finite
// weights without the simplex check. With an ErasedValue per call, predictMemberNoise also records member i's
// linearization (dse/diffusion/linearizing_score_model.hpp) and memberNoiseVjp reuses it, so that a reverse pass does
// not run the members' forward passes again (the LinearizingComposition concept,
// dse/diffusion/linearizing_composition.hpp).
//
// Thread-safety: const calls are safe from several threads with distinct Workspaces; setWeights
// must not run concurrently with any call.

#include <cstddef>
#include <tuple>
#include <type_traits>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/diffusion/composed_score_model.hpp"
#include "dse/diffusion/composition_common.hpp"
#include "dse/diffusion/dynamic_composition.hpp"  // the runtime form, used beside this one
#include "dse/diffusion/energy_score_model.hpp"
#include "dse/diffusion/linearizing_composition.hpp"
#include "dse/diffusion/linearizing_score_model.hpp"
#include "dse/diffusion/score_model.hpp"
#include "dse/diffusion/score_model_arguments.hpp"
#include "dse/erased_value.hpp"
#include "dse/error.hpp"

namespace dse {

template <ScoreModel... Ms>
requires(sizeof...(Ms) >= 1) class Composition {
 public:
  using Scalar = typename std::tuple_element_t<0, std::tuple<Ms...>>::Scalar;
  static_assert((std::same_as<typename Ms::Scalar, Scalar> && ...),
                "Composition: all members must have the same Scalar");
  static constexpr Index kNumMembers = sizeof...(Ms);
  // Whether every member has a VJP, and an energy: what noiseVjp and energy() require.
  static constexpr bool kDifferentiable = (DifferentiableScoreModel<Ms> && ...);
  static constexpr bool kEnergies = (EnergyScoreModel<Ms> && ...);

  struct Workspace {
    std::tuple<WorkspaceOf<Ms>...> members;
    Batch<Scalar> buffer;
    Eigen::VectorXd energy;  // a member's energies, for energy()
  };

  // Members are copied or moved in; weights as in the header comment.
  explicit Composition(const Eigen::VectorXd& weights, Ms... members) : members_(std::move(members)...) {
    constexpr const char* kWho = "Composition";
    const Index d0 = std::get<0>(members_).actionDim(), o0 = std::get<0>(members_).observationDim();
    std::vector<int> declared;
    std::vector<const Normalizer*> normalizers;
    std::vector<const TemporalBasis*> bases;
    std::size_t i = 0;
    std::apply(
        [&](const auto&... m) {
          ((detail::checkMemberDims(kWho, i++, m.actionDim(), m.observationDim(), d0, o0),
            declared.push_back(declaredTrainSteps(m)), normalizers.push_back(dse::declaredNormalizer(m)),
            bases.push_back(dse::declaredBasis(m))),
           ...);
        },
        members_);
    num_train_steps_ = detail::commonTrainSteps(kWho, declared);
    detail::commonDeclared(kWho, normalizers);
    detail::commonDeclared(kWho, bases);
    setWeights(weights);
  }

  [[nodiscard]] Index numMembers() const { return kNumMembers; }
  [[nodiscard]] Index actionDim() const { return std::get<0>(members_).actionDim(); }
  [[nodiscard]] Index observationDim() const { return std::get<0>(members_).observationDim(); }
  [[nodiscard]] int numTrainSteps() const { return num_train_steps_; }
  // The members' common normaliser, nullptr if none declares one. Looked up, not stored: members
  // are held by value, so a pointer would dangle in a copy.
  [[nodiscard]] const Normalizer* declaredNormalizer() const {
    return firstDeclared([](const auto& m) { return dse::declaredNormalizer(m); });
  }
  // Likewise the members' common temporal basis.
  [[nodiscard]] const TemporalBasis* declaredBasis() const {
    return firstDeclared([](const auto& m) { return dse::declaredBasis(m); });
  }
  [[nodiscard]] const Eigen::VectorXd& weights() const { return weights_; }
  [[nodiscard]] const std::tuple<Ms...>& members() const { return members_; }
  template <std::size_t I>
  [[nodiscard]] const auto& member() const {
    return std::get<I>(members_);
  }

  // Throws as in the header comment; the weights are unchanged on error.
  void setWeights(const Eigen::VectorXd& weights) {
    detail::checkSimplexWeights("Composition::setWeights", weights, kNumMembers);
    weights_ = weights;
  }

  // eps = sum_i w_i eps_i(a_t, t, obs); shapes per dse/diffusion/score_model_arguments.hpp.
  void predictNoise(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, BatchRef<Scalar> eps,
                    Workspace& ws) const {
    detail::checkNoiseCall("Composition::predictNoise", actionDim(), observationDim(), t, num_train_steps_, a_t, obs,
                           eps);
    detail::weightedSum<Scalar>(weights_, eps, ws.buffer, [&](Index i, BatchRef<Scalar> out) {
      visitMember(i, ws, [&](const auto& m, auto& mws) { dse::predictNoise(m, a_t, t, obs, out, mws); });
    });
  }

  // grad = sum_i w_i cotangent d eps_i / d a_t.
  void noiseVjp(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, ConstBatchRef<Scalar> cotangent,
                BatchRef<Scalar> grad, Workspace& ws) const requires kDifferentiable {
    detail::checkVjpCall("Composition::noiseVjp", actionDim(), observationDim(), t, num_train_steps_, a_t, obs,
                         cotangent, grad);
    detail::weightedSum<Scalar>(weights_, grad, ws.buffer, [&](Index i, BatchRef<Scalar> out) {
      visitMember(i, ws, [&](const auto& m, auto& mws) { dse::noiseVjp(m, a_t, t, obs, cotangent, out, mws); });
    });
  }

  // e = sum_i w_i E_i(a_t, t, obs): the energy of the product whose score the weighted noise is
  // (dse/diffusion/energy_score_model.hpp). Members of weight 0 add nothing and are not called.
  void energy(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, Eigen::Ref<Eigen::VectorXd> e,
              Workspace& ws) const requires kEnergies {
    detail::checkEnergyCall("Composition::energy", actionDim(), observationDim(), t, num_train_steps_, a_t, obs,
                            e.size());
    e.setZero();
    ws.energy.resize(a_t.rows());
    for (Index i = 0; i < kNumMembers; ++i) {
      if (weights_[i] == 0.0) continue;
      visitMember(i, ws, [&](const auto& m, auto& mws) { dse::energy(m, a_t, t, obs, ws.energy, mws); });
      e += weights_[i] * ws.energy;
    }
  }

  // eps = eps_i(a_t, t, obs) of member i, whatever its weight. InvalidArgument for i outside
  // [0, numMembers()).
  void predictMemberNoise(Index i, ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, BatchRef<Scalar> eps,
                          Workspace& ws) const {
    detail::checkMemberNoiseCall("Composition::predictMemberNoise", *this, i, a_t, t, obs, eps);
    visitMember(i, ws, [&](const auto& m, auto& mws) { dse::predictNoise(m, a_t, t, obs, eps, mws); });
  }

  // grad = cotangent d eps_i / d a_t of member i.
  void memberNoiseVjp(Index i, ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs,
                      ConstBatchRef<Scalar> cotangent, BatchRef<Scalar> grad,
                      Workspace& ws) const requires kDifferentiable {
    detail::checkMemberVjpCall("Composition::memberNoiseVjp", *this, i, a_t, t, obs, cotangent, grad);
    visitMember(i, ws, [&](const auto& m, auto& mws) { dse::noiseVjp(m, a_t, t, obs, cotangent, grad, mws); });
  }

  // predictMemberNoise that also records member i's linearization in lin.
  void predictMemberNoise(Index i, ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, BatchRef<Scalar> eps,
                          Workspace& ws, ErasedValue& lin) const {
    detail::checkMemberNoiseCall("Composition::predictMemberNoise", *this, i, a_t, t, obs, eps);
    visitMember(i, ws, [&](const auto& m, auto& mws) {
      using Member = std::remove_cvref_t<decltype(m)>;
      if constexpr (DifferentiableScoreModel<Member>)
        dse::predictNoise(m, a_t, t, obs, eps, mws, lin.template get<LinearizationOf<Member>>());
      else
        dse::predictNoise(m, a_t, t, obs, eps, mws);
    });
  }

  // memberNoiseVjp at the point where lin was recorded; InvalidArgument if member i linearizes and
  // lin holds no linearization of it.
  void memberNoiseVjp(Index i, const ErasedValue& lin, ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs,
                      ConstBatchRef<Scalar> cotangent, BatchRef<Scalar> grad,
                      Workspace& ws) const requires kDifferentiable {
    detail::checkMemberVjpCall("Composition::memberNoiseVjp", *this, i, a_t, t, obs, cotangent, grad);
    visitMember(i, ws, [&](const auto& m, auto& mws) {
      using Member = std::remove_cvref_t<decltype(m)>;
      if constexpr (LinearizingScoreModel<Member>) {
        const LinearizationOf<Member>* recorded = lin.template find<LinearizationOf<Member>>();
        if (!recorded)
          throw InvalidArgument(
              formatMessage("Composition::memberNoiseVjp: no linearization of member ", i, " was recorded"));
        dse::noiseVjp(m, *recorded, a_t, t, obs, cotangent, grad, mws);
      } else {
        dse::noiseVjp(m, a_t, t, obs, cotangent, grad, mws);
      }
    });
  }

 private:
  // Calls f(member i, its workspace) for the runtime index i.
  template <class F>
  void visitMember(Index i, Workspace& ws, F&& f) const {
    [&]<std::size_t... I>(std::index_sequence<I...>) {
      (void)((static_cast<Index>(I) == i ? (f(std::get<I>(members_), std::get<I>(ws.members)), true) : false) || ...);
    }
    (std::index_sequence_for<Ms...>{});
  }

  // The first non-null get(member), in member order.
  template <class Get>
  auto firstDeclared(Get get) const {
    return std::apply(
        [&](const auto&... m) {
          decltype(get(std::get<0>(members_))) found = nullptr;
          ((found = found ? found : get(m)), ...);
          return found;
        },
        members_);
  }

  std::tuple<Ms...> members_;
  Eigen::VectorXd weights_;
  int num_train_steps_ = 0;
};

}  // namespace dse
