#pragma once
// MlpDenoiser: the reference noise-prediction network of shared/bench/reference.json ("denoiser").
//
//   x       = [a_t, emb(t), o]                  sizes actionDim, time_embedding, observationDim
//   h_1     = SiLU(W_0 x + b_0)                 W_0: width x (actionDim + time_embedding + obsDim)
//   h_{l+1} = SiLU(W_l h_l + b_l)               W_l: width x width,  l = 1 .. depth-1
//   eps     = W_depth h_depth + b_depth         W_depth: actionDim x width
//
// with emb(t) the sinusoidal embedding of dse/models/time_embedding.hpp and SiLU(z) = z sigmoid(z).
// The sigmoid cannot overflow for any z. Below z = kSiluFloor (-80 in float, -700 in double) the
// activation is held at its value there: large negative inputs give tiny normal numbers
// (|SiLU| < 2e-33 in float) instead of subnormals, which x86 processes far more slowly.
//
// Parameters live in ONE contiguous vector (for the optimiser and the file): for each linear layer
// l = 0 .. depth, first W_l as out x in row-major (exactly PyTorch's nn.Linear.weight), then b_l. A
// PyTorch state_dict flattened in order is this vector. Layers are Eigen::Map views into it.
//
// A batch is evaluated as dense matrix products, one sample per row (dse/batch.hpp). The first
// layer is split by input block, (B x actionDim)(actionDim x width) + (B x obsDim)(obsDim x width),
// and in predictNoise / noiseVjp the embedding term, common to all rows, is folded into the bias
// once per call. Rows are split into ceil(B / kRowsPerChunk) chunks whose bounds depend only on B
// and run on dse::currentThreadPool(): results are bit-identical for any number of threads.
//
// Models dse::ScoreModel, dse::DifferentiableScoreModel and dse::TrainableModel. The model is
// immutable during evaluation; every method taking a Workspace is const and may be called from
// several threads at once with distinct workspaces. A workspace grows to the largest batch seen and
// is reused afterwards: dse allocates nothing per call (Eigen's matrix product may still take a
// packing buffer from the heap for large operands, as it does for every dynamic-size product).

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <ostream>
#include <span>
#include <string_view>
#include <type_traits>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/diffusion/score_model.hpp"
#include "dse/diffusion/score_model_arguments.hpp"
#include "dse/error.hpp"
#include "dse/models/time_embedding.hpp"
#include "dse/rng.hpp"
#include "dse/thread_pool.hpp"
#include "dse/training/trainable_model.hpp"

namespace dse {

// The hyper-parameters of an MlpDenoiser. Defaults are the reference ones except the two data
// sizes, which have none.
struct MlpArchitecture {
  Index action_dim = 0;       // columns of an action batch: horizon * dof (reference 32 * 7)
  Index observation_dim = 0;  // columns of an observation batch; 0 for an unconditional model
  Index width = 256;          // hidden units per layer
  Index depth = 3;            // hidden layers; the network has depth + 1 linear layers
  Index time_embedding = 64;  // size of the sinusoidal step embedding, even

  // Bounds that keep every size product inside 64 bits.
  static constexpr Index kMaxSize = Index{1} << 24;
  static constexpr Index kMaxDepth = 1024;
  // Field names, in the order of hyperParameters(), for messages and the policy file.
  static constexpr std::array<std::string_view, 5> kFieldNames{
      "action_dim", "observation_dim", "width", "depth", "time_embedding"};

  [[nodiscard]] Index inputDim() const { return action_dim + time_embedding + observation_dim; }
  [[nodiscard]] Index numLayers() const { return depth + 1; }
  [[nodiscard]] Index layerInputs(Index layer) const { return layer == 0 ? inputDim() : width; }
  [[nodiscard]] Index layerOutputs(Index layer) const { return layer == depth ? action_dim : width; }

