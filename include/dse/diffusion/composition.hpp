#pragma once
// Compositions of score models: the weighted sum of their noise predictions, itself a ScoreModel
// (paper §4, "Diffusion Score Equilibrium"):
//   eps_comp(a_t, t, obs) = sum_i w_i eps_i(a_t, t, obs),   w on the simplex.
// The weights are finite, >= 0 and sum to 1 within 1e-12 (InvalidArgument naming the weights
// otherwise). Members of weight 0 are not evaluated, and w = e_i reproduces member i bit for bit.
// A composition is a DifferentiableScoreModel when its members are: VJP = sum_i w_i VJP_i.
//
//   Composition<M1, M2, ...>   a compile-time pack of heterogeneous member types, held by value
//   DynamicComposition<S>      a runtime list of AnyScoreModel<S> (dse/diffusion/any_score_model.hpp)
//
// All members must agree on actionDim() and observationDim() (DimensionMismatch), and on
// numTrainSteps() where they declare it (InvalidArgument); the composition declares the common T.
// Members that declare a normaliser (dse/diffusion/score_model_arguments.hpp) must declare the
// same one (InvalidArgument naming both), and so must members that declare a temporal basis; the
// composition declares both in turn.
// The weight search reads each member separately through predictMemberNoise / memberNoiseVjp,
// which take the composition's Workspace (the ComposedScoreModel concept below). Its probes leave
// the simplex (f(w) is defined for any real weights): DynamicComposition::setAnyWeights takes
// finite weights without the simplex check. With an ErasedValue per call, predictMemberNoise also
// records member i's linearization (dse/diffusion/linearizing_score_model.hpp) and memberNoiseVjp
// reuses it, so that a reverse pass does not run the members' forward passes again (the
// LinearizingComposition concept).
//
// Thread-safety: const calls are safe from several threads with distinct Workspaces; setWeights
// must not run concurrently with any call.

#include <cmath>
#include <cstddef>
#include <string>
#include <tuple>
#include <type_traits>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/diffusion/any_score_model.hpp"
#include "dse/diffusion/energy_score_model.hpp"
#include "dse/diffusion/linearizing_score_model.hpp"
#include "dse/diffusion/score_model.hpp"
#include "dse/diffusion/score_model_arguments.hpp"
#include "dse/erased_value.hpp"
#include "dse/error.hpp"
#include "dse/weights.hpp"

