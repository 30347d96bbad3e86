#pragma once
// FusedMlpComposition: a composition of MlpDenoisers of one architecture (paper §4,
// eps_comp = sum_i w_i eps_i) evaluated as ONE network. All members see the same (a_t, t, obs), so
// for the M members of non-zero weight, with width W:
//
//   h_1^(i) = SiLU(obs W0o_i^T + a_t W0a_i^T + b0_i(t))                    the obs term kept, see below
//   h_{l+1}^(i) = SiLU(h_l^(i) W_{l,i}^T + b_{l,i})                        l = 1 .. depth-1
//   eps     = sum_i h^(i) (w_i Wout_i)^T + sum_i w_i bout_i                the members' terms in order
//
// Members of weight 0 are not packed and cost nothing; the weights scale the output layer when
// they are set (setWeights repacks).
//
// predictNoise splits the work into (row chunk, member) tasks on dse::currentThreadPool(): each
// task runs one member's whole network on one chunk of rows, its activations in a per-thread
// scratch that stays in cache, and leaves that member's output term; the terms are then summed in
// member order. So a batch-1 call streams half the members' weights on each core, and a batch of
// a few chunks keeps both cores busy.
//
// Work that does not change within a sampling run is done once per Workspace: the first layer's
// time-embedding term b0(t) = [b0_i + W0_i[:, emb] emb(t)]_i for each step t < kCachedSteps met,
// and its observation term obs [W0_i[:, obs]]^T for the observations of the last call, kept and
// compared bit for bit with the next call's, so a caller cannot get a stale term. The observation
// term is the sum's leading operand (packedProductOnto), so reusing it changes no bit.
//
// Storage (Stored): Scalar, or for float Eigen::half (dse/models/layers/packed_weights.hpp), which halves
// the bytes a call streams: a batch-1 replanning call is bound by them. The entries are then the
// members' weights (the output layer's times w_i) rounded to the nearest half, |relative error| <=
// 2^-11, and the sums are still taken in float; every entry must lie within half's range, |x| <=
// 65504 (InvalidArgument naming the member, layer and entry otherwise).
//
// Or Eigen::bfloat16: bfloat16 products (packed_weights.hpp), each product's inputs, weights and
// activations alike, rounded to bfloat16 (|relative error| <= 2^-8), the sums in float: faster
// than float products where the CPU has AVX512_BF16. The function then differs from the float one
// by that rounding (docs/performance.md measures both), and is piecewise constant in a_t: there is
// no noiseVjp.
//
// Rounding: the same function as Composition over the members, not the same bits: the first layer
// adds the observation term first, and a member's output term is w_i eps_i without its bias, the
// biases added after the terms' sum. With half storage the function is that of the rounded weights.
//
// Models dse::DifferentiableScoreModel (dse::ScoreModel with bfloat16 products): noiseVjp is the
// exact VJP of the fused form (of the rounded weights with half storage), its rows split into
// ceil(B / kRowsPerChunk) chunks. Every
// split depends on the sizes alone, so results are bit-identical for any number of threads; const
// calls are safe from several threads with distinct Workspaces; setWeights must not run
// concurrently with any call. The composition copies the members' parameters: they need not
// outlive it.

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <span>
#include <type_traits>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/diffusion/composition.hpp"
#include "dse/diffusion/score_model.hpp"
#include "dse/diffusion/score_model_arguments.hpp"
#include "dse/error.hpp"
#include "dse/models/hyper_parameters.hpp"
#include "dse/models/layers/linear_layout.hpp"
#include "dse/models/layers/packed_weights.hpp"
#include "dse/models/layers/silu.hpp"
#include "dse/models/layers/time_embedding.hpp"
#include "dse/models/mlp_architecture.hpp"
#include "dse/models/mlp_denoiser.hpp"
#include "dse/row_chunks.hpp"
#include "dse/thread_pool.hpp"

