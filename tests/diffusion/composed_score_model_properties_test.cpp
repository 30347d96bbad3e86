// dse/testing/composed_score_model_properties.hpp on dse's compositions (Composition of Gaussians
// and of an MLP and a Gaussian, DynamicComposition, a weight at 0), and the suite failing on a
// composition broken on purpose in each way it checks.
#include "dse/testing/composed_score_model_properties.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <string>

#include "diffusion/tanh_pair.hpp"
#include "dse/diffusion/composition.hpp"
#include "dse/diffusion/dynamic_composition.hpp"
#include "dse/diffusion/gaussian_score_model.hpp"
#include "dse/models/mlp_denoiser.hpp"

namespace {

using ::testing::HasSubstr;
using Gaussian = dse::GaussianScoreModel<double>;
using Mixture = dse::GaussianMixtureScoreModel<double>;
using Mlp = dse::MlpDenoiser<double>;
using dse::test::TanhPair;

const dse::BetaSchedule& cosine() {
  static const auto s = dse::BetaSchedule::cosine(100);
  return s;
}
Gaussian gaussian(double m) { return {cosine(), Eigen::Vector3d(m, -0.2, 0.1), Eigen::Vector3d(0.2, 0.3, 0.4)}; }
Mixture mixture() {
  Eigen::MatrixXd means(2, 3), variances(2, 3);
  means << 1, 0, -1, -1, 0.5, 0;
  variances << 0.1, 0.2, 0.3, 0.05, 0.1, 0.2;
  return {cosine(), Eigen::Vector2d(0.4, 0.6), means, variances};
}
Mlp mlp(std::uint64_t seed) {
  dse::Rng rng(seed);
  return Mlp(dse::MlpArchitecture{3, 0, 16, 2, 8}, rng);
}

TEST(ComposedScoreModelProperties, HoldForCompositions) {
  static_assert(dse::ComposedScoreModel<dse::Composition<Gaussian, Mixture>>);
  const dse::Composition<Gaussian, Mixture> pair(Eigen::Vector2d(0.3, 0.7), gaussian(0.4), mixture());
  EXPECT_TRUE(dse::testing::composedScoreModelPropertiesHold(pair));
  const dse::Composition<Mlp, Gaussian, Gaussian> three(Eigen::Vector3d(0.5, 0.0, 0.5), mlp(1), gaussian(0.1),
                                                        gaussian(-0.3));
  EXPECT_TRUE(dse::testing::composedScoreModelPropertiesHold(three, {.batch = 9, .seed = 3}));
  EXPECT_TRUE(dse::testing::composedScoreModelPropertiesHold(TanhPair{}));
}

TEST(ComposedScoreModelProperties, HoldForDynamicCompositions) {
  static_assert(dse::ComposedScoreModel<dse::DynamicComposition<double>>);
  const dse::DynamicComposition<double> dynamic({mlp(2), gaussian(0.2), mixture(), mlp(3)},
                                                (Eigen::VectorXd(4) << 0.1, 0.2, 0.3, 0.4).finished());
  EXPECT_TRUE(dse::testing::composedScoreModelPropertiesHold(dynamic));
  const dse::DynamicComposition<double> vertex({mlp(4), gaussian(0.2)}, Eigen::Vector2d(0.0, 1.0));
  EXPECT_TRUE(dse::testing::composedScoreModelPropertiesHold(vertex));
}

TEST(ComposedScoreModelProperties, FailOnBrokenCompositions) {
  const auto check = [](TanhPair::Fault fault, const char* expected) {
    const auto r = dse::testing::composedScoreModelPropertiesHold(TanhPair(fault));
    EXPECT_FALSE(r) << expected;
    EXPECT_THAT(std::string(r.message()), HasSubstr(expected));
  };
  check(TanhPair::Fault::kIgnoresWeights, "composedNoiseIsWeightedSum");
  check(TanhPair::Fault::kOffSimplex, "the weights sum to 1.3999999999999999");
  check(TanhPair::Fault::kMoreWeightsThanMembers, "weights() has 3 entries for 2 members");
  check(TanhPair::Fault::kMemberNoiseDrifts, "memberNoiseIsDeterministic, member 0");
}

}  // namespace
