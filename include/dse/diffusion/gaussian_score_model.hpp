#pragma once
// Analytic score models: the exact noise predictors of Gaussian and Gaussian-mixture data, for
// tests, examples and users who want a reference that is right at every diffusion step.
//
// Data x_0 ~ N(mu, diag(var)) diffused by the schedule's forward process has the marginal
//   q_t = N(sqrt(abar_t) mu, diag(abar_t var + 1 - abar_t)),
// and the exact noise prediction (Tweedie) is
//   eps*(x_t, t) = -sqrt(1 - abar_t) grad log q_t(x_t) = sqrt(1 - abar_t) (x_t - sqrt(abar_t) mu) / s_t,
//   s_t = abar_t var + 1 - abar_t   (coefficient-wise).
// A mixture sum_k pi_k N(mu_k, diag(var_k)) diffuses component-wise; with the responsibilities
//   r_k(x) = softmax_k(log pi_k + log N(x; sqrt(abar_t) mu_k, diag(s_tk)))   (log-sum-exp stable)
//   u_k(x) = (x - sqrt(abar_t) mu_k) / s_tk,   ubar = sum_k r_k u_k,
// eps*(x, t) = sqrt(1 - abar_t) ubar, and its Jacobian is the symmetric
//   d eps / dx = sqrt(1 - abar_t) (diag(sum_k r_k / s_tk) - sum_k r_k u_k (u_k - ubar)^T).
//
// Both models are DifferentiableScoreModels with exact noiseVjp. They hold the schedule they are
// exact for (any NoiseSchedule, kept as its own type; BetaSchedule by default) and declare its
// numTrainSteps(). observationDim() is configurable (default 0);
// observations are checked for shape and otherwise ignored. Variances may be 0 (a point mass in
// that coordinate): s_t >= 1 - abar_t > 0 keeps every step finite. Calls are const and thread-safe
// (the mixture with one Workspace per thread). Per-step coefficients are tabulated in Scalar at
// construction (T x D for the Gaussian, T x K x D for the mixture).

#include <cmath>
#include <numbers>
#include <utility>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/diffusion/noise_schedule.hpp"
#include "dse/diffusion/score_model.hpp"
#include "dse/diffusion/score_model_arguments.hpp"
#include "dse/error.hpp"
#include "dse/weights.hpp"

namespace dse {

namespace detail {
inline void checkGaussianParameters(const char* who, const Eigen::MatrixXd& means, const Eigen::MatrixXd& variances) {
  if (means.cols() < 1 || means.rows() < 1)
    throw DimensionMismatch(
        formatMessage(who, ": means are ", means.rows(), " x ", means.cols(), ", need at least 1 x 1"));
  if (variances.rows() != means.rows() || variances.cols() != means.cols())
    throw DimensionMismatch(formatMessage(who, ": variances are ", variances.rows(), " x ", variances.cols(),
                                          ", means are ", means.rows(), " x ", means.cols()));
  for (Index k = 0; k < means.rows(); ++k)
    for (Index j = 0; j < means.cols(); ++j) {
      if (!std::isfinite(means(k, j)))
        throw InvalidArgument(formatMessage(who, ": mean (", k, ", ", j, ") = ", means(k, j), " is not finite"));
      if (!(std::isfinite(variances(k, j)) && variances(k, j) >= 0.0))
        throw InvalidArgument(
            formatMessage(who, ": variance (", k, ", ", j, ") = ", variances(k, j), " must be finite and >= 0"));
    }
}
inline Index checkedObservationDim(const char* who, Index observation_dim) {
  if (observation_dim < 0) throw InvalidArgument(formatMessage(who, ": observation_dim = ", observation_dim, " < 0"));
  return observation_dim;
}
}  // namespace detail

template <class Scalar_, NoiseSchedule Schedule = BetaSchedule>
class GaussianScoreModel {
 public:
  using Scalar = Scalar_;

