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
// normaliser and the basis (decodeTranspose). Its cost is one forward evaluation of all N+1 members plus one VJP per member with
// a non-zero weight per step: a small constant times f, whatever N is (df/dw_i needs eps_i even
// where w_i = 0, so gradients evaluate every member). It needs every member to be differentiable
// (AnyScoreModel::isDifferentiable) and the chain to give Jacobians; otherwise
// centralDifferenceGradient costs 2(N+1) evaluations of f.
//
// Rows (samples) are independent through the whole chain, so the batch is split into the
// sampler's row chunks (SamplerOptions), each run forward and backward by one worker with its own
// member workspaces and trace; per-chunk weight gradients are summed in chunk order. Values and
// gradients are bit-identical for any thread count. Buffers are sized on the first evaluation and
// reused; the trace holds (K + 1) states and K * (N + 1) member noises per row.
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
#include "dse/diffusion/noise_tape.hpp"
#include "dse/diffusion/sampler.hpp"
#include "dse/diffusion/sampling_plan.hpp"
#include "dse/error.hpp"
#include "dse/kinematics/kinematic_chain.hpp"
#include "dse/mmd/fk_features.hpp"
#include "dse/mmd/kernel.hpp"
#include "dse/mmd/mmd.hpp"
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
};

template <class Scalar, KinematicChain Chain, Kernel Kern>
  requires std::same_as<typename Chain::Scalar, double>
class ComposedMmdObjective {
 public:
  // Throws InvalidArgument / DimensionMismatch if the members disagree on shapes, the basis is not
  // of the horizon, the action dimension is not K * chain.dof() for the basis' K coefficients, the
  // normaliser is not per joint of the chain, the normaliser or the basis is not the one a member
  // declares (dse/diffusion/score_model_arguments.hpp), the observations do not match the members,
  // or the plan is invalid. The chain must outlive this.
  ComposedMmdObjective(ComposedSamplingSetup<Scalar> setup, const Chain& chain, MmdFkObjective<Kern> mmd)
      : setup_(std::move(setup)),
        chain_(&chain),
        mmd_(std::move(mmd)),
        tape_(checkedPlan(setup_.plan), checkedRows(setup_.observations), checkedCols(setup_, chain), setup_.seed),
        fk_workspace_(chain) {
    exact_gradient_ = DifferentiableKinematicChain<Chain>;
    for (const auto& m : setup_.members) exact_gradient_ = exact_gradient_ && m.isDifferentiable();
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
      throw InvalidArgument("ComposedMmdObjective::valueAndGradient: a member or the chain has no derivatives; use "
                            "centralDifferenceGradient");
    gradient.resize(numWeights());
    return evaluate(weights, &gradient);
  }

  // f(w) and the central-difference gradient, step h per weight: 2(N+1) + 1 evaluations of f.
  double centralDifferenceGradient(const Eigen::VectorXd& weights, Eigen::VectorXd& gradient, double h = 1e-4) {
    if (!(h > 0.0) || !std::isfinite(h))
      throw InvalidArgument(detail::message("ComposedMmdObjective::centralDifferenceGradient: h = ", h, " is not > 0"));
    const double f = value(weights);
    gradient.resize(numWeights());
    Eigen::VectorXd probe = weights;
    for (Index i = 0; i < numWeights(); ++i) {
      probe[i] = weights[i] + h;
      const double up = value(probe);
      probe[i] = weights[i] - h;
      const double down = value(probe);
      probe[i] = weights[i];
      gradient[i] = (up - down) / (2.0 * h);
    }
    return f;
  }

  // The composed samples of the last evaluation, in joint space: B x horizon * dof.
  [[nodiscard]] const Batch<double>& lastSamples() const { return joints_; }

 private:
  struct Chunk {
    Index begin = 0, rows = 0;
    std::vector<typename AnyScoreModel<Scalar>::Workspace> workspaces;  // one per member
    std::vector<Batch<Scalar>> states;       // K + 1 of rows x D (only the first two without a trace)
    std::vector<Batch<Scalar>> member_eps;   // K * (N + 1) of rows x D (trace only)
    std::vector<Batch<Scalar>> composed_eps; // K of rows x D (trace only; one buffer without)
    Batch<Scalar> g, g_x, g_eps, vjp;
    Eigen::VectorXd weight_gradient;
  };