namespace dse {

template <class Scalar_, class Stored = Scalar_>
class FusedMlpComposition {
 public:
  using Scalar = Scalar_;
  using Member = MlpDenoiser<Scalar>;
  using Weights = PackedWeights<Scalar, Stored>;
  static constexpr Index kRowsPerChunk = 32;
  static constexpr int kCachedSteps = 4096;  // steps whose first-layer term a workspace keeps
  static constexpr bool kHalfWeights = std::is_same_v<Stored, Eigen::half>;
  static constexpr bool kDifferentiable = !std::is_same_v<Stored, Eigen::bfloat16>;

  // Scratch and the terms cached across calls (see the header comment); contents unspecified
  // between calls otherwise. Grows to the largest batch seen, then allocates nothing.
  struct Workspace {
    std::vector<Batch<Scalar>> hidden;   // h_1 .. h_depth, rows x M W
    std::vector<Batch<Scalar>> sigmoid;  // for noiseVjp
    std::array<Batch<Scalar>, 2> back;
    std::vector<std::array<Batch<Scalar>, 2>> scratch;  // per thread, chunk x W: predictNoise's layers
    Batch<Scalar> terms;                                // rows x M A: predictNoise's output terms
    Vector<Scalar> embedding;
    Batch<Scalar> step_bias;  // row t: b0(t), valid where step_ready[t]
    std::vector<char> step_ready;
    Vector<Scalar> uncached_bias;    // b0(t) for t >= kCachedSteps
    Batch<Scalar> observation_term;  // rows x M W
    Batch<Scalar> observations;      // what observation_term was computed from
    std::uint64_t packing = 0;       // the packing the cached terms belong to
  };

  // InvalidArgument for no members, members of different architectures (naming both), or weights
  // off the simplex (Composition's check); with half storage, a weight outside half's range.
  FusedMlpComposition(std::span<const Member* const> members, const Eigen::VectorXd& weights) {
    constexpr const char* kWho = "FusedMlpComposition";
    if (members.empty()) throw InvalidArgument(formatMessage(kWho, ": no members"));
    architecture_ = members[0]->architecture();
    for (std::size_t i = 0; i < members.size(); ++i) {
      if (!(members[i]->architecture() == architecture_))
        throw InvalidArgument(formatMessage(kWho, ": member ", i, " has the architecture ", members[i]->architecture(),
                                            ", member 0 ", architecture_));
      parameters_.push_back(members[i]->parameters());
    }
    LinearLayout layout;
    for (Index l = 0; l < architecture_.numLayers(); ++l)
      layers_.push_back(layout.linear(architecture_.layerInputs(l), architecture_.layerOutputs(l)));
    setWeights(weights);
  }
  FusedMlpComposition(const std::vector<Member>& members, const Eigen::VectorXd& weights)
      : FusedMlpComposition(pointers(members), weights) {}

  [[nodiscard]] Index numMembers() const { return static_cast<Index>(parameters_.size()); }
  [[nodiscard]] Index actionDim() const { return architecture_.actionDim(); }
  [[nodiscard]] Index observationDim() const { return architecture_.observation_dim; }
  [[nodiscard]] const MlpArchitecture& architecture() const { return architecture_; }
  [[nodiscard]] const Eigen::VectorXd& weights() const { return weights_; }
  // The members of non-zero weight, in order: those a call evaluates.
  [[nodiscard]] const std::vector<Index>& activeMembers() const { return active_; }
  // Bytes of packed weights one predictNoise streams (each once, whatever the batch).
  [[nodiscard]] Index forwardBytes() const {
    Index bytes = 0;
    for (std::size_t m = 0; m < active_.size(); ++m) {
      bytes += first_actions_[m].bytes() + first_observations_[m].bytes() + output_[m].bytes();
      for (const auto& layer : hidden_)
        if (!layer.empty()) bytes += layer[m].bytes();
    }
    return bytes;
  }