  // Throws InvalidArgument naming the first field outside its domain: action_dim, width in
  // [1, kMaxSize], observation_dim in [0, kMaxSize], depth in [1, kMaxDepth], time_embedding even in
  // [2, kMaxSize].
  void validate() const {
    const auto check = [](std::string_view name, Index value, Index lo, Index hi) {
      if (value < lo || value > hi)
        throw InvalidArgument(detail::message("MlpArchitecture: ", name, " = ", value,
                                              " is outside [", lo, ", ", hi, "]"));
    };
    check("action_dim", action_dim, 1, kMaxSize);
    check("observation_dim", observation_dim, 0, kMaxSize);
    check("width", width, 1, kMaxSize);
    check("depth", depth, 1, kMaxDepth);
    check("time_embedding", time_embedding, 2, kMaxSize);
    if (time_embedding % 2 != 0)
      throw InvalidArgument(
          detail::message("MlpArchitecture: time_embedding = ", time_embedding, " is not even"));
  }

  // P = sum over layers of out * (in + 1). Validates first.
  [[nodiscard]] Index numParameters() const {
    validate();
    Index total = 0;
    for (Index l = 0; l < numLayers(); ++l) total += layerOutputs(l) * (layerInputs(l) + 1);
    return total;
  }

  [[nodiscard]] std::vector<std::int64_t> hyperParameters() const {
    return {action_dim, observation_dim, width, depth, time_embedding};
  }

  // The inverse of hyperParameters(); InvalidArgument for a wrong count or an invalid value.
  static MlpArchitecture fromHyperParameters(std::span<const std::int64_t> values) {
    if (values.size() != kFieldNames.size())
      throw InvalidArgument(detail::message("MlpArchitecture: expected ", kFieldNames.size(),
                                            " hyper-parameters, got ", values.size()));
    MlpArchitecture a{values[0], values[1], values[2], values[3], values[4]};
    a.validate();
    return a;
  }

  friend bool operator==(const MlpArchitecture&, const MlpArchitecture&) = default;

  friend std::ostream& operator<<(std::ostream& os, const MlpArchitecture& a) {
    return os << "mlp(action_dim " << a.action_dim << ", observation_dim " << a.observation_dim
              << ", width " << a.width << ", depth " << a.depth << ", time_embedding "
              << a.time_embedding << ")";
  }
};

template <class ScalarT>
class MlpDenoiser {
  static_assert(std::is_floating_point_v<ScalarT>, "MlpDenoiser: Scalar must be float or double");

 public:
  using Scalar = ScalarT;
  using Architecture = MlpArchitecture;
  using WeightMap = Eigen::Map<const Eigen::Matrix<Scalar, Dynamic, Dynamic, Eigen::RowMajor>>;
  using BiasMap = Eigen::Map<const Vector<Scalar>>;

  // The architecture tag of the policy file (dse/io/policy_file.hpp).
  static constexpr std::string_view kArchitectureTag = "mlp";
  static constexpr Scalar kSiluFloor = std::is_same_v<Scalar, float> ? Scalar(-80) : Scalar(-700);
  static constexpr Index kRowsPerChunk = 32;

  // Scratch of one evaluation, owned by the caller (Pinocchio's Data). Contents are unspecified
  // between calls, except that trainingBackward reads what the last trainingForward left.
  struct Workspace {
    std::vector<Batch<Scalar>> hidden;   // h_1 .. h_depth, rows x width
    std::vector<Batch<Scalar>> sigmoid;  // sigmoid of the pre-activations, for backward
    std::array<Batch<Scalar>, 2> back;   // back-propagated gradients, alternating by layer
    Vector<Scalar> embedding;            // emb(t) of predictNoise / noiseVjp
    Vector<Scalar> first_bias;           // b_0 + W_0[:, emb] emb(t)
    Batch<Scalar> actions;               // trainingForward: copies of its inputs ...
    Batch<Scalar> observations;
    Batch<Scalar> embeddings;            // ... and emb(t_i) row by row
    Batch<Scalar> embedding_table;       // row t = emb(t), grown on demand
    Index training_rows = -1;            // rows of the last trainingForward, -1 if none
  };
  using TrainingWorkspace = Workspace;

