// dse/testing/linearizing_composition_properties.hpp on dse's compositions (members that linearize,
// the MLP, and members that do not, Gaussians), and the suite failing on a composition broken on
// purpose.
#include "dse/testing/linearizing_composition_properties.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <string>

#include "diffusion/tanh_pair.hpp"
#include "dse/diffusion/composition.hpp"
#include "dse/diffusion/dynamic_composition.hpp"
#include "dse/diffusion/gaussian_score_model.hpp"
#include "dse/models/diffusion_policy.hpp"
#include "dse/models/mlp_denoiser.hpp"

namespace {

using ::testing::HasSubstr;
using Gaussian = dse::GaussianScoreModel<double>;
using Mlp = dse::MlpDenoiser<double>;
using dse::test::TanhPair;

const dse::BetaSchedule& cosine() {
  static const auto s = dse::BetaSchedule::cosine(100);
  return s;
}
Gaussian gaussian() { return {cosine(), Eigen::Vector4d(0.3, -0.2, 0.1, 0.5), Eigen::Vector4d(0.2, 0.3, 0.4, 0.5)}; }
Mlp mlp(std::uint64_t seed) {
  dse::Rng rng(seed);
  return Mlp(dse::MlpArchitecture{4, 0, 16, 2, 8}, rng);
}

TEST(LinearizingCompositionProperties, HoldForCompositions) {
  static_assert(dse::LinearizingComposition<dse::Composition<Mlp, Gaussian>>);
  const dse::Composition<Mlp, Gaussian> pair(Eigen::Vector2d(0.6, 0.4), mlp(1), gaussian());
  EXPECT_TRUE(dse::testing::linearizingCompositionPropertiesHold(pair));
  const dse::DiffusionPolicy<Mlp> policy(mlp(2), cosine(), dse::Normalizer::identity(2), 2, 2);
  const dse::Composition<dse::DiffusionPolicy<Mlp>, Gaussian> with_policy(Eigen::Vector2d(1.0, 0.0), policy,
                                                                          gaussian());
  EXPECT_TRUE(dse::testing::linearizingCompositionPropertiesHold(with_policy, {.batch = 9, .seed = 5}));
  EXPECT_TRUE(dse::testing::linearizingCompositionPropertiesHold(TanhPair{}));
}

TEST(LinearizingCompositionProperties, HoldForDynamicCompositions) {
  static_assert(dse::LinearizingComposition<dse::DynamicComposition<double>>);
  const dse::DynamicComposition<double> dynamic({mlp(3), gaussian(), mlp(4)}, Eigen::Vector3d(0.5, 0.3, 0.2));
  EXPECT_TRUE(dse::testing::linearizingCompositionPropertiesHold(dynamic));
}

TEST(LinearizingCompositionProperties, FailOnBrokenCompositions) {
  const auto other = dse::testing::linearizingCompositionPropertiesHold(TanhPair(TanhPair::Fault::kOtherMembersVjp));
  EXPECT_FALSE(other);
  EXPECT_THAT(std::string(other.message()), HasSubstr("member 0 at t = 0, against central differences"));
  const auto stale = dse::testing::linearizingCompositionPropertiesHold(TanhPair(TanhPair::Fault::kStaleLinearization));
  EXPECT_FALSE(stale);
  EXPECT_THAT(std::string(stale.message()), HasSubstr("linearizedMemberVjpMatchesMemberVjp, member 0"));
  // Noise that moves from call to call: the recording call differs from the plain one.
  const auto drifts = dse::testing::linearizingCompositionPropertiesHold(TanhPair(TanhPair::Fault::kMemberNoiseDrifts));
  EXPECT_FALSE(drifts);
  EXPECT_THAT(std::string(drifts.message()), HasSubstr("linearizedMemberNoiseMatchesMemberNoise, member 0"));
}

}  // namespace