  // Weights on the simplex (as Composition::setWeights); repacks the members of non-zero weight.
  // On error the composition is unchanged.
  void setWeights(const Eigen::VectorXd& weights) {
    detail::checkSimplexWeights("FusedMlpComposition::setWeights", weights, numMembers());
    std::vector<Index> active;
    for (Index i = 0; i < weights.size(); ++i)
      if (weights[i] != 0.0) active.push_back(i);
    if constexpr (kHalfWeights) checkHalfRange(active, weights);
    weights_ = weights;
    active_ = std::move(active);
    pack();
  }

  // eps = sum_i w_i eps_i(a_t, t, obs); shapes and errors as MlpDenoiser::predictNoise.
  void predictNoise(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, BatchRef<Scalar> eps,
                    Workspace& ws) const {
    detail::checkNoiseCall("FusedMlpComposition::predictNoise", actionDim(), observationDim(), t, 0, a_t, obs, eps);
    const Index rows = a_t.rows(), a = actionDim(), depth = architecture_.depth;
    const RowChunks chunks = RowChunks::of(rows, kRowsPerChunk);
    ThreadPool& pool = currentThreadPool();
    prepare(ws, rows, false);
    growBatch(ws.terms, rows, static_cast<Index>(active_.size()) * a);
    ws.scratch.resize(static_cast<std::size_t>(pool.numThreads()));
    for (auto& worker : ws.scratch)
      for (auto& s : worker) growBatch(s, (rows + chunks.count - 1) / chunks.count, width());  // the largest chunk
    const Scalar* bias = stepBias(t, ws);
    const bool fresh_obs = refreshObservations(obs, ws);
    const auto members = static_cast<Index>(active_.size());
    pool.parallelFor(chunks.count * members, [&](Index task, int worker) {
      const Index r0 = chunks.begin(task / members), n = chunks.size(task / members);
      const auto m = static_cast<std::size_t>(task % members);
      auto& scratch = ws.scratch[static_cast<std::size_t>(worker)];
      std::size_t in = 0;
      auto first = scratch[0].topRows(n);
      firstLayer(m, a_t, obs, fresh_obs, bias, r0, n, ws, first);
      silu<Scalar>(first, first);
      for (Index l = 1; l < depth; ++l, in = 1 - in) {
        auto from = scratch[in].topRows(n);
        auto to = scratch[1 - in].topRows(n);
        packedMultiply(from, hidden_[static_cast<std::size_t>(l)][m], biasOf(active_[m], l).data(), to);
        silu<Scalar>(to, to);
      }
      const auto h = scratch[in].topRows(n);
      auto term = ws.terms.middleRows(r0, n).middleCols(static_cast<Index>(m) * a, a);
      packedMultiply(h, output_[m], nullptr, term);
    });
    forEachRowChunk(chunks, [&](Index, Index r0, Index n, int) {
      auto out = eps.middleRows(r0, n);
      out = ws.terms.middleRows(r0, n).leftCols(a);
      for (Index m = 1; m < members; ++m) out += ws.terms.middleRows(r0, n).middleCols(m * a, a);
      out.rowwise() += output_bias_;
    });
  }

  // grad = cotangent d eps / d a_t of the fused form, by hand-written reverse mode; shapes and
  // errors as MlpDenoiser::noiseVjp.
  void noiseVjp(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, ConstBatchRef<Scalar> cotangent,
                BatchRef<Scalar> grad, Workspace& ws) const requires kDifferentiable {
    detail::checkVjpCall("FusedMlpComposition::noiseVjp", actionDim(), observationDim(), t, 0, a_t, obs, cotangent,
                         grad);
    forEachHiddenChunk(a_t, t, obs, ws, [&](Index r0, Index n) {
      const Index depth = architecture_.depth;
      Batch<Scalar>* current = &ws.back[0];
      auto first = current->middleRows(r0, n);
      packedMultiply(cotangent.middleRows(r0, n), output_back_, nullptr, first);
      for (Index l = depth - 1; l >= 0; --l) {
        const auto idx = static_cast<std::size_t>(l);
        auto dz = current->middleRows(r0, n);
        siluBackward<Scalar>(ws.sigmoid[idx].middleRows(r0, n), ws.hidden[idx].middleRows(r0, n), dz);
        if (l == 0) break;
        Batch<Scalar>* next = current == &ws.back[0] ? &ws.back[1] : &ws.back[0];
        for (std::size_t m = 0; m < active_.size(); ++m) {
          auto to = next->middleRows(r0, n).middleCols(block(m), width());
          packedMultiply(dz.middleCols(block(m), width()), hidden_back_[idx][m], nullptr, to);
        }
        current = next;
      }
      auto out = grad.middleRows(r0, n);
      packedMultiply(current->middleRows(r0, n), first_actions_back_, nullptr, out);
    });
  }