  // A model with every parameter zero.
  explicit MlpDenoiser(const MlpArchitecture& architecture)
      : architecture_(architecture), params_(Vector<Scalar>::Zero(architecture.numParameters())) {
    Index offset = 0;
    for (Index l = 0; l < architecture_.numLayers(); ++l) {
      const Index in = architecture_.layerInputs(l), out = architecture_.layerOutputs(l);
      layers_.push_back({in, out, offset, offset + out * in});
      offset += out * (in + 1);
    }
  }

  // PyTorch's nn.Linear initialisation, drawn through `rng` in parameter order: every weight and
  // bias of layer l uniform in [-1/sqrt(in_l), 1/sqrt(in_l)).
  MlpDenoiser(const MlpArchitecture& architecture, Rng& rng) : MlpDenoiser(architecture) {
    for (const Layer& layer : layers_) {
      const double bound = 1.0 / std::sqrt(static_cast<double>(layer.in));
      const Index end = layer.bias_offset + layer.out;
      for (Index i = layer.weight_offset; i < end; ++i)
        params_[i] = static_cast<Scalar>(rng.uniform(-bound, bound));
    }
  }

  [[nodiscard]] const MlpArchitecture& architecture() const { return architecture_; }
  [[nodiscard]] Index actionDim() const { return architecture_.action_dim; }
  [[nodiscard]] Index observationDim() const { return architecture_.observation_dim; }
  [[nodiscard]] Index numLayers() const { return architecture_.numLayers(); }
  [[nodiscard]] Index numParameters() const { return params_.size(); }
  [[nodiscard]] const Vector<Scalar>& parameters() const { return params_; }

  // Throws DimensionMismatch unless p has numParameters() entries, InvalidArgument if one is not
  // finite (the model is then unchanged).
  void setParameters(const Eigen::Ref<const Vector<Scalar>>& p) {
    if (p.size() != params_.size())
      throw DimensionMismatch(detail::message("MlpDenoiser::setParameters: got ", p.size(),
                                              " parameters, expected ", params_.size()));
    if (!p.allFinite())
      for (Index i = 0; i < p.size(); ++i)
        if (!std::isfinite(p[i]))
          throw InvalidArgument(
              detail::message("MlpDenoiser::setParameters: parameter ", i, " = ", p[i], " is not finite"));
    params_ = p;
  }

  // Layer l's weight, out x in as in PyTorch, and bias (out); l in [0, depth], views of parameters().
  [[nodiscard]] WeightMap weight(Index l) const {
    const Layer& layer = layerAt(l);
    return WeightMap(params_.data() + layer.weight_offset, layer.out, layer.in);
  }
  [[nodiscard]] BiasMap bias(Index l) const {
    const Layer& layer = layerAt(l);
    return BiasMap(params_.data() + layer.bias_offset, layer.out);
  }

  // eps(i, :) = eps_theta(a_t(i, :), t, obs(i, :)) with t >= 0. a_t, eps: B x actionDim; obs:
  // B x observationDim (or 0 x 0 when observationDim is 0); eps must not alias a_t or obs.
  // DimensionMismatch on wrong sizes, InvalidArgument for t < 0.
  void predictNoise(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs,
                    BatchRef<Scalar> eps, Workspace& ws) const {
    detail::checkNoiseCall("MlpDenoiser::predictNoise", actionDim(), observationDim(), t, 0, a_t, obs, eps);
    const Index rows = a_t.rows();
    prepare(ws, rows, false);
    foldEmbedding(t, ws);
    forEachChunk(rows, [&](Index r0, Index n) {
      firstLayerFolded(a_t, obs, r0, n, ws);
      hiddenLayers(r0, n, false, ws);
      output(r0, n, ws, eps);
    });
  }

