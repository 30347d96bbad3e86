#pragma once
// DynamicComposition<S>: the weighted sum of a runtime list of AnyScoreModel<S> members
// (dse/diffusion/any_score_model.hpp), the composition that persisted policies, the Python package
// and the weight search use. Its contract (weights, members, what members must agree on,
// thread-safety) is Composition's (dse/diffusion/composition.hpp); it adds setAnyWeights, for the
// weight search's probes off the simplex.

#include <cstddef>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/diffusion/any_score_model.hpp"
#include "dse/diffusion/composition_common.hpp"
#include "dse/diffusion/linearizing_composition.hpp"
#include "dse/diffusion/score_model_arguments.hpp"
#include "dse/erased_value.hpp"
#include "dse/error.hpp"

namespace dse {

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
    detail::checkMemberNoiseCall("DynamicComposition::predictMemberNoise", *this, i, a_t, t, obs, eps);
    prepare(ws);
    members_[i].predictNoise(a_t, t, obs, eps, ws.members[i]);
  }

  // Throws InvalidArgument if member i is not differentiable.
  void memberNoiseVjp(Index i, ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs,
                      ConstBatchRef<Scalar> cotangent, BatchRef<Scalar> grad, Workspace& ws) const {
    detail::checkMemberVjpCall("DynamicComposition::memberNoiseVjp", *this, i, a_t, t, obs, cotangent, grad);
    prepare(ws);
    members_[i].noiseVjp(a_t, t, obs, cotangent, grad, ws.members[i]);
  }

  // predictMemberNoise that also records member i's linearization in lin.
  void predictMemberNoise(Index i, ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, BatchRef<Scalar> eps,
                          Workspace& ws, ErasedValue& lin) const {
    detail::checkMemberNoiseCall("DynamicComposition::predictMemberNoise", *this, i, a_t, t, obs, eps);
    prepare(ws);
    members_[i].predictNoise(a_t, t, obs, eps, ws.members[i], lin);
  }

  // memberNoiseVjp at the point where lin was recorded (AnyScoreModel::noiseVjp's errors).
  void memberNoiseVjp(Index i, const ErasedValue& lin, ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs,
                      ConstBatchRef<Scalar> cotangent, BatchRef<Scalar> grad, Workspace& ws) const {
    detail::checkMemberVjpCall("DynamicComposition::memberNoiseVjp", *this, i, a_t, t, obs, cotangent, grad);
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