 private:
  static std::vector<const Member*> pointers(const std::vector<Member>& members) {
    std::vector<const Member*> out;
    for (const Member& m : members) out.push_back(&m);
    return out;
  }

  [[nodiscard]] Index width() const { return architecture_.width; }
  [[nodiscard]] Index fusedWidth() const { return static_cast<Index>(active_.size()) * width(); }
  [[nodiscard]] Index block(std::size_t m) const { return static_cast<Index>(m) * width(); }
  [[nodiscard]] WeightMap<Scalar> weightOf(Index member, Index l) const {
    return dse::weightOf(parameters_[static_cast<std::size_t>(member)].data(), layers_[static_cast<std::size_t>(l)]);
  }
  [[nodiscard]] BiasMap<Scalar> biasOf(Index member, Index l) const {
    return dse::biasOf(parameters_[static_cast<std::size_t>(member)].data(), layers_[static_cast<std::size_t>(l)]);
  }

  // Every entry the packing would store must be a finite half.
  void checkHalfRange(const std::vector<Index>& active, const Eigen::VectorXd& weights) const {
    constexpr double kMaxHalf = 65504.0;
    for (const Index i : active)
      for (Index l = 0; l < architecture_.numLayers(); ++l) {
        const double scale = l == architecture_.depth ? weights[i] : 1.0;
        const WeightMap<Scalar> w = weightOf(i, l);
        Index r = 0, c = 0;
        const double largest = static_cast<double>(w.cwiseAbs().maxCoeff(&r, &c)) * scale;
        if (!(largest <= kMaxHalf))
          throw InvalidArgument(formatMessage("FusedMlpComposition: member ", i, ", layer ", l, ", weight (", r, ", ",
                                              c, ") = ", static_cast<double>(w(r, c)) * scale,
                                              " is outside half precision's range (|x| <= 65504)"));
      }
  }

  // Packs the active members: each layer per member, the output layer scaled by the weights; for
  // the embedding term and noiseVjp's first and last layers, the members side by side.
  void pack() {
    const Index a = actionDim(), e = architecture_.time_embedding, o = observationDim(), W = width();
    const Index fused = fusedWidth(), depth = architecture_.depth;
    Batch<Scalar> actions(fused, a), embedding(fused, e), output(a, fused);
    first_bias_.resize(fused);
    Eigen::Matrix<double, 1, Eigen::Dynamic> output_bias = Eigen::Matrix<double, 1, Eigen::Dynamic>::Zero(a);
    hidden_.assign(static_cast<std::size_t>(depth), {});
    hidden_back_.assign(static_cast<std::size_t>(depth), {});
    first_actions_.assign(active_.size(), {});
    first_observations_.assign(active_.size(), {});
    output_.assign(active_.size(), {});
    for (std::size_t m = 0; m < active_.size(); ++m) {
      const Index i = active_[m];
      const WeightMap<Scalar> w0 = weightOf(i, 0);
      actions.middleRows(block(m), W) = w0.leftCols(a);
      embedding.middleRows(block(m), W) = w0.middleCols(a, e);
      first_actions_[m].pack(w0.leftCols(a));
      first_observations_[m].pack(w0.rightCols(o));
      first_bias_.segment(block(m), W) = biasOf(i, 0).transpose();
      for (Index l = 1; l < depth; ++l) {
        hidden_[static_cast<std::size_t>(l)].emplace_back(weightOf(i, l));
        if constexpr (kDifferentiable)
          hidden_back_[static_cast<std::size_t>(l)].emplace_back(weightOf(i, l).transpose());
      }
      output.middleCols(block(m), W) = Scalar(weights_[i]) * weightOf(i, depth);
      output_[m].pack(output.middleCols(block(m), W));
      output_bias += weights_[i] * biasOf(i, depth).template cast<double>();
    }
    if constexpr (kDifferentiable) {
      first_actions_back_.pack(actions.transpose());
      output_back_.pack(output.transpose());
    }
    first_embedding_.pack(embedding);
    output_bias_ = output_bias.template cast<Scalar>();
    packing_ = next_packing_.fetch_add(1);
  }

