#pragma once
// MMD-FK of composed samples as a function of the composition weights: the objective of DSE's
// weight search (paper §III-D, Algorithm 1).
//
//   f(w) = MMD^2_u( FK(denormalise(decode(sample(sum_i w_i eps_i, tape, obs)))), FK(demos) )
//
// where decode maps the members' actions, coefficients in their common TemporalBasis, to normalised
// waypoints (dse/data/temporal_basis.hpp; the identity by default).
//
// The sample set is drawn with a fixed NoiseTape (common random numbers), so f is a deterministic,
// piecewise-smooth function of w: smooth without x0-clipping, and with it smooth between the
// weights at which a clipped coordinate changes side. f is defined for any real weights (the sum
// is taken as written); the search keeps w on the simplex.
//
// The exact gradient is one reverse-mode (adjoint) pass back through the sampling chain, for
// dL/dx_{k+1} = g:
//   (g_x, g_eps) = denoisingStepVjp(step_k, x_k, eps_k, g)
//   df/dw_i     += <g_eps, eps_i(x_k)>
//   g           <- g_x + sum_i w_i noiseVjp_i(x_k, g_eps)
// seeded by back-propagating MMD^2_u through the FK features (the control points' Jacobians), the
// normaliser and the basis (decodeTranspose). Its cost is one forward evaluation of all N+1
// members plus one VJP per member with a non-zero weight per step: a small constant times f,
// whatever N is (df/dw_i needs eps_i even where w_i = 0, so gradients evaluate every member).
// Members that linearize (dse/diffusion/linearizing_score_model.hpp; the MLP does) keep what their
// VJP needs during the forward pass, so the VJP does not run the forward pass again (about a third
// of the gradient's cost). It needs every member to be differentiable
// (AnyScoreModel::isDifferentiable) and the chain to give Jacobians; otherwise
// centralDifferenceGradient costs 2(N+1) evaluations of f.
//
// The forward pass is dse::Sampler on a DynamicComposition of the members (one sampling loop in
// the library), with a trace that keeps every state and every member's eps. Rows (samples) are
// independent through the whole chain, so the backward pass runs on the sampler's row chunks
// (SamplerOptions), each with its own member workspaces; per-chunk weight gradients are summed in
// chunk order. Values and gradients are bit-identical for any thread count, and with or without
// the linearizations. Buffers are sized on the first evaluation and reused; the trace holds
// (K + 1) states and K * (N + 1) member noises per row, and the members' linearizations (for the
// MLP K * (N + 1) * depth * width scalars per row; ComposedSamplingSetup::linearize_members).
//
// Thread-safety: evaluation mutates the objective's buffers: one objective per thread.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/data/normalizer.hpp"
#include "dse/data/temporal_basis.hpp"
#include "dse/diffusion/any_score_model.hpp"
#include "dse/diffusion/composition.hpp"
#include "dse/diffusion/noise_tape.hpp"
#include "dse/diffusion/sampler.hpp"
#include "dse/diffusion/sampling_plan.hpp"
#include "dse/error.hpp"
#include "dse/kinematics/kinematic_chain.hpp"
#include "dse/mmd/fk_features.hpp"
#include "dse/mmd/grouped_mmd.hpp"
#include "dse/mmd/kernel.hpp"
#include "dse/mmd/mmd.hpp"
#include "dse/row_chunks.hpp"
#include "dse/thread_pool.hpp"

