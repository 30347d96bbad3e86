#pragma once
// AnyScoreModel<Scalar>: a ScoreModel of any concrete type behind one runtime type, so that
// policies of different architectures can live in one std::vector (DynamicComposition).
//
// It shares ownership of an immutable model: copies are cheap and refer to the same model. Its
// Workspace erases the wrapped model's workspace; a default-constructed Workspace creates the
// model's own on first use and reuses it afterwards (one allocation). A Workspace used with a
// model whose workspace type differs re-creates it.
//
// AnyScoreModel always satisfies DifferentiableScoreModel; noiseVjp throws InvalidArgument when
// the wrapped model has none (isDifferentiable() tells beforehand). numTrainSteps() forwards the
// wrapped model's declaration (0 if it declares none), declaredNormalizer() and declaredBasis() the
// wrapped model's normaliser and temporal basis (nullptr if it declares none).
//
// It is also always a LinearizingScoreModel (dse/diffusion/linearizing_score_model.hpp): the
// Linearization erases the wrapped model's, and for a model that records none the VJP from it
// runs the forward pass again. noiseVjp from a Linearization that holds none of the wrapped
// model's throws InvalidArgument.
//
// Thread-safety: const calls are safe from several threads with distinct Workspaces.

#include <memory>
#include <type_traits>
#include <typeinfo>
#include <utility>

#include "dse/batch.hpp"
#include "dse/diffusion/linearizing_score_model.hpp"
#include "dse/diffusion/score_model.hpp"
#include "dse/diffusion/score_model_arguments.hpp"
#include "dse/erased_value.hpp"
#include "dse/error.hpp"

namespace dse {

template <class Scalar_>
class AnyScoreModel {
 public:
  using Scalar = Scalar_;

  // The wrapped model's workspace and linearization, each created on first use.
  using Workspace = ErasedValue;
  using Linearization = ErasedValue;

  // Wraps a copy (or the moved value) of `model`.
  template <class M>
  requires(!std::same_as<std::remove_cvref_t<M>, AnyScoreModel> && ScoreModel<std::remove_cvref_t<M>> &&
           std::same_as<typename std::remove_cvref_t<M>::Scalar, Scalar>)
      AnyScoreModel(M&& model)  // NOLINT(google-explicit-constructor): a model is an AnyScoreModel
      : AnyScoreModel(std::make_shared<const std::remove_cvref_t<M>>(std::forward<M>(model))) {}

  // Shares `model`. Throws InvalidArgument if it is null.
  template <ScoreModel M>
  requires std::same_as<typename M::Scalar, Scalar> AnyScoreModel(
      std::shared_ptr<const M> model)  // NOLINT(google-explicit-constructor)
      : self_(model ? std::make_shared<const Model<M>>(std::move(model)) : nullptr) {
    if (!self_) throw InvalidArgument("AnyScoreModel: the model pointer is null");
  }

  template <ScoreModel M>
  requires std::same_as<typename M::Scalar, Scalar> AnyScoreModel(
      std::shared_ptr<M> model)  // NOLINT(google-explicit-constructor)
      : AnyScoreModel(std::shared_ptr<const M>(std::move(model))) {}

  [[nodiscard]] Index actionDim() const { return self_->actionDim(); }
  [[nodiscard]] Index observationDim() const { return self_->observationDim(); }
  [[nodiscard]] int numTrainSteps() const { return self_->numTrainSteps(); }
  [[nodiscard]] bool isDifferentiable() const { return self_->isDifferentiable(); }
  [[nodiscard]] const Normalizer* declaredNormalizer() const { return self_->declaredNormalizer(); }
  [[nodiscard]] const TemporalBasis* declaredBasis() const { return self_->declaredBasis(); }

  // The wrapped model if it is an M, else nullptr (like std::function::target).
  template <class M>
  [[nodiscard]] const M* target() const {
    const auto* model = dynamic_cast<const Model<M>*>(self_.get());
    return model ? model->model.get() : nullptr;
  }

  void predictNoise(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, BatchRef<Scalar> eps,
                    Workspace& ws) const {
    self_->predictNoise(a_t, t, obs, eps, ws);
  }

  // Throws InvalidArgument if the wrapped model is not a DifferentiableScoreModel.
  void noiseVjp(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, ConstBatchRef<Scalar> cotangent,
                BatchRef<Scalar> grad, Workspace& ws) const {
    self_->noiseVjp(a_t, t, obs, cotangent, grad, ws);
  }