  // grad(i, :) = cotangent(i, :) * d eps(i, :) / d a_t(i, :) by exact reverse mode (hand-written
  // backpropagation). cotangent, grad: B x actionDim; other arguments and errors as predictNoise;
  // grad must not alias the inputs.
  void noiseVjp(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs,
                ConstBatchRef<Scalar> cotangent, BatchRef<Scalar> grad, Workspace& ws) const {
    detail::checkVjpCall("MlpDenoiser::noiseVjp", actionDim(), observationDim(), t, 0, a_t, obs, cotangent, grad);
    const Index rows = a_t.rows();
    prepare(ws, rows, true);
    foldEmbedding(t, ws);
    forEachChunk(rows, [&](Index r0, Index n) {
      firstLayerFolded(a_t, obs, r0, n, ws);
      hiddenLayers(r0, n, true, ws);
      Batch<Scalar>* last = backThroughHidden(cotangent.middleRows(r0, n), r0, n, ws, nullptr);
      grad.middleRows(r0, n).noalias() =
          last->middleRows(r0, n) * weight(0).leftCols(actionDim());
    });
  }

  // As predictNoise with a step per row (t.size() == B, each >= 0). Keeps copies of the inputs and
  // the activations in ws for trainingBackward. Runs on the calling thread (a trainer parallelises
  // over minibatch chunks).
  void trainingForward(ConstBatchRef<Scalar> a_t, std::span<const int> t, ConstBatchRef<Scalar> obs,
                       BatchRef<Scalar> eps, Workspace& ws) const {
    constexpr const char* kWho = "MlpDenoiser::trainingForward";
    const Index rows = a_t.rows();
    detail::checkBatch(kWho, "a_t", rows, a_t.cols(), rows, actionDim());
    detail::checkObservations(kWho, rows, observationDim(), obs.rows(), obs.cols());
    detail::checkBatch(kWho, "eps", eps.rows(), eps.cols(), rows, actionDim());
    if (static_cast<Index>(t.size()) != rows)
      throw DimensionMismatch(detail::message(kWho, ": ", t.size(), " steps for ", rows, " rows"));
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
      if (step < 0)
        throw InvalidArgument(detail::message(kWho, ": t[", i, "] = ", step, " < 0"));
      if (step >= ws.embedding_table.rows()) {
        const Index old_rows = ws.embedding_table.rows();
        ws.embedding_table.conservativeResize(std::max<Index>(step + 1, 2 * old_rows), e);
        for (Index s = old_rows; s < ws.embedding_table.rows(); ++s)
          sinusoidalTimeEmbedding(static_cast<double>(s), ws.embedding_table.row(s));
      }
      ws.embeddings.row(i) = ws.embedding_table.row(step);
    }
    const auto w0 = weight(0);
    auto h0 = ws.hidden[0].topRows(rows);
    h0.noalias() = ws.actions.topRows(rows) * w0.leftCols(actionDim()).transpose();
    h0.noalias() += ws.embeddings.topRows(rows) * w0.middleCols(actionDim(), e).transpose();
    if (observationDim() > 0)
      h0.noalias() += ws.observations.topRows(rows) * w0.rightCols(observationDim()).transpose();
    h0.rowwise() += bias(0).transpose();
    hiddenLayers(0, rows, true, ws);
    output(0, rows, ws, eps);
    ws.training_rows = rows;
  }

