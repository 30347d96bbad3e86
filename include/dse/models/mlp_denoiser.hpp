#pragma once
// MlpDenoiser: the reference noise-prediction network (the benchmarks' "denoiser" workload).
//
//   x       = [a_t, emb(t), o]                  sizes actionDim, time_embedding, observationDim
//   h_1     = SiLU(W_0 x + b_0)                 W_0: width x (actionDim + time_embedding + obsDim)
//   h_{l+1} = SiLU(W_l h_l + b_l)               W_l: width x width,  l = 1 .. depth-1
//   eps     = W_depth h_depth + b_depth         W_depth: actionDim x width
//
// with emb(t) the sinusoidal embedding of dse/models/layers/time_embedding.hpp and SiLU that of
// dse/models/layers/silu.hpp (held at its floor for large negative inputs).
//
// Parameters live in ONE contiguous vector (dse/models/layers/linear_layout.hpp): the linear layers
// l = 0 .. depth in order, each W_l (out x in, row-major as PyTorch's nn.Linear.weight) then b_l.
//
// A batch is evaluated as dense matrix products, one sample per row (dse/batch.hpp). The first
// layer is split by input block, (B x actionDim)(actionDim x width) + (B x obsDim)(obsDim x width),
// and in predictNoise / noiseVjp the embedding term, common to all rows, is folded into the bias
// once per call. Rows are split into ceil(B / kRowsPerChunk) near-equal chunks (dse/row_chunks.hpp)
// run on dse::currentThreadPool(): results are bit-identical for any number of threads.
//
// Every product with a weight matrix runs on weights packed once per parameter change
// (dse/models/layers/packed_weights.hpp), forward and transposed for the reverse passes, so that the
// thousand model calls of a sampling run do not repack them each time; the weight gradients
// dz^T x of training pack the layer's input x, once per chunk. The two packed copies make a model
// take three times its parameters' memory (3.2 MB for the reference MLP in float).
//
// A float model can train with bfloat16 products (setBfloat16TrainingProducts): trainingForward
// and the reverse pass of trainingBackward then take their products with the weights and
// activations rounded to bfloat16 and the sums in float (packed_weights.hpp), from a third packed
// copy; the weight gradients dz^T x, the parameters, the optimiser and every other call stay in
// float. The gradient is then that of the float network evaluated with those products: mixed
// precision as in PyTorch's autocast, not the exact gradient of either function.
//
// Models dse::ScoreModel, dse::DifferentiableScoreModel, dse::LinearizingScoreModel (its
// Linearization keeps the SiLU slopes of every hidden layer, depth x width scalars per row) and
// dse::TrainableModel. The model is
// immutable during evaluation; every method taking a Workspace is const and may be called from
// several threads at once with distinct workspaces. A workspace grows to the largest batch seen and
// is reused afterwards: dse allocates nothing per call.

#include <algorithm>
#include <array>
#include <cstdint>
#include <ostream>
#include <span>
#include <string_view>
#include <type_traits>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/diffusion/linearizing_score_model.hpp"
#include "dse/diffusion/score_model.hpp"
#include "dse/diffusion/score_model_arguments.hpp"
#include "dse/error.hpp"
#include "dse/models/denoiser_base.hpp"
#include "dse/models/layers/linear_layout.hpp"
#include "dse/models/layers/packed_mlp_layers.hpp"
#include "dse/models/layers/silu.hpp"
#include "dse/models/layers/time_embedding.hpp"
#include "dse/models/mlp_architecture.hpp"
#include "dse/models/mlp_workspace.hpp"
#include "dse/rng.hpp"
#include "dse/row_chunks.hpp"
#include "dse/thread_pool.hpp"
#include "dse/training/trainable_model.hpp"

namespace dse {

template <class Scalar>
class MlpDenoiser : public DenoiserBase<MlpDenoiser, MlpArchitecture, Scalar> {
  using Base = DenoiserBase<MlpDenoiser, MlpArchitecture, Scalar>;

 public:
  using Base::actionDim, Base::observationDim, Base::numParameters;
  using WeightMap = dse::WeightMap<Scalar>;
  using BiasMap = dse::BiasMap<Scalar>;

  static constexpr std::string_view kName = "MlpDenoiser";
  static constexpr Scalar kSiluFloor = dse::kSiluFloor<Scalar>;
  static constexpr Index kRowsPerChunk = 32;