  static const SamplingPlan& checkedPlan(const SamplingPlan& plan) {
    validatePlan(plan);
    return plan;
  }
  static Index checkedRows(const Batch<Scalar>& observations) {
    if (observations.rows() < 2)
      throw InvalidArgument(detail::message("ComposedMmdObjective: MMD^2_u needs >= 2 samples, the observations have ",
                                            observations.rows(), " rows"));
    return observations.rows();
  }
  static Index checkedCols(ComposedSamplingSetup<Scalar>& s, const Chain& chain) {
    const char* who = "ComposedMmdObjective";
    if (s.members.empty()) throw InvalidArgument(detail::message(who, ": no members"));
    const Index action = s.members.front().actionDim(), obs = s.members.front().observationDim();
    for (std::size_t i = 0; i < s.members.size(); ++i)
      if (s.members[i].actionDim() != action || s.members[i].observationDim() != obs)
        throw DimensionMismatch(detail::message(who, ": member ", i, " is ", s.members[i].actionDim(), " -> ",
                                                s.members[i].observationDim(), ", member 0 is ", action, " -> ", obs));
    if (s.horizon < 1)
      throw DimensionMismatch(detail::message(who, ": horizon = ", s.horizon, " must be >= 1"));
    if (s.basis.empty()) s.basis = TemporalBasis::identity(s.horizon);
    if (s.basis.horizon() != s.horizon)
      throw DimensionMismatch(detail::message(who, ": the basis (", s.basis.describe(), ") is not of horizon ",
                                              s.horizon));
    if (action != s.basis.numCoefficients() * chain.dof())
      throw DimensionMismatch(detail::message(who, ": action dimension ", action, " is not ", s.basis.numCoefficients(),
                                              " coefficients (", s.basis.describe(), ") x dof ", chain.dof()));
    if (s.normalizer.dim() != chain.dof())
      throw DimensionMismatch(detail::message(who, ": the normaliser has dimension ", s.normalizer.dim(),
                                              ", the chain ", chain.dof(), " joints"));
    // The samples are denormalised with s.normalizer: a member trained in other units would be
    // composed and read wrongly.
    for (std::size_t i = 0; i < s.members.size(); ++i)
      if (const Normalizer* declared = s.members[i].declaredNormalizer())
        s.normalizer.requireSame(*declared, detail::message(who, ": the setup and member ", i));
    for (std::size_t i = 0; i < s.members.size(); ++i)
      if (const TemporalBasis* declared = s.members[i].declaredBasis())
        s.basis.requireSame(*declared, detail::message(who, ": the setup and member ", i));
    if (s.observations.cols() != obs)
      throw DimensionMismatch(detail::message(who, ": observations have ", s.observations.cols(),
                                              " columns, the members take ", obs));
    return action;
  }

  void prepare(bool trace) {
    const Index B = tape_.rows(), D = tape_.cols(), K = setup_.plan.numSteps();
    const auto N = static_cast<std::size_t>(numWeights());
    const Index num_chunks = setup_.sampler.numChunks(B);
    if (static_cast<Index>(chunks_.size()) != num_chunks) {
      chunks_.clear();
      chunks_.resize(static_cast<std::size_t>(num_chunks));
    }
    for (Index c = 0; c < num_chunks; ++c) {
      Chunk& ch = chunks_[static_cast<std::size_t>(c)];
      ch.begin = setup_.sampler.chunkBegin(B, c);
      ch.rows = setup_.sampler.chunkBegin(B, c + 1) - ch.begin;
      ch.workspaces.resize(N);
      const std::size_t states = trace ? static_cast<std::size_t>(K + 1) : 2;
      if (ch.states.size() < states) ch.states.resize(states);
      for (auto& s : ch.states) s.resize(ch.rows, D);
      if (trace) {
        ch.member_eps.resize(static_cast<std::size_t>(K) * N);
        ch.composed_eps.resize(static_cast<std::size_t>(K));
        for (auto& e : ch.member_eps) e.resize(ch.rows, D);
      } else if (ch.composed_eps.empty()) {
        ch.composed_eps.resize(1);
      }
      if (ch.member_eps.size() < N) ch.member_eps.resize(N);
      for (std::size_t i = 0; i < N; ++i) ch.member_eps[i].resize(ch.rows, D);
      for (auto& e : ch.composed_eps) e.resize(ch.rows, D);
      ch.g.resize(ch.rows, D), ch.g_x.resize(ch.rows, D), ch.g_eps.resize(ch.rows, D), ch.vjp.resize(ch.rows, D);
    }
    samples_.resize(B, D);
  }

