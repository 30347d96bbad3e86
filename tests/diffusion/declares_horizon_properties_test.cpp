// dse/testing/declares_horizon_properties.hpp on dse's models that declare a horizon (the DiT, the
// conv U-Net, DiffusionPolicy with the identity and with a DCT basis), and the suite failing on
// models broken on purpose.
#include "dse/testing/declares_horizon_properties.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <string>

#include "dse/data/normalizer.hpp"
#include "dse/data/temporal_basis.hpp"
#include "dse/models/conv_unet_denoiser.hpp"
#include "dse/models/diffusion_policy.hpp"
#include "dse/models/dit_denoiser.hpp"
#include "dse/models/mlp_denoiser.hpp"

namespace {

using dse::ConstBatchRef;
using dse::Index;
using ::testing::HasSubstr;

// A zero-noise model of `action_dim` columns that declares `horizon` waypoints and, optionally, a
// basis and a normaliser.
struct DeclaringModel {
  using Scalar = double;
  Index action_dim = 12;
  Index declared = 4;
  dse::TemporalBasis temporal_basis{};
  dse::Normalizer joint_normalizer{};
  bool horizon_varies = false;
  mutable Index calls = 0;

  [[nodiscard]] Index actionDim() const { return action_dim; }
  [[nodiscard]] Index observationDim() const { return 0; }
  [[nodiscard]] Index horizon() const { return declared + (horizon_varies ? calls++ : 0); }
  [[nodiscard]] const dse::TemporalBasis* declaredBasis() const {
    return temporal_basis.empty() ? nullptr : &temporal_basis;
  }
  [[nodiscard]] const dse::Normalizer* declaredNormalizer() const {
    return joint_normalizer.dim() == 0 ? nullptr : &joint_normalizer;
  }
  void predictNoise(ConstBatchRef<double>, int, ConstBatchRef<double>, dse::BatchRef<double> eps) const {
    eps.setZero();
  }
};
static_assert(dse::DeclaresHorizon<DeclaringModel> && dse::ScoreModel<DeclaringModel>);

TEST(DeclaresHorizonProperties, HoldForTheDitTheUnetAndPolicies) {
  const dse::DitDenoiser<double> dit(dse::DitArchitecture{8, 3, 3, 8, 1, 2, 2, 4});
  EXPECT_TRUE(dse::testing::declaresHorizonPropertiesHold(dit));
  const dse::ConvUnetDenoiser<float> unet(dse::ConvUnetArchitecture{16, 7, 7, 8, 2, 3, 2, 4});
  EXPECT_TRUE(dse::testing::declaresHorizonPropertiesHold(unet));
  const dse::DiffusionPolicy<dse::DitDenoiser<double>> dit_policy(dit, dse::BetaSchedule::cosine(50),
                                                                  dse::Normalizer::identity(3), 8, 3);
  EXPECT_TRUE(dse::testing::declaresHorizonPropertiesHold(dit_policy));
  // 32 waypoints in 6 DCT coefficients per joint: the MLP sees 6 * 2 columns.
  dse::Rng rng(1);
  const dse::MlpDenoiser<double> mlp(dse::MlpArchitecture{12, 2, 16, 2, 8}, rng);
  const dse::DiffusionPolicy<dse::MlpDenoiser<double>> dct_policy(
      mlp, dse::BetaSchedule::cosine(50), dse::Normalizer::identity(2), 32, 2, dse::TemporalBasis::dct(32, 6));
  EXPECT_TRUE(dse::testing::declaresHorizonPropertiesHold(dct_policy));
  EXPECT_TRUE(dse::testing::declaresHorizonPropertiesHold(DeclaringModel{}));
}

TEST(DeclaresHorizonProperties, FailOnBrokenModels) {
  const auto check = [](const DeclaringModel& m, const char* expected) {
    const auto r = dse::testing::declaresHorizonPropertiesHold(m);
    EXPECT_FALSE(r) << expected;
    EXPECT_THAT(std::string(r.message()), HasSubstr(expected));
  };
  check({.declared = 0}, "horizon() is 0, expected >= 1");
  check({.horizon_varies = true}, "horizon() is 4, then 5");
  check({.declared = 5}, "actionDim() 12 is not a whole number >= 1 of entries per waypoint for 5 waypoints");
  check({.declared = 24}, "actionDim() 12 is not a whole number >= 1 of entries per waypoint for 24 waypoints");
  check({.temporal_basis = dse::TemporalBasis::dct(8, 4)}, "the declared basis is of 8 waypoints, horizon() is 4");
  check({.action_dim = 10, .declared = 16, .temporal_basis = dse::TemporalBasis::dct(16, 4)},
        "of entries per coefficient for 4 coefficients");
  check({.joint_normalizer = dse::Normalizer::identity(4)}, "the declared normaliser has 4 entries for 3 joints");
}

}  // namespace