  using Workspace = MlpWorkspace<Scalar>;
  using TrainingWorkspace = Workspace;
  using Linearization = MlpLinearization<Scalar>;

  // A model with every parameter zero.
  explicit MlpDenoiser(const MlpArchitecture& architecture) : Base(architecture) {
    LinearLayout layout;
    for (Index l = 0; l < architecture_.numLayers(); ++l)
      layers_.push_back(layout.linear(architecture_.layerInputs(l), architecture_.layerOutputs(l)));
    pack(false);
  }

  // PyTorch's nn.Linear initialisation, drawn through `rng` in parameter order: every weight and
  // bias of layer l uniform in [-1/sqrt(in_l), 1/sqrt(in_l)).
  MlpDenoiser(const MlpArchitecture& architecture, Rng& rng) : MlpDenoiser(architecture) {
    for (const LinearLayer& layer : layers_) initPyTorchDefault(params_, layer.weight, layer.end(), layer.in, rng);
    pack(false);
  }

  [[nodiscard]] Index numLayers() const { return architecture_.numLayers(); }

  // Whether trainingForward and trainingBackward take bfloat16 products (the header comment says
  // which). Turning it on packs a third copy of the weights, at every parameter change until it is
  // turned off; no other call changes.
  void setBfloat16TrainingProducts(bool on) requires std::is_same_v<Scalar, float> {
    bf16_training_ = on;
    if (on)
      pack(false);
    else
      training_packed_ = {};
  }
  [[nodiscard]] bool bfloat16TrainingProducts() const { return bf16_training_; }

  // Layer l's weight, out x in as in PyTorch, and bias (a row of out); l in [0, depth], views of
  // parameters().
  [[nodiscard]] WeightMap weight(Index l) const { return Base::weight(layerAt(l)); }
  [[nodiscard]] BiasMap bias(Index l) const { return Base::bias(layerAt(l)); }

  // eps(i, :) = eps_theta(a_t(i, :), t, obs(i, :)) with t >= 0. a_t, eps: B x actionDim; obs:
  // B x observationDim (or 0 x 0 when observationDim is 0); eps must not alias a_t or obs.
  // DimensionMismatch on wrong sizes, InvalidArgument for t < 0.
  void predictNoise(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, BatchRef<Scalar> eps,
                    Workspace& ws) const {
    detail::checkNoiseCall("MlpDenoiser::predictNoise", actionDim(), observationDim(), t, 0, a_t, obs, eps);
    forEachHiddenChunk(a_t, t, obs, false, ws, [&](Index r0, Index n) { output(packed_, r0, n, ws, eps); });
  }

  // grad(i, :) = cotangent(i, :) * d eps(i, :) / d a_t(i, :) by exact reverse mode (hand-written
  // backpropagation). cotangent, grad: B x actionDim; other arguments and errors as predictNoise;
  // grad must not alias the inputs.
  void noiseVjp(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, ConstBatchRef<Scalar> cotangent,
                BatchRef<Scalar> grad, Workspace& ws) const {
    detail::checkVjpCall("MlpDenoiser::noiseVjp", actionDim(), observationDim(), t, 0, a_t, obs, cotangent, grad);
    forEachHiddenChunk(a_t, t, obs, true, ws, [&](Index r0, Index n) {
      Batch<Scalar>* last = backThroughHidden(packed_, cotangent.middleRows(r0, n), r0, n, ws, nullptr);
      auto out = grad.middleRows(r0, n);
      packedMultiply(last->middleRows(r0, n), packed_.first_actions_back, nullptr, out);
    });
  }

  // predictNoise that also records in lin what noiseVjp(lin, ...) needs.
  void predictNoise(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, BatchRef<Scalar> eps, Workspace& ws,
                    Linearization& lin) const {
    detail::checkNoiseCall("MlpDenoiser::predictNoise", actionDim(), observationDim(), t, 0, a_t, obs, eps);
    const Index rows = a_t.rows();
    lin.rows = -1;
    lin.slopes.resize(static_cast<std::size_t>(architecture_.depth));
    for (auto& slope : lin.slopes) grow(slope, rows, architecture_.width);
    forEachHiddenChunk(a_t, t, obs, true, ws, [&](Index r0, Index n) {
      // From the stored sigmoid and output, as noiseVjp's backward pass computes the slope, so
      // that the VJP from lin has its bits.
      for (std::size_t l = 0; l < lin.slopes.size(); ++l)
        lin.slopes[l].middleRows(r0, n).array() =
            detail::siluSlope<Scalar>(ws.sigmoid[l].middleRows(r0, n).array(), ws.hidden[l].middleRows(r0, n).array());
      output(packed_, r0, n, ws, eps);
    });
    lin.rows = rows;
    lin.t = t;
  }