  // predictNoise that also records the wrapped model's linearization in lin.
  void predictNoise(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, BatchRef<Scalar> eps, Workspace& ws,
                    Linearization& lin) const {
    self_->predictNoise(a_t, t, obs, eps, ws, lin);
  }

  // noiseVjp at the point where lin was recorded. Throws InvalidArgument if the wrapped model is
  // not differentiable, or linearizes and lin holds no linearization of its type.
  void noiseVjp(const Linearization& lin, ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs,
                ConstBatchRef<Scalar> cotangent, BatchRef<Scalar> grad, Workspace& ws) const {
    self_->noiseVjp(lin, a_t, t, obs, cotangent, grad, ws);
  }

 private:
  struct Concept {
    virtual ~Concept() = default;
    virtual Index actionDim() const = 0;
    virtual Index observationDim() const = 0;
    virtual int numTrainSteps() const = 0;
    virtual bool isDifferentiable() const = 0;
    virtual const Normalizer* declaredNormalizer() const = 0;
    virtual const TemporalBasis* declaredBasis() const = 0;
    virtual void predictNoise(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, BatchRef<Scalar> eps,
                              Workspace& ws) const = 0;
    virtual void noiseVjp(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, ConstBatchRef<Scalar> cotangent,
                          BatchRef<Scalar> grad, Workspace& ws) const = 0;
    virtual void predictNoise(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, BatchRef<Scalar> eps,
                              Workspace& ws, Linearization& lin) const = 0;
    virtual void noiseVjp(const Linearization& lin, ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs,
                          ConstBatchRef<Scalar> cotangent, BatchRef<Scalar> grad, Workspace& ws) const = 0;
  };

  template <class M>
  struct Model final : Concept {
    explicit Model(std::shared_ptr<const M> m) : model(std::move(m)) {}
    Index actionDim() const override { return model->actionDim(); }
    Index observationDim() const override { return model->observationDim(); }
    int numTrainSteps() const override { return declaredTrainSteps(*model); }
    bool isDifferentiable() const override { return DifferentiableScoreModel<M>; }
    const Normalizer* declaredNormalizer() const override { return dse::declaredNormalizer(*model); }
    const TemporalBasis* declaredBasis() const override { return dse::declaredBasis(*model); }
    void predictNoise(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, BatchRef<Scalar> eps,
                      Workspace& ws) const override {
      dse::predictNoise(*model, a_t, t, obs, eps, ws.template get<WorkspaceOf<M>>());
    }
    void noiseVjp(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, ConstBatchRef<Scalar> cotangent,
                  BatchRef<Scalar> grad, Workspace& ws) const override {
      if constexpr (DifferentiableScoreModel<M>)
        dse::noiseVjp(*model, a_t, t, obs, cotangent, grad, ws.template get<WorkspaceOf<M>>());
      else
        throw InvalidArgument(
            formatMessage("AnyScoreModel::noiseVjp: the wrapped model (", typeid(M).name(), ") has no noiseVjp"));
    }
    void predictNoise(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, BatchRef<Scalar> eps, Workspace& ws,
                      Linearization& lin) const override {
      if constexpr (LinearizingScoreModel<M>)
        dse::predictNoise(*model, a_t, t, obs, eps, ws.template get<WorkspaceOf<M>>(),
                          lin.template get<LinearizationOf<M>>());
      else
        (void)lin, dse::predictNoise(*model, a_t, t, obs, eps, ws.template get<WorkspaceOf<M>>());
    }
    void noiseVjp(const Linearization& lin, ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs,
                  ConstBatchRef<Scalar> cotangent, BatchRef<Scalar> grad, Workspace& ws) const override {
      if constexpr (LinearizingScoreModel<M>) {
        const LinearizationOf<M>* recorded = lin.template find<LinearizationOf<M>>();
        if (!recorded)
          throw InvalidArgument(formatMessage("AnyScoreModel::noiseVjp: no linearization of the wrapped model (",
                                              typeid(M).name(), ") was recorded"));
        dse::noiseVjp(*model, *recorded, a_t, t, obs, cotangent, grad, ws.template get<WorkspaceOf<M>>());
      } else {
        (void)lin, noiseVjp(a_t, t, obs, cotangent, grad, ws);
      }
    }
    std::shared_ptr<const M> model;
  };

  std::shared_ptr<const Concept> self_;
};

static_assert(LinearizingScoreModel<AnyScoreModel<double>>);

}  // namespace dse