  // Data N(mean, diag(variance)); mean and variance have actionDim entries, variance >= 0.
  // Throws DimensionMismatch / InvalidArgument naming the offending entry.
  GaussianScoreModel(Schedule schedule, Eigen::VectorXd mean, Eigen::VectorXd variance, Index observation_dim = 0)
      : schedule_(std::move(schedule)),
        mean_(std::move(mean)),
        variance_(std::move(variance)),
        observation_dim_(detail::checkedObservationDim("GaussianScoreModel", observation_dim)) {
    detail::checkGaussianParameters("GaussianScoreModel", mean_.transpose(), variance_.transpose());
    const int T = schedule_.numTrainSteps();
    const Index d = mean_.size();
    center_.resize(T, d);
    gain_.resize(T, d);
    precision_.resize(T, d);
    for (int t = 0; t < T; ++t) {
      const double ab = schedule_.alphaBar(t);
      for (Index j = 0; j < d; ++j) {
        center_(t, j) = Scalar(std::sqrt(ab) * mean_[j]);
        gain_(t, j) = Scalar(std::sqrt(1.0 - ab) / (ab * variance_[j] + 1.0 - ab));
        precision_(t, j) = 1.0 / (ab * variance_[j] + 1.0 - ab);
      }
    }
  }

  [[nodiscard]] Index actionDim() const { return mean_.size(); }
  [[nodiscard]] Index observationDim() const { return observation_dim_; }
  [[nodiscard]] int numTrainSteps() const { return schedule_.numTrainSteps(); }
  [[nodiscard]] const Schedule& schedule() const { return schedule_; }
  [[nodiscard]] const Eigen::VectorXd& mean() const { return mean_; }
  [[nodiscard]] const Eigen::VectorXd& variance() const { return variance_; }

  // The marginal q_t: mean sqrt(abar_t) mu and variance abar_t var + 1 - abar_t.
  [[nodiscard]] Eigen::VectorXd marginalMean(int t) const { return std::sqrt(schedule_.alphaBar(t)) * mean_; }
  [[nodiscard]] Eigen::VectorXd marginalVariance(int t) const {
    const double ab = schedule_.alphaBar(t);
    return (ab * variance_.array() + (1.0 - ab)).matrix();
  }

  // eps(i, :) = eps*(a_t(i, :), t); shapes per dse/diffusion/score_model_arguments.hpp.
  void predictNoise(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, BatchRef<Scalar> eps) const {
    detail::checkNoiseCall("GaussianScoreModel::predictNoise", actionDim(), observation_dim_, t, numTrainSteps(), a_t,
                           obs, eps);
    eps.array() = (a_t.array().rowwise() - center_.row(t).array()).rowwise() * gain_.row(t).array();
  }

  // grad(i, :) = cotangent(i, :) d eps / d a_t = cotangent(i, :) * sqrt(1 - abar_t) / s_t (diagonal).
  void noiseVjp(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, ConstBatchRef<Scalar> cotangent,
                BatchRef<Scalar> grad) const {
    detail::checkVjpCall("GaussianScoreModel::noiseVjp", actionDim(), observation_dim_, t, numTrainSteps(), a_t, obs,
                         cotangent, grad);
    grad.array() = cotangent.array().rowwise() * gain_.row(t).array();
  }

  // e(i) = -log q_t(a_t(i, :)) up to a constant = 1/2 sum_j (a_t(i, j) - sqrt(abar_t) mu_j)^2 / s_tj, in double
  // (dse/diffusion/energy_score_model.hpp).
  void energy(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, Eigen::Ref<Eigen::VectorXd> e) const {
    detail::checkEnergyCall("GaussianScoreModel::energy", actionDim(), observation_dim_, t, numTrainSteps(), a_t, obs,
                            e.size());
    for (Index i = 0; i < a_t.rows(); ++i) {
      double sum = 0.0;
      for (Index j = 0; j < a_t.cols(); ++j) {
        const double d = static_cast<double>(a_t(i, j)) - static_cast<double>(center_(t, j));
        sum += d * d * precision_(t, j);
      }
      e[i] = 0.5 * sum;
    }
  }

  template <class NewScalar>
  [[nodiscard]] GaussianScoreModel<NewScalar, Schedule> cast() const {
    return GaussianScoreModel<NewScalar, Schedule>(schedule_, mean_, variance_, observation_dim_);
  }

 private:
  Schedule schedule_;
  Eigen::VectorXd mean_;
  Eigen::VectorXd variance_;
  Index observation_dim_;
  Batch<Scalar> center_;     // T x D: sqrt(abar_t) mu
  Batch<Scalar> gain_;       // T x D: sqrt(1 - abar_t) / s_t
  Batch<double> precision_;  // T x D: 1 / s_t
};

template <class Scalar_, NoiseSchedule Schedule = BetaSchedule>
class GaussianMixtureScoreModel {
 public:
  using Scalar = Scalar_;