  // noiseVjp at the point where predictNoise recorded lin (a_t, t and obs are that call's), bit for
  // bit, without the forward pass. InvalidArgument if lin holds no recording for this t and rows.
  void noiseVjp(const Linearization& lin, ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs,
                ConstBatchRef<Scalar> cotangent, BatchRef<Scalar> grad, Workspace& ws) const {
    detail::checkVjpCall("MlpDenoiser::noiseVjp", actionDim(), observationDim(), t, 0, a_t, obs, cotangent, grad);
    if (lin.rows != a_t.rows() || lin.t != t || lin.slopes.size() != static_cast<std::size_t>(architecture_.depth) ||
        (lin.rows > 0 && lin.slopes[0].cols() != architecture_.width))
      throw InvalidArgument(formatMessage("MlpDenoiser::noiseVjp: the linearization was recorded for ", lin.rows,
                                          " rows at t = ", lin.t, ", not ", a_t.rows(), " rows at t = ", t,
                                          " of this model"));
    const Index rows = a_t.rows();
    prepare(ws, rows, true);
    forEachRowChunk(RowChunks::of(rows, kRowsPerChunk), [&](Index, Index r0, Index n, int) {
      const auto slope = [&](std::size_t l, auto& dz) { dz.array() *= lin.slopes[l].middleRows(r0, n).array(); };
      Batch<Scalar>* last = backThroughHidden(packed_, cotangent.middleRows(r0, n), r0, n, ws, nullptr, slope);
      auto out = grad.middleRows(r0, n);
      packedMultiply(last->middleRows(r0, n), packed_.first_actions_back, nullptr, out);
    });
  }

  // As predictNoise with a step per row (t.size() == B, each >= 0). Keeps copies of the inputs and
  // the activations in ws for trainingBackward. Runs on the calling thread (a trainer parallelises
  // over minibatch chunks).
  void trainingForward(ConstBatchRef<Scalar> a_t, std::span<const int> t, ConstBatchRef<Scalar> obs,
                       BatchRef<Scalar> eps, Workspace& ws) const {
    this->checkTrainingForward("MlpDenoiser::trainingForward", a_t, t, obs, eps);
    const Index rows = a_t.rows();
    ws.training_rows = -1;
    prepare(ws, rows, true);
    const Index e = architecture_.time_embedding;
    grow(ws.actions, rows, actionDim());
    grow(ws.observations, rows, observationDim());
    grow(ws.embeddings, rows, e);
    ws.actions.topRows(rows) = a_t;
    if (observationDim() > 0) ws.observations.topRows(rows) = obs;
    if (ws.embedding_table.cols() != e) ws.embedding_table.resize(0, e);  // a workspace of another model
    for (Index i = 0; i < rows; ++i) {
      const int step = t[static_cast<std::size_t>(i)];
      if (step >= ws.embedding_table.rows()) {
        const Index old_rows = ws.embedding_table.rows();
        ws.embedding_table.conservativeResize(std::max<Index>(step + 1, 2 * old_rows), e);
        for (Index s = old_rows; s < ws.embedding_table.rows(); ++s)
          sinusoidalTimeEmbedding(static_cast<double>(s), ws.embedding_table.row(s));
      }
      ws.embeddings.row(i) = ws.embedding_table.row(step);
    }
    auto h0 = ws.hidden[0].topRows(rows);
    withTrainingPacks([&](const auto& packs) {
      const std::array operands{packedOperand(ws.actions.topRows(rows), packs.first_actions),
                                packedOperand(ws.embeddings.topRows(rows), packs.first_embedding),
                                packedOperand(ws.observations.topRows(rows), packs.first_observations)};
      packedProduct(std::span(operands.data(), observationDim() > 0 ? 3 : 2), rows, bias(0).data(), h0.data(),
                    h0.outerStride());
      hiddenLayers(packs, 0, rows, true, ws);
      output(packs, 0, rows, ws, eps);
    });
    ws.training_rows = rows;
  }