  void forward(Chunk& ch, const Eigen::VectorXd& w, bool trace) {
    const auto N = static_cast<std::size_t>(numWeights());
    const auto obs = setup_.observations.middleRows(ch.begin, ch.rows);
    const Batch<Scalar> no_noise;
    ch.states[0] = tape_.initial().middleRows(ch.begin, ch.rows);
    for (Index k = 0; k < setup_.plan.numSteps(); ++k) {
      const DenoisingStep& step = setup_.plan.steps[static_cast<std::size_t>(k)];
      Batch<Scalar>& x = ch.states[trace ? static_cast<std::size_t>(k) : 0];
      Batch<Scalar>& x_next = ch.states[trace ? static_cast<std::size_t>(k + 1) : 1];
      Batch<Scalar>& eps = ch.composed_eps[trace ? static_cast<std::size_t>(k) : 0];
      eps.setZero();
      for (std::size_t i = 0; i < N; ++i) {
        if (w[static_cast<Index>(i)] == 0.0 && !trace) continue;  // a weight-0 member only matters to df/dw
        Batch<Scalar>& e = ch.member_eps[trace ? static_cast<std::size_t>(k) * N + i : i];
        setup_.members[i].predictNoise(x, step.t, obs, e, ch.workspaces[i]);
        if (w[static_cast<Index>(i)] != 0.0) eps += static_cast<Scalar>(w[static_cast<Index>(i)]) * e;
      }
      if (tape_.hasStepNoise(k))
        applyDenoisingStep<Scalar>(step, setup_.plan.clip, x, eps, tape_.stepNoise(k).middleRows(ch.begin, ch.rows),
                                   x_next);
      else
        applyDenoisingStep<Scalar>(step, setup_.plan.clip, x, eps, no_noise, x_next);
      if (!trace) std::swap(ch.states[0], ch.states[1]);
    }
    samples_.middleRows(ch.begin, ch.rows) = ch.states[trace ? static_cast<std::size_t>(setup_.plan.numSteps()) : 0];
  }