namespace dse {

namespace detail {

inline std::string describeWeights(const Eigen::VectorXd& w) {
  std::string out = "(";
  for (Index i = 0; i < w.size(); ++i) out += formatMessage(i == 0 ? "" : ", ", w[i]);
  return out + ")";
}

// Throws unless w has n entries (DimensionMismatch), each finite and >= 0, summing to 1 within 1e-12
// (InvalidArgument).
inline void checkSimplexWeights(const char* who, const Eigen::VectorXd& w, Index n) {
  if (w.size() != n)
    throw DimensionMismatch(
        formatMessage(who, ": ", w.size(), " weights ", describeWeights(w), " for ", n, " members"));
  const double sum = checkNonNegativeWeights(formatMessage(who, ": weights ", describeWeights(w)), "weight", w);
  if (!(std::abs(sum - 1.0) <= 1e-12))
    throw InvalidArgument(
        formatMessage(who, ": weights ", describeWeights(w), " sum to ", sum, ", not 1 (tolerance 1e-12)"));
}

// The common T of members that declare one (0 if none does); InvalidArgument if two disagree.
inline int commonTrainSteps(const char* who, const std::vector<int>& declared) {
  int common = 0;
  for (std::size_t i = 0; i < declared.size(); ++i) {
    if (declared[i] == 0) continue;
    if (common != 0 && declared[i] != common)
      throw InvalidArgument(formatMessage(who, ": member ", i, " was trained with T = ", declared[i],
                                          " steps, an earlier member with T = ", common));
    common = declared[i];
  }
  return common;
}

inline void checkMemberDims(const char* who, std::size_t i, Index action_dim, Index observation_dim, Index action_dim0,
                            Index observation_dim0) {
  if (action_dim != action_dim0 || observation_dim != observation_dim0)
    throw DimensionMismatch(formatMessage(who, ": member ", i, " has actionDim ", action_dim, ", observationDim ",
                                          observation_dim, "; member 0 has ", action_dim0, ", ", observation_dim0));
}

// out = sum_{i: w_i != 0} w_i f_i, where eval(i, dst) writes f_i into dst; buffer is scratch.
template <class Scalar, class Eval>
void weightedSum(const Eigen::VectorXd& w, BatchRef<Scalar> out, Batch<Scalar>& buffer, Eval&& eval) {
  if ((w.array() == 0.0).all()) {
    out.setZero();
    return;
  }
  bool first = true;
  for (Index i = 0; i < w.size(); ++i) {
    if (w[i] == 0.0) continue;
    if (first) {
      eval(i, out);
      if (w[i] != 1.0) out *= Scalar(w[i]);
      first = false;
    } else {
      buffer.resize(out.rows(), out.cols());
      eval(i, BatchRef<Scalar>(buffer));
      out += Scalar(w[i]) * buffer;
    }
  }
}

inline void checkMemberIndex(const char* who, Index i, Index n) {
  if (i < 0 || i >= n) throw InvalidArgument(formatMessage(who, ": member ", i, " is outside [0, ", n, ")"));
}

// Throws DimensionMismatch unless w has n entries, InvalidArgument unless each is finite.
inline void checkFiniteWeights(const char* who, const Eigen::VectorXd& w, Index n) {
  if (w.size() != n)
    throw DimensionMismatch(
        formatMessage(who, ": ", w.size(), " weights ", describeWeights(w), " for ", n, " members"));
  if (!w.allFinite()) throw InvalidArgument(formatMessage(who, ": weights ", describeWeights(w), " are not finite"));
}

}  // namespace detail

// A composition whose members can be evaluated one by one, with the composition's workspace.
template <class M>
concept ComposedScoreModel = ScoreModel<M> &&
    requires(const M& m, Index i, ConstBatchRef<typename M::Scalar> a_t, int t, ConstBatchRef<typename M::Scalar> obs,
             BatchRef<typename M::Scalar> eps, WorkspaceOf<M>& ws) {
  { m.numMembers() } -> std::convertible_to<Index>;
  { m.weights() } -> std::convertible_to<const Eigen::VectorXd&>;
  m.predictMemberNoise(i, a_t, t, obs, eps, ws);
};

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

template <ScoreModel... Ms>
requires(sizeof...(Ms) >= 1) class Composition {
 public:
  using Scalar = typename std::tuple_element_t<0, std::tuple<Ms...>>::Scalar;
  static_assert((std::same_as<typename Ms::Scalar, Scalar> && ...),
                "Composition: all members must have the same Scalar");
  static constexpr Index kNumMembers = sizeof...(Ms);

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
                BatchRef<Scalar> grad, Workspace& ws) const requires(DifferentiableScoreModel<Ms>&&...) {
    detail::checkVjpCall("Composition::noiseVjp", actionDim(), observationDim(), t, num_train_steps_, a_t, obs,
                         cotangent, grad);
    detail::weightedSum<Scalar>(weights_, grad, ws.buffer, [&](Index i, BatchRef<Scalar> out) {
      visitMember(i, ws, [&](const auto& m, auto& mws) { dse::noiseVjp(m, a_t, t, obs, cotangent, out, mws); });
    });
  }

  // e = sum_i w_i E_i(a_t, t, obs): the energy of the product whose score the weighted noise is
  // (dse/diffusion/energy_score_model.hpp). Members of weight 0 add nothing and are not called.
  void energy(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, Eigen::Ref<Eigen::VectorXd> e,
              Workspace& ws) const requires(EnergyScoreModel<Ms>&&...) {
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
    detail::checkMemberIndex("Composition::predictMemberNoise", i, kNumMembers);
    detail::checkNoiseCall("Composition::predictMemberNoise", actionDim(), observationDim(), t, num_train_steps_, a_t,
                           obs, eps);
    visitMember(i, ws, [&](const auto& m, auto& mws) { dse::predictNoise(m, a_t, t, obs, eps, mws); });
  }

  // grad = cotangent d eps_i / d a_t of member i.
  void memberNoiseVjp(Index i, ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs,
                      ConstBatchRef<Scalar> cotangent, BatchRef<Scalar> grad, Workspace& ws) const
      requires(DifferentiableScoreModel<Ms>&&...) {
    detail::checkMemberIndex("Composition::memberNoiseVjp", i, kNumMembers);
    detail::checkVjpCall("Composition::memberNoiseVjp", actionDim(), observationDim(), t, num_train_steps_, a_t, obs,
                         cotangent, grad);
    visitMember(i, ws, [&](const auto& m, auto& mws) { dse::noiseVjp(m, a_t, t, obs, cotangent, grad, mws); });
  }