  // grad += d L / d theta for d_eps = d L / d eps of the last trainingForward on ws (same rows).
  // grad has numParameters() entries. DimensionMismatch on wrong sizes, InvalidArgument if ws holds
  // no training forward.
  void trainingBackward(ConstBatchRef<Scalar> d_eps, Eigen::Ref<Vector<Scalar>> grad,
                        Workspace& ws) const {
    const Index rows = ws.training_rows;
    if (rows < 0)
      throw InvalidArgument("MlpDenoiser::trainingBackward: the workspace holds no trainingForward");
    detail::checkBatch("MlpDenoiser::trainingBackward", "d_eps", d_eps.rows(), d_eps.cols(), rows, actionDim());
    if (grad.size() != numParameters())
      throw DimensionMismatch(detail::message("MlpDenoiser::trainingBackward: grad has ", grad.size(),
                                              " entries, expected ", numParameters()));
    Batch<Scalar>* last = backThroughHidden(d_eps, 0, rows, ws, grad.data());
    const auto dz = last->topRows(rows);
    const Index a = actionDim(), e = architecture_.time_embedding, o = observationDim();
    auto g0 = gradWeight(grad.data(), 0);
    g0.leftCols(a).noalias() += dz.transpose() * ws.actions.topRows(rows);
    g0.middleCols(a, e).noalias() += dz.transpose() * ws.embeddings.topRows(rows);
    if (o > 0) g0.rightCols(o).noalias() += dz.transpose() * ws.observations.topRows(rows);
    gradBias(grad.data(), 0) += dz.colwise().sum().transpose();
  }

  // The same network in another scalar type (parameters rounded once). InvalidArgument if a
  // parameter does not fit the new type.
  template <class NewScalar>
  [[nodiscard]] MlpDenoiser<NewScalar> cast() const {
    MlpDenoiser<NewScalar> out(architecture_);
    out.setParameters(params_.template cast<NewScalar>());
    return out;
  }

 private:
  struct Layer {
    Index in, out, weight_offset, bias_offset;
  };
  using MutableWeightMap = Eigen::Map<Eigen::Matrix<Scalar, Dynamic, Dynamic, Eigen::RowMajor>>;
  using MutableBiasMap = Eigen::Map<Vector<Scalar>>;

  const Layer& layerAt(Index l) const {
    if (l < 0 || l >= numLayers())
      throw InvalidArgument(detail::message("MlpDenoiser: layer ", l, " is outside [0, ", numLayers(), ")"));
    return layers_[static_cast<std::size_t>(l)];
  }
  MutableWeightMap gradWeight(Scalar* grad, Index l) const {
    const Layer& layer = layers_[static_cast<std::size_t>(l)];
    return MutableWeightMap(grad + layer.weight_offset, layer.out, layer.in);
  }
  MutableBiasMap gradBias(Scalar* grad, Index l) const {
    const Layer& layer = layers_[static_cast<std::size_t>(l)];
    return MutableBiasMap(grad + layer.bias_offset, layer.out);
  }

  static void grow(Batch<Scalar>& m, Index rows, Index cols) {
    if (m.rows() < rows || m.cols() != cols) m.resize(std::max(rows, m.rows()), cols);
  }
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

  // Rows split into ceil(B / kRowsPerChunk) near-equal chunks: bounds depend only on B.
  template <class Body>
  static void forEachChunk(Index rows, Body&& body) {
    const Index chunks = std::max<Index>(1, (rows + kRowsPerChunk - 1) / kRowsPerChunk);
    if (chunks == 1) {
      body(Index{0}, rows);
      return;
    }
    currentThreadPool().parallelFor(chunks, [&](Index c, int) {
      const Index begin = c * rows / chunks, end = (c + 1) * rows / chunks;
      body(begin, end - begin);
    });
  }

  void foldEmbedding(int t, Workspace& ws) const {
    const Index e = architecture_.time_embedding;
    ws.embedding.resize(e);
    sinusoidalTimeEmbedding(static_cast<double>(t), ws.embedding);
    ws.first_bias.resize(architecture_.width);
    ws.first_bias.noalias() = weight(0).middleCols(actionDim(), e) * ws.embedding;
    ws.first_bias += bias(0);
  }