  void backward(Chunk& ch, const Eigen::VectorXd& w) {
    const auto N = static_cast<std::size_t>(numWeights());
    const auto obs = setup_.observations.middleRows(ch.begin, ch.rows);
    ch.weight_gradient.setZero(numWeights());
    ch.g = grad_samples_.middleRows(ch.begin, ch.rows);
    for (Index k = setup_.plan.numSteps() - 1; k >= 0; --k) {
      const auto ks = static_cast<std::size_t>(k);
      const DenoisingStep& step = setup_.plan.steps[ks];
      denoisingStepVjp<Scalar>(step, setup_.plan.clip, ch.states[ks], ch.composed_eps[ks], ch.g, ch.g_x, ch.g_eps);
      for (std::size_t i = 0; i < N; ++i) {
        const auto wi = static_cast<Index>(i);
        ch.weight_gradient[wi] +=
            (ch.g_eps.template cast<double>().cwiseProduct(ch.member_eps[ks * N + i].template cast<double>())).sum();
        if (w[wi] == 0.0) continue;
        setup_.members[i].noiseVjp(ch.states[ks], step.t, obs, ch.g_eps, ch.vjp, ch.workspaces[i]);
        ch.g_x += static_cast<Scalar>(w[wi]) * ch.vjp;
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
      ThreadPool& pool = currentThreadPool();
      const Index M = chain_->numControlPoints();
      if (static_cast<int>(jacobian_workers_.size()) < pool.numThreads())
        for (int i = static_cast<int>(jacobian_workers_.size()); i < pool.numThreads(); ++i)
          jacobian_workers_.push_back({chain_->makeData(), Eigen::MatrixXd(3 * M, n), Eigen::VectorXd(n),
                                       Eigen::VectorXd(3 * M), Eigen::VectorXd(n)});
      grad_joints_.resize(B, H * n);
      const Eigen::VectorXd& scale = setup_.normalizer.scale();
      pool.parallelFor(B, [&](Index r, int worker) {
        JacobianWorker& jw = jacobian_workers_[static_cast<std::size_t>(worker)];
        for (Index k = 0; k < H; ++k) {
          jw.q = joints_.row(r).segment(k * n, n).transpose();
          chain_->controlPointJacobians(jw.data, jw.q, jw.jacobian);
          for (Index m = 0; m < M; ++m) jw.cotangent.template segment<3>(3 * m) = grad_features_.row(r).template segment<3>((m * H + k) * 3);
          jw.g_q.noalias() = jw.jacobian.transpose() * jw.cotangent;
          for (Index j = 0; j < n; ++j) grad_joints_(r, k * n + j) = jw.g_q[j] * scale[j];
        }
      });
      grad_coefficients_.resize(B, samples_.cols());
      setup_.basis.template decodeTranspose<double>(grad_joints_, grad_coefficients_);
      grad_samples_ = grad_coefficients_.template cast<Scalar>();
    }
    return f;
  }

  double evaluate(const Eigen::VectorXd& w, Eigen::VectorXd* gradient) {
    if (w.size() != numWeights())
      throw DimensionMismatch(detail::message("ComposedMmdObjective: ", w.size(), " weights for ", numWeights(),
                                              " members"));
    if (!w.allFinite()) throw InvalidArgument(detail::message("ComposedMmdObjective: weights (", w.transpose(),
                                                              ") are not finite"));
    const bool trace = gradient != nullptr;
    prepare(trace);
    const ThreadPoolScope scope(setup_.sampler.pool);  // the members, FK and MMD run on it too
    ThreadPool& pool = currentThreadPool();
    pool.parallelFor(static_cast<Index>(chunks_.size()),
                     [&](Index c, int) { forward(chunks_[static_cast<std::size_t>(c)], w, trace); });
    if (!samples_.allFinite())
      throw NumericalError(detail::message("ComposedMmdObjective: composed samples are not finite at weights (",
                                           w.transpose(), ")"));
    ++evaluations_;
    const double f = metric(trace);
    if (!trace) return f;
    pool.parallelFor(static_cast<Index>(chunks_.size()),
                     [&](Index c, int) { backward(chunks_[static_cast<std::size_t>(c)], w); });
    gradient->setZero();
    for (const Chunk& ch : chunks_) *gradient += ch.weight_gradient;
    return f;
  }

  struct JacobianWorker {
    typename Chain::Data data;
    Eigen::MatrixXd jacobian;
    Eigen::VectorXd q, cotangent, g_q;
  };

  ComposedSamplingSetup<Scalar> setup_;
  const Chain* chain_;
  MmdFkObjective<Kern> mmd_;
  NoiseTape<Scalar> tape_;
  FkFeatureWorkspace<Chain> fk_workspace_;
  typename MmdFkObjective<Kern>::Workspace mmd_workspace_;
  bool exact_gradient_ = false;
  long evaluations_ = 0;
  std::vector<Chunk> chunks_;
  std::vector<JacobianWorker> jacobian_workers_;
  Batch<Scalar> samples_, grad_samples_;
  Batch<double> coefficients_, joints_, grad_joints_, grad_coefficients_;
  FkFeatures features_;
  Batch<double> grad_features_;
};

}  // namespace dse