  // Scratch for one thread: B x K responsibilities and B x D buffers, grown on first use.
  struct Workspace {
    Batch<Scalar> resp;       // B x K
    Batch<Scalar> proj;       // B x K
    Batch<Scalar> mean_gain;  // B x D: sum_k r_k / s_tk
    Batch<Scalar> ubar;       // B x D
    Batch<Scalar> buffer;     // B x D
    Vector<Scalar> row;       // B
  };

  // weights: K entries, finite, > 0, summing to 1 within kSimplexTolerance; means, variances: K x D (row k
  // is component k), variances >= 0. Throws DimensionMismatch / InvalidArgument naming the entry.
  GaussianMixtureScoreModel(Schedule schedule, Eigen::VectorXd weights, Eigen::MatrixXd means,
                            Eigen::MatrixXd variances, Index observation_dim = 0)
      : schedule_(std::move(schedule)),
        weights_(std::move(weights)),
        means_(std::move(means)),
        variances_(std::move(variances)),
        observation_dim_(detail::checkedObservationDim("GaussianMixtureScoreModel", observation_dim)) {
    constexpr const char* kWho = "GaussianMixtureScoreModel";
    detail::checkGaussianParameters(kWho, means_, variances_);
    if (weights_.size() != means_.rows())
      throw DimensionMismatch(
          formatMessage(kWho, ": ", weights_.size(), " weights for ", means_.rows(), " components"));
    double sum = 0.0;
    for (Index k = 0; k < weights_.size(); ++k) {
      if (!(std::isfinite(weights_[k]) && weights_[k] > 0.0))
        throw InvalidArgument(formatMessage(kWho, ": weights[", k, "] = ", weights_[k], " must be finite and > 0"));
      sum += weights_[k];
    }
    if (std::abs(sum - 1.0) > kSimplexTolerance)
      throw InvalidArgument(formatMessage(kWho, ": weights sum to ", sum, ", not 1"));
    const int T = schedule_.numTrainSteps();
    const Index K = numComponents(), d = actionDim();
    center_.resize(T * K, d);
    inv_var_.resize(T * K, d);
    center_inv_var_.resize(T * K, d);
    log_norm_.resize(T, K);
    gain_.resize(T);
    for (int t = 0; t < T; ++t) {
      const double ab = schedule_.alphaBar(t);
      gain_[t] = Scalar(std::sqrt(1.0 - ab));
      for (Index k = 0; k < K; ++k) {
        double log_det = 0.0;
        for (Index j = 0; j < d; ++j) {
          const double s = ab * variances_(k, j) + 1.0 - ab;
          const double c = std::sqrt(ab) * means_(k, j);
          center_(t * K + k, j) = Scalar(c);
          inv_var_(t * K + k, j) = Scalar(1.0 / s);
          center_inv_var_(t * K + k, j) = Scalar(c / s);
          log_det += std::log(2.0 * std::numbers::pi * s);
        }
        log_norm_(t, k) = Scalar(std::log(weights_[k]) - 0.5 * log_det);
      }
    }
  }

  [[nodiscard]] Index actionDim() const { return means_.cols(); }
  [[nodiscard]] Index observationDim() const { return observation_dim_; }
  [[nodiscard]] Index numComponents() const { return means_.rows(); }
  [[nodiscard]] int numTrainSteps() const { return schedule_.numTrainSteps(); }
  [[nodiscard]] const Schedule& schedule() const { return schedule_; }
  [[nodiscard]] const Eigen::VectorXd& weights() const { return weights_; }
  [[nodiscard]] const Eigen::MatrixXd& means() const { return means_; }
  [[nodiscard]] const Eigen::MatrixXd& variances() const { return variances_; }

  // eps(i, :) = eps*(a_t(i, :), t); shapes per dse/diffusion/score_model_arguments.hpp.
  void predictNoise(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, BatchRef<Scalar> eps,
                    Workspace& ws) const {
    detail::checkNoiseCall("GaussianMixtureScoreModel::predictNoise", actionDim(), observation_dim_, t, numTrainSteps(),
                           a_t, obs, eps);
    meanField(a_t, t, ws);
    eps = gain_[t] * ws.ubar;
  }