  void prepare(Workspace& ws, Index rows, bool with_sigmoid) const {
    const auto depth = static_cast<std::size_t>(architecture_.depth);
    const Index fused = fusedWidth();
    if (with_sigmoid) {  // predictNoise keeps its activations in ws.scratch
      ws.hidden.resize(depth);
      for (auto& h : ws.hidden) growBatch(h, rows, fused);
      ws.sigmoid.resize(depth);
      for (auto& s : ws.sigmoid) growBatch(s, rows, fused);
      for (auto& b : ws.back) growBatch(b, rows, fused);
    }
    if (ws.packing != packing_) {
      ws.step_ready.assign(ws.step_ready.size(), 0);
      ws.observations.resize(0, observationDim());
      ws.packing = packing_;
    }
  }

  // ws.step_bias row t = b0(t), computed the first time this workspace meets t for this packing;
  // steps from kCachedSteps on are folded at every call (a table up to any int would not fit).
  const Scalar* stepBias(int t, Workspace& ws) const {
    const auto fold = [&](Scalar* out) {
      ws.embedding.resize(architecture_.time_embedding);
      sinusoidalTimeEmbedding(static_cast<double>(t), ws.embedding);
      packedProduct(
          std::array{PackedOperand<Scalar, Stored>{ws.embedding.data(), ws.embedding.size(), &first_embedding_}}, 1,
          first_bias_.data(), out, fusedWidth());
    };
    if (t >= kCachedSteps) {
      ws.uncached_bias.resize(fusedWidth());
      fold(ws.uncached_bias.data());
      return ws.uncached_bias.data();
    }
    const auto step = static_cast<std::size_t>(t);
    if (step >= ws.step_ready.size() || !ws.step_ready[step] || ws.step_bias.cols() != fusedWidth()) {
      if (ws.step_bias.cols() != fusedWidth()) {
        ws.step_bias.resize(0, fusedWidth());
        ws.step_ready.assign(ws.step_ready.size(), 0);
      }
      if (step >= ws.step_ready.size()) ws.step_ready.resize(step + 1, 0);
      if (ws.step_bias.rows() <= t) ws.step_bias.conservativeResize(t + 1, fusedWidth());
      fold(ws.step_bias.row(t).data());
      ws.step_ready[step] = 1;
    }
    return ws.step_bias.row(t).data();
  }

  // Whether ws holds the observation term of exactly these observations.
  bool observationTermCurrent(const ConstBatchRef<Scalar>& obs, const Workspace& ws) const {
    if (ws.observations.rows() != obs.rows() || ws.observations.cols() != obs.cols()) return false;
    for (Index r = 0; r < obs.rows(); ++r)
      if (std::memcmp(ws.observations.row(r).data(), obs.row(r).data(), sizeof(Scalar) * obs.cols()) != 0) return false;
    return true;
  }

  // Whether ws's observation term must be computed afresh for obs; if so, keeps obs and sizes the
  // term.
  bool refreshObservations(const ConstBatchRef<Scalar>& obs, Workspace& ws) const {
    if (observationDim() == 0 || observationTermCurrent(obs, ws)) return false;
    ws.observations = obs;
    growBatch(ws.observation_term, obs.rows(), fusedWidth());
    return true;
  }