  // predictMemberNoise that also records member i's linearization in lin.
  void predictMemberNoise(Index i, ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, BatchRef<Scalar> eps,
                          Workspace& ws, ErasedValue& lin) const {
    detail::checkMemberIndex("Composition::predictMemberNoise", i, kNumMembers);
    detail::checkNoiseCall("Composition::predictMemberNoise", actionDim(), observationDim(), t, num_train_steps_, a_t,
                           obs, eps);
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
                      ConstBatchRef<Scalar> cotangent, BatchRef<Scalar> grad, Workspace& ws) const
      requires(DifferentiableScoreModel<Ms>&&...) {
    detail::checkMemberIndex("Composition::memberNoiseVjp", i, kNumMembers);
    detail::checkVjpCall("Composition::memberNoiseVjp", actionDim(), observationDim(), t, num_train_steps_, a_t, obs,
                         cotangent, grad);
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

template <class Scalar_>
class DynamicComposition {
 public:
  using Scalar = Scalar_;
  using Member = AnyScoreModel<Scalar>;

  struct Workspace {
    std::vector<typename Member::Workspace> members;  // one per member, sized on first use
    Batch<Scalar> buffer;
  };

  // At least one member (InvalidArgument); weights as in the header comment.
  DynamicComposition(std::vector<Member> members, const Eigen::VectorXd& weights) : members_(std::move(members)) {
    constexpr const char* kWho = "DynamicComposition";
    if (members_.empty()) throw InvalidArgument(formatMessage(kWho, ": no members"));
    std::vector<int> declared;
    std::vector<const Normalizer*> normalizers;
    std::vector<const TemporalBasis*> bases;
    for (std::size_t i = 0; i < members_.size(); ++i) {
      detail::checkMemberDims(kWho, i, members_[i].actionDim(), members_[i].observationDim(), members_[0].actionDim(),
                              members_[0].observationDim());
      declared.push_back(members_[i].numTrainSteps());
      normalizers.push_back(members_[i].declaredNormalizer());
      bases.push_back(members_[i].declaredBasis());
      differentiable_ = differentiable_ && members_[i].isDifferentiable();
    }
    num_train_steps_ = detail::commonTrainSteps(kWho, declared);
    normalizer_ = detail::commonDeclared(kWho, normalizers);
    basis_ = detail::commonDeclared(kWho, bases);
    setWeights(weights);
  }

  [[nodiscard]] Index numMembers() const { return static_cast<Index>(members_.size()); }
  [[nodiscard]] Index actionDim() const { return members_[0].actionDim(); }
  [[nodiscard]] Index observationDim() const { return members_[0].observationDim(); }
  [[nodiscard]] int numTrainSteps() const { return num_train_steps_; }
  // The members' common normaliser, nullptr if none declares one.
  [[nodiscard]] const Normalizer* declaredNormalizer() const { return normalizer_; }
  // The members' common temporal basis, nullptr if none declares one.
  [[nodiscard]] const TemporalBasis* declaredBasis() const { return basis_; }
  // Whether every member is differentiable (noiseVjp throws InvalidArgument otherwise).
  [[nodiscard]] bool isDifferentiable() const { return differentiable_; }
  [[nodiscard]] const Eigen::VectorXd& weights() const { return weights_; }
  [[nodiscard]] const std::vector<Member>& members() const { return members_; }
  [[nodiscard]] const Member& member(Index i) const {
    detail::checkMemberIndex("DynamicComposition::member", i, numMembers());
    return members_[static_cast<std::size_t>(i)];
  }

  // Throws as in the header comment; the weights are unchanged on error.
  void setWeights(const Eigen::VectorXd& weights) {
    detail::checkSimplexWeights("DynamicComposition::setWeights", weights, numMembers());
    weights_ = weights;
  }
  // Any finite weights, on the simplex or not (DimensionMismatch / InvalidArgument otherwise): the
  // weight search's objective is defined, and probed, off the simplex too.
  void setAnyWeights(const Eigen::VectorXd& weights) {
    detail::checkFiniteWeights("DynamicComposition::setAnyWeights", weights, numMembers());
    weights_ = weights;
  }

  void predictNoise(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, BatchRef<Scalar> eps,
                    Workspace& ws) const {
    detail::checkNoiseCall("DynamicComposition::predictNoise", actionDim(), observationDim(), t, num_train_steps_, a_t,
                           obs, eps);
    prepare(ws);
    detail::weightedSum<Scalar>(weights_, eps, ws.buffer, [&](Index i, BatchRef<Scalar> out) {
      members_[i].predictNoise(a_t, t, obs, out, ws.members[i]);
    });
  }

  // Throws InvalidArgument unless isDifferentiable().
  void noiseVjp(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, ConstBatchRef<Scalar> cotangent,
                BatchRef<Scalar> grad, Workspace& ws) const {
    requireDifferentiable("DynamicComposition::noiseVjp");
    detail::checkVjpCall("DynamicComposition::noiseVjp", actionDim(), observationDim(), t, num_train_steps_, a_t, obs,
                         cotangent, grad);
    prepare(ws);
    detail::weightedSum<Scalar>(weights_, grad, ws.buffer, [&](Index i, BatchRef<Scalar> out) {
      members_[i].noiseVjp(a_t, t, obs, cotangent, out, ws.members[i]);
    });
  }

  void predictMemberNoise(Index i, ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, BatchRef<Scalar> eps,
                          Workspace& ws) const {
    detail::checkMemberIndex("DynamicComposition::predictMemberNoise", i, numMembers());
    detail::checkNoiseCall("DynamicComposition::predictMemberNoise", actionDim(), observationDim(), t, num_train_steps_,
                           a_t, obs, eps);
    prepare(ws);
    members_[i].predictNoise(a_t, t, obs, eps, ws.members[i]);
  }

  // Throws InvalidArgument if member i is not differentiable.
  void memberNoiseVjp(Index i, ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs,
                      ConstBatchRef<Scalar> cotangent, BatchRef<Scalar> grad, Workspace& ws) const {
    detail::checkMemberIndex("DynamicComposition::memberNoiseVjp", i, numMembers());
    detail::checkVjpCall("DynamicComposition::memberNoiseVjp", actionDim(), observationDim(), t, num_train_steps_, a_t,
                         obs, cotangent, grad);
    prepare(ws);
    members_[i].noiseVjp(a_t, t, obs, cotangent, grad, ws.members[i]);
  }

  // predictMemberNoise that also records member i's linearization in lin.
  void predictMemberNoise(Index i, ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, BatchRef<Scalar> eps,
                          Workspace& ws, ErasedValue& lin) const {
    detail::checkMemberIndex("DynamicComposition::predictMemberNoise", i, numMembers());
    detail::checkNoiseCall("DynamicComposition::predictMemberNoise", actionDim(), observationDim(), t, num_train_steps_,
                           a_t, obs, eps);
    prepare(ws);
    members_[i].predictNoise(a_t, t, obs, eps, ws.members[i], lin);
  }

  // memberNoiseVjp at the point where lin was recorded (AnyScoreModel::noiseVjp's errors).
  void memberNoiseVjp(Index i, const ErasedValue& lin, ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs,
                      ConstBatchRef<Scalar> cotangent, BatchRef<Scalar> grad, Workspace& ws) const {
    detail::checkMemberIndex("DynamicComposition::memberNoiseVjp", i, numMembers());
    detail::checkVjpCall("DynamicComposition::memberNoiseVjp", actionDim(), observationDim(), t, num_train_steps_, a_t,
                         obs, cotangent, grad);
    prepare(ws);
    members_[i].noiseVjp(lin, a_t, t, obs, cotangent, grad, ws.members[i]);
  }

 private:
  void prepare(Workspace& ws) const {
    if (ws.members.size() != members_.size()) ws.members.resize(members_.size());
  }
  void requireDifferentiable(const char* who) const {
    if (differentiable_) return;
    for (std::size_t i = 0; i < members_.size(); ++i)
      if (!members_[i].isDifferentiable())
        throw InvalidArgument(formatMessage(who, ": member ", i, " has no noiseVjp"));
  }

  std::vector<Member> members_;
  Eigen::VectorXd weights_;
  int num_train_steps_ = 0;
  const Normalizer* normalizer_ = nullptr;  // owned by a member (shared, immutable)
  const TemporalBasis* basis_ = nullptr;    // likewise
  bool differentiable_ = true;
};

static_assert(LinearizingComposition<DynamicComposition<double>>);

}  // namespace dse