  // grad += d L / d theta for d_eps = d L / d eps of the last trainingForward on ws (same rows).
  // grad has numParameters() entries. DimensionMismatch on wrong sizes, InvalidArgument if ws holds
  // no training forward.
  void trainingBackward(ConstBatchRef<Scalar> d_eps, Eigen::Ref<Vector<Scalar>> grad, Workspace& ws) const {
    backward<true>("MlpDenoiser::trainingBackward", d_eps, grad, ws);
  }

  // grad = d L / d theta, every entry written: trainingBackward onto a zero vector, to the bit,
  // without zeroing it first or reading it (dse::ddpmLoss's GradientWrite::kOverwrite).
  void trainingBackwardInto(ConstBatchRef<Scalar> d_eps, Eigen::Ref<Vector<Scalar>> grad, Workspace& ws) const {
    backward<false>("MlpDenoiser::trainingBackwardInto", d_eps, grad, ws);
  }

 private:
  using Base::architecture_, Base::params_, Base::gradBias, Base::grow;
  friend Base;

  // bfloat16 packs for a float model's training; a never-used float set for a double one.
  using TrainingStored = std::conditional_t<std::is_same_v<Scalar, float>, Eigen::bfloat16, Scalar>;
  using Packed = PackedMlpLayers<Scalar>;

  // Called by DenoiserBase::setParameters, once per training step: the matrices are packed in
  // parallel on currentThreadPool(). The constructors pack on the calling thread.
  void parametersChanged() { pack(true); }

  // One task a layer, in contiguous blocks, so that a thread mostly packs the layers whose
  // parameters it has just copied in setParameters (the same schedule over the parameters, which
  // are in layer order), from its own cache. For the reference MLP the halves are 264 k and 246 k
  // packed entries.
  void pack(bool on_pool) {
    const Index a = actionDim(), e = architecture_.time_embedding, depth = architecture_.depth;
    packed_.resize(depth);
    if (bf16_training_) training_packed_.resize(depth);
    const auto weight_of = [this](Index l) { return weight(l); };
    const auto task = [&](Index l, int) {
      packed_.packLayer(l, a, e, true, weight_of);
      if (bf16_training_) training_packed_.packLayer(l, a, e, false, weight_of);
    };
    if (on_pool)
      currentThreadPool().parallelFor(depth + 1, task, TaskSchedule::kContiguous);
    else
      for (Index l = 0; l <= depth; ++l) task(l, 0);
  }

  // body(packs) with the packs of the training's products.
  template <class Body>
  void withTrainingPacks(Body&& body) const {
    if constexpr (std::is_same_v<Scalar, float>)
      if (bf16_training_) return body(training_packed_);
    body(packed_);
  }

  // Every layer's gradient: added to grad (Accumulate) or written into it.
  template <bool Accumulate>
  void backward(const char* who, ConstBatchRef<Scalar> d_eps, Eigen::Ref<Vector<Scalar>> grad, Workspace& ws) const {
    const Index rows = this->checkTrainingBackward(who, d_eps, grad, ws);
    Batch<Scalar>* last = nullptr;
    withTrainingPacks(
        [&](const auto& packs) { last = backThroughHidden<Accumulate>(packs, d_eps, 0, rows, ws, grad.data()); });
    const auto dz = last->topRows(rows);
    const Index a = actionDim(), e = architecture_.time_embedding, o = observationDim();
    Scalar* g0 = grad.data() + layers_[0].weight;
    const Index stride = layers_[0].in;
    addWeightGradient<Accumulate>(dz, ws.actions.topRows(rows), g0, stride, ws);
    addWeightGradient<Accumulate>(dz, ws.embeddings.topRows(rows), g0 + a, stride, ws);
    if (o > 0) addWeightGradient<Accumulate>(dz, ws.observations.topRows(rows), g0 + a + e, stride, ws);
    addBiasGradient<Accumulate>(dz, grad.data(), layers_[0]);
  }

