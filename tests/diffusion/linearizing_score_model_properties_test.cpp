// dse/testing/linearizing_score_model_properties.hpp on dse's LinearizingScoreModels (the MLP, a
// DiffusionPolicy of one, AnyScoreModel over a model that linearizes and one that does not), and
// the suite failing on a model broken on purpose.
#include "dse/testing/linearizing_score_model_properties.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "dse/diffusion/any_score_model.hpp"
#include "dse/diffusion/gaussian_score_model.hpp"
#include "dse/models/diffusion_policy.hpp"
#include "dse/models/mlp_denoiser.hpp"

namespace {

using dse::Batch;
using dse::ConstBatchRef;
using dse::Index;
using ::testing::HasSubstr;
using Mlp = dse::MlpDenoiser<double>;

// eps = g_t tanh(a_t), g_t = 0.5 + 0.01 t; the linearization keeps the slopes g_t (1 - tanh^2).
struct TanhModel {
  using Scalar = double;
  enum class Fault {
    kNone,
    kSlopesFromWorkspace,       // the VJP from lin reads the slopes the workspace last computed
    kRecordingRoundsOtherwise,  // the recording call computes tanh through exp
  };
  struct Workspace {
    Batch<double> slopes;
  };
  struct Linearization {
    Batch<double> slopes;
  };
  Fault fault = Fault::kNone;

  [[nodiscard]] Index actionDim() const { return 3; }
  [[nodiscard]] Index observationDim() const { return 0; }
  static double gain(int t) { return 0.5 + 0.01 * t; }

  void predictNoise(ConstBatchRef<double> a_t, int t, ConstBatchRef<double>, dse::BatchRef<double> eps,
                    Workspace& ws) const {
    eps = gain(t) * a_t.array().tanh().matrix();
    ws.slopes = gain(t) * (1.0 - a_t.array().tanh().square()).matrix();
  }
  void noiseVjp(ConstBatchRef<double> a_t, int t, ConstBatchRef<double> obs, ConstBatchRef<double> cotangent,
                dse::BatchRef<double> grad, Workspace& ws) const {
    Batch<double> eps(a_t.rows(), a_t.cols());
    predictNoise(a_t, t, obs, eps, ws);
    grad = (cotangent.array() * ws.slopes.array()).matrix();
  }
  void predictNoise(ConstBatchRef<double> a_t, int t, ConstBatchRef<double> obs, dse::BatchRef<double> eps,
                    Workspace& ws, Linearization& lin) const {
    predictNoise(a_t, t, obs, eps, ws);
    if (fault == Fault::kRecordingRoundsOtherwise) {
      const auto e = (-2.0 * a_t.array()).exp();
      eps = gain(t) * ((1.0 - e) / (1.0 + e)).matrix();
    }
    lin.slopes = ws.slopes;
  }
  void noiseVjp(const Linearization& lin, ConstBatchRef<double>, int, ConstBatchRef<double>,
                ConstBatchRef<double> cotangent, dse::BatchRef<double> grad, Workspace& ws) const {
    const Batch<double>& slopes = fault == Fault::kSlopesFromWorkspace ? ws.slopes : lin.slopes;
    grad = (cotangent.array() * slopes.array()).matrix();
  }
};
static_assert(dse::LinearizingScoreModel<TanhModel>);

Mlp mlp(std::uint64_t seed, Index observation_dim = 0) {
  dse::Rng rng(seed);
  return Mlp(dse::MlpArchitecture{6, observation_dim, 16, 2, 8}, rng);
}

TEST(LinearizingScoreModelProperties, HoldForTheMlpAndItsPolicy) {
  EXPECT_TRUE(dse::testing::linearizingScoreModelPropertiesHold(mlp(1)));
  EXPECT_TRUE(dse::testing::linearizingScoreModelPropertiesHold(mlp(2, 3), {.batch = 9, .seed = 4}));
  const dse::DiffusionPolicy<Mlp> policy(mlp(3, 3), dse::BetaSchedule::cosine(100), dse::Normalizer::identity(3), 2, 3);
  static_assert(dse::LinearizingScoreModel<dse::DiffusionPolicy<Mlp>>);
  EXPECT_TRUE(dse::testing::linearizingScoreModelPropertiesHold(policy));  // steps 0, 50, 99
}

TEST(LinearizingScoreModelProperties, HoldForAnyScoreModelWhetherOrNotItsModelLinearizes) {
  static_assert(dse::LinearizingScoreModel<dse::AnyScoreModel<double>>);
  const dse::AnyScoreModel<double> erased_mlp(mlp(5));
  EXPECT_TRUE(dse::testing::linearizingScoreModelPropertiesHold(erased_mlp));
  const dse::AnyScoreModel<double> erased_gaussian(dse::GaussianScoreModel<double>(
      dse::BetaSchedule::linear(50), Eigen::Vector3d(0.1, -0.2, 0.3), Eigen::Vector3d(0.5, 0.2, 0.1)));
  EXPECT_TRUE(dse::testing::linearizingScoreModelPropertiesHold(erased_gaussian));
  EXPECT_TRUE(dse::testing::linearizingScoreModelPropertiesHold(TanhModel{}));
}

TEST(LinearizingScoreModelProperties, FailOnBrokenModels) {
  const auto stale =
      dse::testing::linearizingScoreModelPropertiesHold(TanhModel{TanhModel::Fault::kSlopesFromWorkspace});
  EXPECT_FALSE(stale);
  EXPECT_THAT(std::string(stale.message()), HasSubstr("linearizedVjpMatchesVjp"));
  const auto rounds =
      dse::testing::linearizingScoreModelPropertiesHold(TanhModel{TanhModel::Fault::kRecordingRoundsOtherwise});
  EXPECT_FALSE(rounds);
  EXPECT_THAT(std::string(rounds.message()), HasSubstr("linearizedNoiseMatchesNoise"));
}

TEST(LinearizingScoreModelProperties, AThrowingModelIsAFailureNotACrash) {
  // The MLP's VJP throws DimensionMismatch on a cotangent of 3 rows for 4.
  const Mlp model = mlp(6);
  const auto r = dse::testing::linearizedVjpMatchesVjp(model, Batch<double>::Zero(4, 6), 0, Batch<double>(0, 0),
                                                       Batch<double>::Zero(3, 6), Batch<double>::Zero(4, 6), 1);
  EXPECT_FALSE(r);
  EXPECT_THAT(std::string(r.message()), HasSubstr("threw"));
}

}  // namespace