  void firstLayerFolded(const ConstBatchRef<Scalar>& a_t, const ConstBatchRef<Scalar>& obs, Index r0,
                        Index n, Workspace& ws) const {
    const auto w0 = weight(0);
    auto h0 = ws.hidden[0].middleRows(r0, n);
    h0.noalias() = a_t.middleRows(r0, n) * w0.leftCols(actionDim()).transpose();
    if (observationDim() > 0)
      h0.noalias() += obs.middleRows(r0, n) * w0.rightCols(observationDim()).transpose();
    h0.rowwise() += ws.first_bias.transpose();
  }

  // hidden[0] holds the first pre-activation; leaves h_1 .. h_depth (and sigmoids if asked).
  void hiddenLayers(Index r0, Index n, bool with_sigmoid, Workspace& ws) const {
    for (Index l = 0; l < architecture_.depth; ++l) {
      auto h = ws.hidden[static_cast<std::size_t>(l)].middleRows(r0, n);
      if (l > 0) {
        h.noalias() = ws.hidden[static_cast<std::size_t>(l - 1)].middleRows(r0, n) * weight(l).transpose();
        h.rowwise() += bias(l).transpose();
      }
      const auto z = h.array().max(kSiluFloor);
      if (with_sigmoid) {
        auto s = ws.sigmoid[static_cast<std::size_t>(l)].middleRows(r0, n).array();
        s = z.logistic();
        h.array() = z * s;
      } else {
        h.array() = z * z.logistic();
      }
    }
  }

  void output(Index r0, Index n, Workspace& ws, BatchRef<Scalar>& eps) const {
    const Index depth = architecture_.depth;
    auto out = eps.middleRows(r0, n);
    out.noalias() = ws.hidden[static_cast<std::size_t>(depth - 1)].middleRows(r0, n) * weight(depth).transpose();
    out.rowwise() += bias(depth).transpose();
  }

  // Back-propagates d_out (n x actionDim, rows r0 .. r0+n of the workspace) through the output and
  // hidden layers to the first layer's pre-activation, which it returns (rows r0 .. r0+n of the
  // buffer). With `grad` non-null, adds the gradients of layers 1 .. depth to it.
  template <class Cotangent>
  Batch<Scalar>* backThroughHidden(const Cotangent& d_out, Index r0, Index n, Workspace& ws,
                                   Scalar* grad) const {
    const Index depth = architecture_.depth;
    const auto& h_last = ws.hidden[static_cast<std::size_t>(depth - 1)];
    if (grad) {
      gradWeight(grad, depth).noalias() += d_out.transpose() * h_last.middleRows(r0, n);
      gradBias(grad, depth) += d_out.colwise().sum().transpose();
    }
    Batch<Scalar>* current = &ws.back[0];
    current->middleRows(r0, n).noalias() = d_out * weight(depth);
    for (Index l = depth - 1; l >= 0; --l) {
      const auto idx = static_cast<std::size_t>(l);
      auto dz = current->middleRows(r0, n);
      const auto s = ws.sigmoid[idx].middleRows(r0, n).array();
      const auto h = ws.hidden[idx].middleRows(r0, n).array();
      dz.array() *= s + h * (Scalar(1) - s);  // SiLU'(z) = s + z s (1 - s) = s + h (1 - s)
      if (l == 0) break;
      if (grad) {
        gradWeight(grad, l).noalias() += dz.transpose() * ws.hidden[idx - 1].middleRows(r0, n);
        gradBias(grad, l) += dz.colwise().sum().transpose();
      }
      Batch<Scalar>* next = current == &ws.back[0] ? &ws.back[1] : &ws.back[0];
      next->middleRows(r0, n).noalias() = dz * weight(l);
      current = next;
    }
    return current;
  }

  MlpArchitecture architecture_;
  Vector<Scalar> params_;
  std::vector<Layer> layers_;
};

static_assert(DifferentiableScoreModel<MlpDenoiser<float>>);
static_assert(DifferentiableScoreModel<MlpDenoiser<double>>);
static_assert(TrainableModel<MlpDenoiser<float>>);
static_assert(TrainableModel<MlpDenoiser<double>>);

}  // namespace dse