namespace dse {

// What the objective samples: the members (all of one action/observation shape), how, and where.
template <class Scalar>
struct ComposedSamplingSetup {
  std::vector<AnyScoreModel<Scalar>> members;  // the N+1 (DSE) or N (vanilla) policies
  SamplingPlan plan;                           // shared by all members
  Normalizer normalizer;                       // normalised waypoints -> joint positions, per joint
  Index horizon = 0;                           // waypoints per trajectory
  TemporalBasis basis;                         // of the members' actions; empty: the identity
  Batch<Scalar> observations;                  // normalised, one row per sample (B rows)
  std::uint64_t seed = 0;                      // of the noise tape
  SamplerOptions sampler{};                    // row chunks and pool
  // Keep the members' linearizations for the exact gradient (SamplerTrace): its reverse pass then
  // skips the members' forward passes, at the memory the models state (the MLP: depth x width
  // scalars per row, member and step). Off: the reverse pass runs each forward pass again.
  bool linearize_members = true;
};

// Metric: what scores the samples' FK features, MmdFkObjective<Kern> (against one target set) or
// GroupedMmdFkObjective<Kern> (groups of rows, each against its own target: the held-out search).
template <class Scalar, KinematicChain Chain, Kernel Kern, class Metric = MmdFkObjective<Kern>>
requires std::same_as<typename Chain::Scalar, double>
class ComposedMmdObjective {
 public:
  // Throws InvalidArgument / DimensionMismatch if the members disagree on shapes, the basis is not
  // of the horizon, the action dimension is not K * chain.dof() for the basis' K coefficients, the
  // normaliser is not per joint of the chain, the normaliser or the basis is not the one a member
  // declares (dse/diffusion/score_model_arguments.hpp), the observations do not match the members,
  // or the plan is invalid. The chain must outlive this.
  ComposedMmdObjective(ComposedSamplingSetup<Scalar> setup, const Chain& chain, Metric mmd)
      : setup_(std::move(setup)),
        chain_(&chain),
        mmd_(std::move(mmd)),
        composition_(checkedComposition(setup_)),
        tape_(setup_.plan, checkedRows(setup_.observations), checkedCols(setup_, composition_, chain), setup_.seed),
        sampler_(setup_.plan, SamplerOptions{setup_.sampler.rows_per_chunk, setup_.sampler.max_chunks, nullptr}),
        fk_workspace_(chain) {
    if constexpr (requires { mmd_.numRows(); })
      if (mmd_.numRows() != tape_.rows())
        throw DimensionMismatch(formatMessage("ComposedMmdObjective: the metric scores ", mmd_.numRows(),
                                              " samples, the observations have ", tape_.rows(), " rows"));
    exact_gradient_ = DifferentiableKinematicChain<Chain> && composition_.isDifferentiable();
    trace_.record_member_noise = exact_gradient_;
    trace_.record_member_linearizations = exact_gradient_ && setup_.linearize_members;
  }

  [[nodiscard]] Index numWeights() const { return static_cast<Index>(setup_.members.size()); }
  [[nodiscard]] Index numSamples() const { return tape_.rows(); }
  [[nodiscard]] bool hasExactGradient() const { return exact_gradient_; }
  [[nodiscard]] const ComposedSamplingSetup<Scalar>& setup() const { return setup_; }
  // The pool evaluations run on, members, FK and MMD included (nullptr: dse::currentThreadPool()
  // at each call); results do not depend on it.
  void setPool(ThreadPool* pool) { setup_.sampler.pool = pool; }
  // Evaluations of f so far (a gradient counts as one, a central difference as 2(N+1)).
  [[nodiscard]] long numEvaluations() const { return evaluations_; }

  // f(w). Throws DimensionMismatch for a wrong number of weights, InvalidArgument for non-finite
  // ones, NumericalError for non-finite samples; member exceptions pass through.
  double value(const Eigen::VectorXd& weights) { return evaluate(weights, nullptr); }

  // f(w) and its exact gradient (N+1 entries). Throws as value(), and InvalidArgument when
  // hasExactGradient() is false.
  double valueAndGradient(const Eigen::VectorXd& weights, Eigen::VectorXd& gradient) {
    if (!exact_gradient_)
      throw InvalidArgument(
          "ComposedMmdObjective::valueAndGradient: a member or the chain has no derivatives; use "
          "centralDifferenceGradient (dse/search/weight_objective.hpp)");
    gradient.resize(numWeights());
    return evaluate(weights, &gradient);
  }

  // The composed samples of the last evaluation, in joint space: B x horizon * dof.
  [[nodiscard]] const Batch<double>& lastSamples() const { return joints_; }

 private:
  struct Chunk {
    typename DynamicComposition<Scalar>::Workspace workspace;
    Batch<Scalar> g, g_x, g_eps, vjp;
    Eigen::VectorXd weight_gradient;
  };

