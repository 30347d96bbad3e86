// A schedule of the user's own type is kept as that type wherever a schedule is stored (the
// analytic score models, DiffusionPolicy, DdpmTrainer), never copied into a BetaSchedule: its
// alphaBar(t), here a closed form, is what every step uses. A copy would recompute alphaBar as
// the running product of the alphas, which differs in the last bits; the tests check that it
// does, so they would fail on the copying code they replace.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <type_traits>

#include "dse/diffusion/gaussian_score_model.hpp"
#include "dse/diffusion/noise_schedule.hpp"
#include "dse/models/diffusion_policy.hpp"
#include "dse/models/mlp_denoiser.hpp"
#include "dse/persistence/policy_file.hpp"
#include "dse/rng.hpp"
#include "dse/testing/noise_schedule_properties.hpp"
#include "dse/training/ddpm_trainer.hpp"

namespace {

using dse::Batch;
using dse::Index;

// alphaBar(t) = exp(-k ((t + 1) / T)^2) in closed form, so alpha(t) = exp(-k (2t + 1) / T^2).
class GaussianDecaySchedule {
 public:
  explicit GaussianDecaySchedule(int steps, double k = 8.0) : steps_(steps), k_(k) {}
  [[nodiscard]] int numTrainSteps() const { return steps_; }
  [[nodiscard]] double alpha(int t) const { return std::exp(-k_ * (2.0 * t + 1.0) / (double(steps_) * steps_)); }
  [[nodiscard]] double beta(int t) const { return -std::expm1(-k_ * (2.0 * t + 1.0) / (double(steps_) * steps_)); }
  [[nodiscard]] double alphaBar(int t) const {
    const double s = (t + 1.0) / steps_;
    return std::exp(-k_ * s * s);
  }

 private:
  int steps_;
  double k_;
};

constexpr int kSteps = 50;

dse::BetaSchedule copiedAsBetas(const GaussianDecaySchedule& s) {
  std::vector<double> betas;
  for (int t = 0; t < s.numTrainSteps(); ++t) betas.push_back(s.beta(t));
  return dse::BetaSchedule(std::move(betas));
}

TEST(UserSchedule, IsAScheduleWhoseCopyAsBetasDiffersInTheLastBits) {
  const GaussianDecaySchedule s(kSteps);
  EXPECT_TRUE(dse::testing::noiseSchedulePropertiesHold(s));
  const dse::BetaSchedule copy = copiedAsBetas(s);
  int differing = 0;
  for (int t = 0; t < kSteps; ++t) {
    EXPECT_NEAR(copy.alphaBar(t), s.alphaBar(t), 1e-14);
    differing += copy.alphaBar(t) != s.alphaBar(t);
  }
  EXPECT_GT(differing, kSteps / 4);  // what makes the tests below able to fail
}

TEST(UserSchedule, GaussianScoreModelsUseItsAlphaBar) {
  const GaussianDecaySchedule s(kSteps);
  const Eigen::VectorXd mean = Eigen::VectorXd::LinSpaced(3, -0.5, 0.7), variance = Eigen::VectorXd::Constant(3, 0.2);
  const dse::GaussianScoreModel<double, GaussianDecaySchedule> model(s, mean, variance);
  static_assert(std::is_same_v<decltype(model.schedule()), const GaussianDecaySchedule&>);
  const dse::GaussianScoreModel<double> copied(copiedAsBetas(s), mean, variance);
  int differing = 0;
  for (int t = 0; t < kSteps; ++t) {
    EXPECT_TRUE(model.marginalMean(t) == std::sqrt(s.alphaBar(t)) * mean) << t;
    differing += model.marginalMean(t) != copied.marginalMean(t);
  }
  EXPECT_GT(differing, 0);
  Eigen::MatrixXd means(2, 3);
  means << -0.4, 0.1, 0.6, 0.5, -0.2, 0.0;
  const dse::GaussianMixtureScoreModel<double, GaussianDecaySchedule> mixture(s, Eigen::Vector2d(0.3, 0.7), means,
                                                                              Eigen::MatrixXd::Constant(2, 3, 0.1));
  static_assert(std::is_same_v<decltype(mixture.schedule()), const GaussianDecaySchedule&>);
  EXPECT_EQ(mixture.cast<float>().numTrainSteps(), kSteps);
}

TEST(UserSchedule, PolicyAndTrainerKeepItAndThePolicyFileStoresItsBetas) {
  const GaussianDecaySchedule s(kSteps);
  const dse::MlpArchitecture architecture{.action_dim = 6, .observation_dim = 0, .width = 16, .depth = 2};
  dse::Rng init(3);
  dse::MlpDenoiser<double> model(architecture, init), twin = model;
  dse::Rng data_rng(4);
  Batch<double> data(64, 6);
  for (Index i = 0; i < data.size(); ++i) data.data()[i] = data_rng.normal();
  dse::DdpmTrainerOptions o;
  o.steps = 3;
  o.batch_size = 32;
  dse::DdpmTrainer trainer(model, s, data, Batch<double>(64, 0), o);
  static_assert(std::is_same_v<decltype(trainer), dse::DdpmTrainer<dse::MlpDenoiser<double>, GaussianDecaySchedule>>);
  dse::DdpmTrainer copied(twin, copiedAsBetas(s), data, Batch<double>(64, 0), o);
  trainer.train();
  copied.train();
  // The same minibatches and noise; only alphaBar's last bits differ, and they reach the loss.
  EXPECT_TRUE(model.parameters().allFinite());
  EXPECT_NE(model.parameters(), twin.parameters());
  EXPECT_LT((model.parameters() - twin.parameters()).cwiseAbs().maxCoeff(), 1e-9);

  dse::Normalizer normalizer(dse::Normalizer::Kind::kMinMax, Eigen::VectorXd::Zero(2), Eigen::VectorXd::Ones(2));
  const dse::DiffusionPolicy<dse::MlpDenoiser<double>, GaussianDecaySchedule> policy(model, s, normalizer, 3, 2);
  static_assert(std::is_same_v<decltype(policy.schedule()), const GaussianDecaySchedule&>);
  EXPECT_EQ(policy.numTrainSteps(), kSteps);
  const auto path = std::filesystem::temp_directory_path() / "dse_user_schedule_test.dsepol";
  dse::savePolicy(policy, path);
  const dse::DiffusionPolicy<dse::MlpDenoiser<double>> loaded = dse::loadPolicy<dse::MlpDenoiser<double>>(path);
  std::filesystem::remove(path);
  ASSERT_EQ(loaded.numTrainSteps(), kSteps);
  for (int t = 0; t < kSteps; ++t) EXPECT_EQ(loaded.schedule().beta(t), s.beta(t)) << t;
  EXPECT_EQ(loaded.schedule().kind(), dse::BetaSchedule::Kind::kCustom);
  EXPECT_EQ(loaded.model().parameters(), model.parameters());
}

}  // namespace