  // grad(i, :) = cotangent(i, :) d eps / d a_t with the Jacobian of the header comment:
  //   grad = sqrt(1 - abar_t) (v . sum_k r_k / s_k - sum_k r_k (v . u_k) u_k + (v . ubar) ubar).
  void noiseVjp(ConstBatchRef<Scalar> a_t, int t, ConstBatchRef<Scalar> obs, ConstBatchRef<Scalar> cotangent,
                BatchRef<Scalar> grad, Workspace& ws) const {
    detail::checkVjpCall("GaussianMixtureScoreModel::noiseVjp", actionDim(), observation_dim_, t, numTrainSteps(), a_t,
                         obs, cotangent, grad);
    meanField(a_t, t, ws);
    const Index K = numComponents();
    const auto x = a_t.array();
    const auto v = cotangent.array();
    ws.proj.resize(a_t.rows(), K);
    for (Index k = 0; k < K; ++k) {  // (v . u_k) r_k; the reduction as a matrix-vector product
      ws.buffer.array() = (x.rowwise() - center_.row(t * K + k).array()) * v;
      ws.row.noalias() = ws.buffer * inv_var_.row(t * K + k).transpose();
      ws.proj.col(k) = ws.row;
    }
    ws.proj.array() *= ws.resp.array();
    ws.row = (v * ws.ubar.array()).rowwise().sum().matrix();
    ws.buffer.noalias() = ws.proj * inv_var_.middleRows(t * K, K);
    grad.noalias() = ws.proj * center_inv_var_.middleRows(t * K, K);
    grad.array() = gain_[t] * (v * ws.mean_gain.array() - x * ws.buffer.array() + grad.array() +
                               ws.ubar.array().colwise() * ws.row.array());
  }

  template <class NewScalar>
  [[nodiscard]] GaussianMixtureScoreModel<NewScalar, Schedule> cast() const {
    return GaussianMixtureScoreModel<NewScalar, Schedule>(schedule_, weights_, means_, variances_, observation_dim_);
  }

 private:
  // Fills ws.resp (r_k), ws.mean_gain (sum_k r_k / s_k) and ws.ubar (sum_k r_k u_k) for a_t.
  void meanField(ConstBatchRef<Scalar> a_t, int t, Workspace& ws) const {
    const Index B = a_t.rows(), K = numComponents();
    const auto x = a_t.array();
    ws.resp.resize(B, K);
    ws.buffer.resize(B, a_t.cols());
    for (Index k = 0; k < K; ++k) {  // log pi_k + log N_k; the reduction as a matrix-vector product
      ws.buffer.array() = (x.rowwise() - center_.row(t * K + k).array()).square();
      ws.row.noalias() = ws.buffer * inv_var_.row(t * K + k).transpose();
      ws.resp.col(k).array() = log_norm_(t, k) - Scalar(0.5) * ws.row.array();
    }
    ws.row = ws.resp.rowwise().maxCoeff();
    ws.resp.array() = (ws.resp.array().colwise() - ws.row.array()).exp();
    ws.row = ws.resp.rowwise().sum();
    ws.resp.array().colwise() /= ws.row.array();
    ws.mean_gain.noalias() = ws.resp * inv_var_.middleRows(t * K, K);
    ws.ubar.noalias() = ws.resp * center_inv_var_.middleRows(t * K, K);
    ws.ubar.array() = x * ws.mean_gain.array() - ws.ubar.array();
  }

  Schedule schedule_;
  Eigen::VectorXd weights_;
  Eigen::MatrixXd means_;
  Eigen::MatrixXd variances_;
  Index observation_dim_;
  Batch<Scalar> center_;          // (T K) x D: sqrt(abar_t) mu_k
  Batch<Scalar> inv_var_;         // (T K) x D: 1 / s_tk
  Batch<Scalar> center_inv_var_;  // (T K) x D: sqrt(abar_t) mu_k / s_tk
  Batch<Scalar> log_norm_;        // T x K: log pi_k - 1/2 sum_j log(2 pi s_tkj)
  Vector<Scalar> gain_;           // T: sqrt(1 - abar_t)
};

static_assert(DifferentiableScoreModel<GaussianScoreModel<double>>);
static_assert(DifferentiableScoreModel<GaussianMixtureScoreModel<float>>);

}  // namespace dse
