#pragma once
// What every dse denoiser shares: its architecture, its one flat parameter vector with the views
// of its linear layers in it (dse/models/layers/linear_layout.hpp), the checks of the TrainableModel calls
// and the cast to another scalar type.
//
// A denoiser Model<Scalar> derives from DenoiserBase<Model, Architecture, Scalar> and declares
// kName, its name in messages; Architecture has kTag (the policy file's tag), actionDim(),
// observation_dim and numParameters(). The derived class lays its layers out in its constructor
// over the zero vector this one allocates.

#include <algorithm>
#include <atomic>
#include <cmath>
#include <span>
#include <string_view>
#include <type_traits>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/diffusion/score_model_arguments.hpp"
#include "dse/error.hpp"
#include "dse/finite_scan.hpp"
#include "dse/models/layers/linear_layout.hpp"
#include "dse/row_chunks.hpp"
#include "dse/training/parameter_passes.hpp"

namespace dse {

template <template <class> class Model, class ArchitectureT, class ScalarT>
class DenoiserBase {
  static_assert(std::is_floating_point_v<ScalarT>, "a dse denoiser's Scalar must be float or double");

 public:
  using Scalar = ScalarT;
  using Architecture = ArchitectureT;

  // The architecture tag of the policy file (dse/persistence/policy_file.hpp).
  static constexpr std::string_view kArchitectureTag = Architecture::kTag;

  [[nodiscard]] const Architecture& architecture() const { return architecture_; }
  [[nodiscard]] Index actionDim() const { return architecture_.actionDim(); }
  [[nodiscard]] Index observationDim() const { return architecture_.observation_dim; }
  [[nodiscard]] Index numParameters() const { return params_.size(); }
  [[nodiscard]] const Vector<Scalar>& parameters() const { return params_; }

  // Throws DimensionMismatch unless p has numParameters() entries, InvalidArgument if one is not
  // finite (the model is then unchanged).
  void setParameters(const Eigen::Ref<const Vector<Scalar>>& p) {
    if (p.size() != params_.size())
      throw DimensionMismatch(
          formatMessage(kName(), "::setParameters: got ", p.size(), " parameters, expected ", params_.size()));
    // Checked, then copied, in segments on currentThreadPool(): a trainer calls this at every step,
    // with a megabyte of parameters.
    std::atomic<Index> first_bad = p.size();
    forEachParameterSegment(p.size(), [&](Index begin, Index length) {
      if (const auto bad = firstNonFinite(p.segment(begin, length))) {
        Index seen = first_bad.load();
        while (begin + bad->row < seen && !first_bad.compare_exchange_weak(seen, begin + bad->row)) {
        }
      }
    });
    if (const Index bad = first_bad.load(); bad < p.size())
      throw InvalidArgument(
          formatMessage(kName(), "::setParameters: parameter ", bad, " = ", p[bad], " is not finite"));
    forEachParameterSegment(
        p.size(), [&](Index begin, Index length) { params_.segment(begin, length) = p.segment(begin, length); });
    refreshDerivedForms();
  }

  // For a trainer that updates the parameters where they are (dse::DdpmTrainer): update(params)
  // receives this model's own vector, P entries, changes it (on currentThreadPool() if it likes)
  // and must leave every entry finite, which it checks itself; the derived forms are refreshed
  // afterwards. setParameters' finite check and copy, a pass each over a megabyte, are what a
  // training step saves.
  template <class Update>
  void updateParametersInPlace(Update&& update) {
    update(Eigen::Ref<Vector<Scalar>>(params_));
    refreshDerivedForms();
  }

  // The same network in another scalar type (parameters rounded once). InvalidArgument if a
  // parameter does not fit the new type.
  template <class NewScalar>
  [[nodiscard]] Model<NewScalar> cast() const {
    Model<NewScalar> out(architecture_);
    out.setParameters(params_.template cast<NewScalar>());
    return out;
  }

 protected:
  // Every parameter zero. InvalidArgument for an invalid architecture.
  explicit DenoiserBase(const Architecture& architecture)
      : architecture_(architecture), params_(Vector<Scalar>::Zero(architecture.numParameters())) {}

  // A model that keeps a derived form of its weights (MlpDenoiser's packed copies) refreshes it.
  void refreshDerivedForms() {
    auto& model = static_cast<Model<Scalar>&>(*this);
    if constexpr (requires { model.parametersChanged(); }) model.parametersChanged();
  }