  // grad_w (out x in, row stride `stride`) += dz^T x for a chunk's dz (n x out) and layer input x
  // (n x in): the packed product with dz^T as the rows, read from dz as it is, and x^T packed (K = n).
  // Without Accumulate, grad_w = dz^T x.
  template <bool Accumulate, class Dz, class X>
  static void addWeightGradient(const Dz& dz, const X& x, Scalar* grad_w, Index stride, Workspace& ws) {
    static_assert(bool(Dz::IsRowMajor));
    DSE_ASSERT(dz.innerStride() == 1);
    ws.activations_t.pack(x.transpose());
    if constexpr (Accumulate)
      packedProductAddTransposed(dz.data(), dz.outerStride(), ws.activations_t, dz.cols(), grad_w, stride);
    else
      packedProductTransposed(dz.data(), dz.outerStride(), ws.activations_t, dz.cols(), grad_w, stride);
  }
  template <bool Accumulate, class Dz>
  static void addBiasGradient(const Dz& dz, Scalar* grad, const LinearLayer& layer) {
    if constexpr (Accumulate)
      gradBias(grad, layer) += dz.colwise().sum();
    else
      gradBias(grad, layer) = dz.colwise().sum();
  }

  const LinearLayer& layerAt(Index l) const {
    if (l < 0 || l >= numLayers())
      throw InvalidArgument(formatMessage("MlpDenoiser: layer ", l, " is outside [0, ", numLayers(), ")"));
    return layers_[static_cast<std::size_t>(l)];
  }
  const LinearLayer& layer(Index l) const { return layers_[static_cast<std::size_t>(l)]; }

  void prepare(Workspace& ws, Index rows, bool with_sigmoid) const {
    const auto depth = static_cast<std::size_t>(architecture_.depth);
    const Index width = architecture_.width;
    ws.hidden.resize(depth);
    for (auto& h : ws.hidden) grow(h, rows, width);
    if (with_sigmoid) {
      ws.sigmoid.resize(depth);
      for (auto& s : ws.sigmoid) grow(s, rows, width);
      for (auto& b : ws.back) grow(b, rows, width);
    }
  }

  // Sizes ws, folds emb(t) into the first bias and, for each row chunk on the pool, runs the first
  // and hidden layers (keeping the sigmoids with `with_sigmoid`), then body(r0, n).
  template <class Body>
  void forEachHiddenChunk(const ConstBatchRef<Scalar>& a_t, int t, const ConstBatchRef<Scalar>& obs, bool with_sigmoid,
                          Workspace& ws, Body&& body) const {
    const Index rows = a_t.rows();
    prepare(ws, rows, with_sigmoid);
    foldEmbedding(t, ws);
    forEachRowChunk(RowChunks::of(rows, kRowsPerChunk), [&](Index, Index r0, Index n, int) {
      firstLayerFolded(a_t, obs, r0, n, ws);
      hiddenLayers(packed_, r0, n, with_sigmoid, ws);
      body(r0, n);
    });
  }

  void foldEmbedding(int t, Workspace& ws) const {
    const Index e = architecture_.time_embedding;
    ws.embedding.resize(e);
    sinusoidalTimeEmbedding(static_cast<double>(t), ws.embedding);
    ws.first_bias.resize(architecture_.width);
    const std::array operand{PackedOperand<Scalar>{ws.embedding.data(), e, &packed_.first_embedding}};
    packedProduct(operand, 1, bias(0).data(), ws.first_bias.data(), architecture_.width);
  }

  void firstLayerFolded(const ConstBatchRef<Scalar>& a_t, const ConstBatchRef<Scalar>& obs, Index r0, Index n,
                        Workspace& ws) const {
    auto h0 = ws.hidden[0].middleRows(r0, n);
    if (observationDim() > 0) {
      const std::array operands{packedOperand(a_t.middleRows(r0, n), packed_.first_actions),
                                packedOperand(obs.middleRows(r0, n), packed_.first_observations)};
      packedProduct(operands, n, ws.first_bias.data(), h0.data(), h0.outerStride());
    } else {
      packedMultiply(a_t.middleRows(r0, n), packed_.first_actions, ws.first_bias.data(), h0);
    }
  }