  // Member m's block of the first layer's pre-activation for rows [r0, r0 + n): into h (n x W).
  template <class H>
  void firstLayer(std::size_t m, const ConstBatchRef<Scalar>& a_t, const ConstBatchRef<Scalar>& obs, bool fresh_obs,
                  const Scalar* bias, Index r0, Index n, Workspace& ws, H& h) const {
    const auto actions = std::array{packedOperand(a_t.middleRows(r0, n), first_actions_[m])};
    const Scalar* member_bias = bias + block(m);
    if (observationDim() == 0) {
      packedProduct(actions, n, member_bias, h.data(), h.outerStride());
      return;
    }
    auto term = ws.observation_term.middleRows(r0, n).middleCols(block(m), width());
    if (fresh_obs) packedMultiply(obs.middleRows(r0, n), first_observations_[m], nullptr, term);
    packedProductOnto(term.data(), term.outerStride(), actions, n, member_bias, h.data(), h.outerStride());
  }

  // noiseVjp's forward pass, by row chunk: leaves every h_l and its sigmoid, M W wide, then runs
  // body(r0, n) on the chunk.
  template <class Body>
  void forEachHiddenChunk(const ConstBatchRef<Scalar>& a_t, int t, const ConstBatchRef<Scalar>& obs, Workspace& ws,
                          Body&& body) const {
    prepare(ws, a_t.rows(), true);
    const Scalar* bias = stepBias(t, ws);
    const bool fresh_obs = refreshObservations(obs, ws);
    const Index depth = architecture_.depth;
    forEachRowChunk(RowChunks::of(a_t.rows(), kRowsPerChunk), [&](Index, Index r0, Index n, int) {
      auto first = ws.hidden[0].middleRows(r0, n);
      for (std::size_t m = 0; m < active_.size(); ++m) {
        auto h = first.middleCols(block(m), width());
        firstLayer(m, a_t, obs, fresh_obs, bias, r0, n, ws, h);
      }
      silu<Scalar>(first, first, ws.sigmoid[0].middleRows(r0, n));
      for (Index l = 1; l < depth; ++l) {
        const auto idx = static_cast<std::size_t>(l);
        auto h = ws.hidden[idx].middleRows(r0, n);
        for (std::size_t m = 0; m < active_.size(); ++m) {
          auto to = h.middleCols(block(m), width());
          packedMultiply(ws.hidden[idx - 1].middleRows(r0, n).middleCols(block(m), width()), hidden_[idx][m],
                         biasOf(active_[m], l).data(), to);
        }
        silu<Scalar>(h, h, ws.sigmoid[idx].middleRows(r0, n));
      }
      body(r0, n);
    });
  }

  MlpArchitecture architecture_;
  std::vector<Vector<Scalar>> parameters_;  // every member's, in MlpDenoiser's layout
  std::vector<LinearLayer> layers_;
  Eigen::VectorXd weights_;
  std::vector<Index> active_;
  std::vector<Weights> first_actions_, first_observations_, output_;  // [m]: per active member
  Weights first_embedding_, first_actions_back_, output_back_;        // all active members, M W
  std::vector<std::vector<Weights>> hidden_, hidden_back_;            // [l][m], l in [1, depth)
  Vector<Scalar> first_bias_;                                         // the b0_i side by side
  Eigen::Matrix<Scalar, 1, Eigen::Dynamic> output_bias_;              // sum_i w_i bout_i
  std::uint64_t packing_ = 0;
  static inline std::atomic<std::uint64_t> next_packing_{1};
};

static_assert(DifferentiableScoreModel<FusedMlpComposition<float>>);
static_assert(DifferentiableScoreModel<FusedMlpComposition<float, Eigen::half>>);
static_assert(DifferentiableScoreModel<FusedMlpComposition<double>>);
static_assert(ScoreModel<FusedMlpComposition<float, Eigen::bfloat16>> &&
              !DifferentiableScoreModel<FusedMlpComposition<float, Eigen::bfloat16>>);

}  // namespace dse