  static DynamicComposition<Scalar> checkedComposition(const ComposedSamplingSetup<Scalar>& s) {
    validatePlan(s.plan);
    if (s.members.empty()) throw InvalidArgument("ComposedMmdObjective: no members");
    const auto n = static_cast<Index>(s.members.size());
    return DynamicComposition<Scalar>(s.members, Eigen::VectorXd::Constant(n, 1.0 / static_cast<double>(n)));
  }
  static Index checkedRows(const Batch<Scalar>& observations) {
    if (observations.rows() < 2)
      throw InvalidArgument(formatMessage("ComposedMmdObjective: MMD^2_u needs >= 2 samples, the observations have ",
                                          observations.rows(), " rows"));
    return observations.rows();
  }
  static Index checkedCols(ComposedSamplingSetup<Scalar>& s, const DynamicComposition<Scalar>& members,
                           const Chain& chain) {
    const char* who = "ComposedMmdObjective";
    const Index action = members.actionDim(), obs = members.observationDim();
    if (s.horizon < 1) throw DimensionMismatch(formatMessage(who, ": horizon = ", s.horizon, " must be >= 1"));
    if (s.basis.empty()) s.basis = TemporalBasis::identity(s.horizon);
    if (s.basis.horizon() != s.horizon)
      throw DimensionMismatch(
          formatMessage(who, ": the basis (", s.basis.describe(), ") is not of horizon ", s.horizon));
    if (action != s.basis.numCoefficients() * chain.dof())
      throw DimensionMismatch(formatMessage(who, ": action dimension ", action, " is not ", s.basis.numCoefficients(),
                                            " coefficients (", s.basis.describe(), ") x dof ", chain.dof()));
    if (s.normalizer.dim() != chain.dof())
      throw DimensionMismatch(formatMessage(who, ": the normaliser has dimension ", s.normalizer.dim(), ", the chain ",
                                            chain.dof(), " joints"));
    // The samples are denormalised with s.normalizer: a member trained in other units would be
    // composed and read wrongly.
    for (Index i = 0; i < members.numMembers(); ++i) {
      if (const Normalizer* declared = members.member(i).declaredNormalizer())
        s.normalizer.requireSame(*declared, formatMessage(who, ": the setup and member ", i));
      if (const TemporalBasis* declared = members.member(i).declaredBasis())
        s.basis.requireSame(*declared, formatMessage(who, ": the setup and member ", i));
    }
    if (s.observations.cols() != obs)
      throw DimensionMismatch(
          formatMessage(who, ": observations have ", s.observations.cols(), " columns, the members take ", obs));
    return action;
  }

  // The reverse pass through the trace for row chunk c, rows [begin, begin + n), seeded by
  // grad_samples_.
  void backward(Chunk& ch, Index c, Index begin, Index n, const Eigen::VectorXd& w) {
    const Index N = numWeights(), D = tape_.cols();
    const auto obs = setup_.observations.middleRows(begin, n);
    ch.g.resize(n, D), ch.g_x.resize(n, D), ch.g_eps.resize(n, D), ch.vjp.resize(n, D);
    ch.weight_gradient.setZero(N);
    ch.g = grad_samples_.middleRows(begin, n);
    for (Index k = setup_.plan.numSteps() - 1; k >= 0; --k) {
      const auto ks = static_cast<std::size_t>(k);
      const DenoisingStep& step = setup_.plan.steps[ks];
      const auto x = trace_.states[ks].middleRows(begin, n);
      denoisingStepVjp<Scalar>(step, setup_.plan.clip, x, trace_.noise[ks].middleRows(begin, n), ch.g, ch.g_x,
                               ch.g_eps);
      for (Index i = 0; i < N; ++i) {
        const auto& eps_i = trace_.member_noise[ks * static_cast<std::size_t>(N) + static_cast<std::size_t>(i)];
        ch.weight_gradient[i] +=
            (ch.g_eps.template cast<double>().cwiseProduct(eps_i.middleRows(begin, n).template cast<double>())).sum();
        if (w[i] == 0.0) continue;
        if (trace_.linearization_chunks > 0)
          composition_.memberNoiseVjp(i, trace_.memberLinearization(k, i, c), x, step.t, obs, ch.g_eps, ch.vjp,
                                      ch.workspace);
        else
          composition_.memberNoiseVjp(i, x, step.t, obs, ch.g_eps, ch.vjp, ch.workspace);
        ch.g_x += static_cast<Scalar>(w[i]) * ch.vjp;
      }
      std::swap(ch.g, ch.g_x);
    }
  }