  // hidden[0] holds the first pre-activation; leaves h_1 .. h_depth (and sigmoids if asked).
  template <class Packs>
  void hiddenLayers(const Packs& packs, Index r0, Index n, bool with_sigmoid, Workspace& ws) const {
    for (Index l = 0; l < architecture_.depth; ++l) {
      auto h = ws.hidden[static_cast<std::size_t>(l)].middleRows(r0, n);
      if (l > 0)
        packedMultiply(ws.hidden[static_cast<std::size_t>(l - 1)].middleRows(r0, n),
                       packs.forward[static_cast<std::size_t>(l)], bias(l).data(), h);
      if (with_sigmoid)
        silu<Scalar>(h, h, ws.sigmoid[static_cast<std::size_t>(l)].middleRows(r0, n));
      else
        silu<Scalar>(h, h);
    }
  }

  template <class Packs>
  void output(const Packs& packs, Index r0, Index n, Workspace& ws, BatchRef<Scalar>& eps) const {
    const Index depth = architecture_.depth;
    auto out = eps.middleRows(r0, n);
    packedMultiply(ws.hidden[static_cast<std::size_t>(depth - 1)].middleRows(r0, n),
                   packs.forward[static_cast<std::size_t>(depth)], bias(depth).data(), out);
  }

  // Back-propagates d_out (n x actionDim, rows r0 .. r0+n of the workspace) through the output and
  // hidden layers to the first layer's pre-activation, which it returns (rows r0 .. r0+n of the
  // buffer). With `grad` non-null, adds the gradients of layers 1 .. depth to it. slope(l, dz)
  // multiplies dz by silu'(z_l); by default from the sigmoids and outputs the forward pass left in ws.
  // Without Accumulate the gradients are written into grad instead of added.
  template <bool Accumulate = true, class Packs, class Cotangent>
  Batch<Scalar>* backThroughHidden(const Packs& packs, const Cotangent& d_out, Index r0, Index n, Workspace& ws,
                                   Scalar* grad) const {
    return backThroughHidden<Accumulate>(packs, d_out, r0, n, ws, grad, [&](std::size_t l, auto& dz) {
      siluBackward<Scalar>(ws.sigmoid[l].middleRows(r0, n), ws.hidden[l].middleRows(r0, n), dz);
    });
  }
  template <bool Accumulate = true, class Packs, class Cotangent, class Slope>
  Batch<Scalar>* backThroughHidden(const Packs& packs, const Cotangent& d_out, Index r0, Index n, Workspace& ws,
                                   Scalar* grad, const Slope& slope) const {
    const Index depth = architecture_.depth;
    const auto& h_last = ws.hidden[static_cast<std::size_t>(depth - 1)];
    if (grad) {
      addWeightGradient<Accumulate>(d_out, h_last.middleRows(r0, n), grad + layer(depth).weight, layer(depth).in, ws);
      addBiasGradient<Accumulate>(d_out, grad, layer(depth));
    }
    Batch<Scalar>* current = &ws.back[0];
    auto first = current->middleRows(r0, n);
    packedMultiply(d_out, packs.back[static_cast<std::size_t>(depth)], nullptr, first);
    for (Index l = depth - 1; l >= 0; --l) {
      const auto idx = static_cast<std::size_t>(l);
      auto dz = current->middleRows(r0, n);
      slope(idx, dz);
      if (l == 0) break;
      if (grad) {
        addWeightGradient<Accumulate>(dz, ws.hidden[idx - 1].middleRows(r0, n), grad + layer(l).weight, layer(l).in,
                                      ws);
        addBiasGradient<Accumulate>(dz, grad, layer(l));
      }
      Batch<Scalar>* next = current == &ws.back[0] ? &ws.back[1] : &ws.back[0];
      auto back = next->middleRows(r0, n);
      packedMultiply(dz, packs.back[static_cast<std::size_t>(l)], nullptr, back);
      current = next;
    }
    return current;
  }

  std::vector<LinearLayer> layers_;
  Packed packed_;
  PackedMlpLayers<Scalar, TrainingStored> training_packed_;  // with bfloat16 training products only
  bool bf16_training_ = false;
};

static_assert(LinearizingScoreModel<MlpDenoiser<float>>);
static_assert(LinearizingScoreModel<MlpDenoiser<double>>);
static_assert(TrainableModel<MlpDenoiser<float>>);
static_assert(TrainableModel<MlpDenoiser<double>>);

}  // namespace dse