  [[nodiscard]] WeightMap<Scalar> weight(const LinearLayer& l) const { return weightOf(params_.data(), l); }
  [[nodiscard]] BiasMap<Scalar> bias(const LinearLayer& l) const { return biasOf(params_.data(), l); }
  // The same layer's entries in a gradient of the parameters' layout.
  static MutableWeightMap<Scalar> gradWeight(Scalar* grad, const LinearLayer& l) { return weightOf(grad, l); }
  static MutableBiasMap<Scalar> gradBias(Scalar* grad, const LinearLayer& l) { return biasOf(grad, l); }

  // Workspace buffers grow to the largest batch seen and are reused afterwards.
  static void grow(Batch<Scalar>& m, Index rows, Index cols) { growBatch(m, rows, cols); }
  static void grow(Vector<Scalar>& v, Index size) { growVector(v, size); }

  // trainingForward's arguments: a_t, eps B x actionDim, obs as in predictNoise, t B steps >= 0.
  // `who` names the call in messages.
  void checkTrainingForward(const char* who, const ConstBatchRef<Scalar>& a_t, std::span<const int> t,
                            const ConstBatchRef<Scalar>& obs, const BatchRef<Scalar>& eps) const {
    const Index rows = a_t.rows();
    detail::checkBatch(who, "a_t", rows, a_t.cols(), rows, actionDim());
    detail::checkObservations(who, rows, observationDim(), obs.rows(), obs.cols());
    detail::checkBatch(who, "eps", eps.rows(), eps.cols(), rows, actionDim());
    if (static_cast<Index>(t.size()) != rows)
      throw DimensionMismatch(formatMessage(who, ": ", t.size(), " steps for ", rows, " rows"));
    for (std::size_t i = 0; i < t.size(); ++i)
      if (t[i] < 0) throw InvalidArgument(formatMessage(who, ": t[", i, "] = ", t[i], " < 0"));
  }

  // trainingBackward's arguments for a workspace whose last trainingForward had ws.training_rows
  // rows (-1 if none); returns them.
  template <class Workspace>
  Index checkTrainingBackward(const char* who, const ConstBatchRef<Scalar>& d_eps,
                              const Eigen::Ref<Vector<Scalar>>& grad, const Workspace& ws) const {
    const Index training_rows = ws.training_rows, grad_size = grad.size();
    if (training_rows < 0) throw InvalidArgument(formatMessage(who, ": the workspace holds no trainingForward"));
    detail::checkBatch(who, "d_eps", d_eps.rows(), d_eps.cols(), training_rows, actionDim());
    if (grad_size != numParameters())
      throw DimensionMismatch(formatMessage(who, ": grad has ", grad_size, " entries, expected ", numParameters()));
    return training_rows;
  }

  // The chunked evaluation of predictNoise and noiseVjp: for B = a_t.rows() > 0 samples, sizes ws
  // and evaluates the condition common to all rows once, then on currentThreadPool(), for each of
  // ceil(B / m) near-equal chunks of samples (dse/row_chunks.hpp), runs the forward pass of its
  // samples s0 .. s0+n and body(s0, n). The model (a friend) provides
  //   prepare(ws, samples, condition_rows, gradients)   sharedCondition(t, obs, samples, ws)
  //   samplesPerChunk() = m                             forwardChunk(a_t, s0, n, gradients, ws)
  // Bounds depend only on B: results are bit-identical for any number of threads.
  template <class Workspace, class Body>
  void forEachForwardChunk(const ConstBatchRef<Scalar>& a_t, int t, const ConstBatchRef<Scalar>& obs, bool gradients,
                           Workspace& ws, Body&& body) const {
    const auto& model = static_cast<const Model<Scalar>&>(*this);
    const Index samples = a_t.rows();
    if (samples == 0) return;
    model.prepare(ws, samples, 1, gradients);
    model.sharedCondition(t, obs, samples, ws);
    forEachRowChunk(RowChunks::of(samples, model.samplesPerChunk()), [&](Index, Index s0, Index n, int) {
      model.forwardChunk(a_t, s0, n, gradients, ws);
      body(s0, n);
    });
  }

  Architecture architecture_;
  Vector<Scalar> params_;

 private:
  static constexpr std::string_view kName() { return Model<Scalar>::kName; }
};

}  // namespace dse