  // MMD^2_u of samples_ and, with a gradient, grad_samples_ = d f / d samples_ (model space).
  double metric(bool gradient) {
    const Index B = samples_.rows(), n = chain_->dof(), H = setup_.horizon;
    coefficients_ = samples_.template cast<double>();
    joints_.resize(B, H * n);
    setup_.basis.template decode<double>(coefficients_, joints_);
    setup_.normalizer.template denormalize<double>(joints_);
    computeFkFeatures(*chain_, joints_, H, features_, fk_workspace_);
    if (!gradient) return mmd_.value(features_.positions, mmd_workspace_);
    grad_features_.resize(features_.positions.rows(), features_.positions.cols());
    const double f = mmd_.valueAndGradient(features_.positions, grad_features_, mmd_workspace_);
    if constexpr (DifferentiableKinematicChain<Chain>) {
      // Features -> joints through the control points' Jacobians, then joints -> model space.
      pullBackFkGradient(*chain_, joints_, H, grad_features_, grad_joints_, fk_workspace_);
      const Eigen::VectorXd& scale = setup_.normalizer.scale();
      for (Index r = 0; r < B; ++r)
        for (Index k = 0; k < H; ++k) grad_joints_.row(r).segment(k * n, n).array() *= scale.transpose().array();
      grad_coefficients_.resize(B, samples_.cols());
      setup_.basis.template decodeTranspose<double>(grad_joints_, grad_coefficients_);
      grad_samples_ = grad_coefficients_.template cast<Scalar>();
    }
    return f;
  }

  double evaluate(const Eigen::VectorXd& w, Eigen::VectorXd* gradient) {
    if (w.size() != numWeights())
      throw DimensionMismatch(
          formatMessage("ComposedMmdObjective: ", w.size(), " weights for ", numWeights(), " members"));
    if (!w.allFinite())
      throw InvalidArgument(formatMessage("ComposedMmdObjective: weights (", w.transpose(), ") are not finite"));
    composition_.setAnyWeights(w);
    const bool with_gradient = gradient != nullptr;
    samples_.resize(tape_.rows(), tape_.cols());
    const ThreadPoolScope scope(setup_.sampler.pool);  // the members, FK and MMD run on it too
    try {
      sampler_.sample(composition_, tape_, setup_.observations, samples_, with_gradient ? &trace_ : nullptr);
    } catch (const NumericalError& e) {
      throw NumericalError(formatMessage("ComposedMmdObjective: composed samples are not finite at weights (",
                                         w.transpose(), "): ", e.what()));
    }
    ++evaluations_;
    const double f = metric(with_gradient);
    if (!with_gradient) return f;
    const RowChunks row_chunks = setup_.sampler.rowChunks(tape_.rows());
    chunks_.resize(static_cast<std::size_t>(row_chunks.count));
    forEachRowChunk(row_chunks, [&](Index c, Index begin, Index n, int) {
      backward(chunks_[static_cast<std::size_t>(c)], c, begin, n, w);
    });
    gradient->setZero();
    for (const Chunk& ch : chunks_) *gradient += ch.weight_gradient;
    return f;
  }

  ComposedSamplingSetup<Scalar> setup_;
  const Chain* chain_;
  Metric mmd_;
  DynamicComposition<Scalar> composition_;  // the members at the weights of the evaluation
  NoiseTape<Scalar> tape_;
  Sampler<DynamicComposition<Scalar>> sampler_;  // runs on the pool of evaluate()'s scope
  SamplerTrace<Scalar> trace_;                   // with the gradient: every state and every member's eps
  FkFeatureWorkspace<Chain> fk_workspace_;
  typename Metric::Workspace mmd_workspace_;
  bool exact_gradient_ = false;
  long evaluations_ = 0;
  std::vector<Chunk> chunks_;
  Batch<Scalar> samples_, grad_samples_;
  Batch<double> coefficients_, joints_, grad_joints_, grad_coefficients_;
  FkFeatures features_;
  Batch<double> grad_features_;
};

}  // namespace dse
