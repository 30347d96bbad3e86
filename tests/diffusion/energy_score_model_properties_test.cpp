// dse/testing/energy_score_model_properties.hpp on dse's EnergyScoreModels (the Gaussian in double
// and float, a static Composition of Gaussians, whose energy is sum_i w_i E_i), and the suite
// failing on models broken on purpose.
#include "dse/testing/energy_score_model_properties.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <limits>
#include <string>

#include "dse/diffusion/composition.hpp"
#include "dse/diffusion/gaussian_score_model.hpp"

namespace {

using dse::Batch;
using dse::ConstBatchRef;
using dse::Index;
using ::testing::HasSubstr;
using Gaussian = dse::GaussianScoreModel<double>;

const dse::BetaSchedule& cosine() {
  static const auto s = dse::BetaSchedule::cosine(100);
  return s;
}

// Data N(0, v I) in 3-D: eps = sqrt(1 - abar) x / s_t, E = |x|^2 / (2 s_t), s_t = abar v + 1 - abar.
struct IsotropicGaussian {
  using Scalar = double;
  enum class Fault {
    kNone,
    kDataVariance,  // E uses the data's variance v, not the marginal's s_t
    kFirstRowOnly,  // every row gets row 0's energy
    kNanAtTheEnd,   // E is NaN at t = T - 1
  };
  Fault fault = Fault::kNone;
  double v = 0.3;

  [[nodiscard]] Index actionDim() const { return 3; }
  [[nodiscard]] Index observationDim() const { return 0; }
  [[nodiscard]] double s(int t) const { return cosine().alphaBar(t) * v + 1.0 - cosine().alphaBar(t); }
  void predictNoise(ConstBatchRef<double> a_t, int t, ConstBatchRef<double>, dse::BatchRef<double> eps) const {
    eps = std::sqrt(1.0 - cosine().alphaBar(t)) / s(t) * a_t;
  }
  void energy(ConstBatchRef<double> a_t, int t, ConstBatchRef<double>, Eigen::Ref<Eigen::VectorXd> e) const {
    const double variance = fault == Fault::kDataVariance ? v : s(t);
    for (Index i = 0; i < a_t.rows(); ++i)
      e[i] = 0.5 * a_t.row(fault == Fault::kFirstRowOnly ? 0 : i).squaredNorm() / variance;
    if (fault == Fault::kNanAtTheEnd && t == cosine().numTrainSteps() - 1)
      e[1] = std::numeric_limits<double>::quiet_NaN();
  }
};
static_assert(dse::EnergyScoreModel<IsotropicGaussian>);

TEST(EnergyScoreModelProperties, HoldForTheGaussianAndItsCompositions) {
  const Gaussian g(cosine(), Eigen::Vector3d(0.4, -0.1, 1.0), Eigen::Vector3d(0.05, 0.3, 1.0));
  static_assert(dse::EnergyScoreModel<Gaussian>);
  EXPECT_TRUE(dse::testing::energyScoreModelPropertiesHold(g, g.schedule()));
  EXPECT_TRUE(
      dse::testing::energyScoreModelPropertiesHold(g, g.schedule(), {.batch = 8, .seed = 3, .steps = {1, 7, 40}}));
  // A variance of 0 (a point mass): s_t = 1 - abar_t, the steepest energy at t = 0.
  const Gaussian point(cosine(), Eigen::Vector3d(0.2, 0.0, -0.2), Eigen::Vector3d(0.0, 0.1, 0.0));
  EXPECT_TRUE(dse::testing::energyScoreModelPropertiesHold(point, cosine(), {.steps = {5, 50, 99}}));
  const dse::Composition<Gaussian, Gaussian> product(Eigen::Vector2d(0.25, 0.75), g, point);
  static_assert(dse::EnergyScoreModel<dse::Composition<Gaussian, Gaussian>>);
  EXPECT_TRUE(dse::testing::energyScoreModelPropertiesHold(product, cosine(), {.steps = {5, 50, 99}}));
  EXPECT_TRUE(dse::testing::energyScoreModelPropertiesHold(IsotropicGaussian{}, cosine()));
}

TEST(EnergyScoreModelProperties, HoldInFloat) {
  const dse::GaussianScoreModel<float> g(cosine(), Eigen::Vector3d(0.4, -0.1, 1.0), Eigen::Vector3d(0.05, 0.3, 1.0));
  // The noise is rounded to float: the central differences of the double energy meet it to ~1e-6.
  EXPECT_TRUE(dse::testing::energyScoreModelPropertiesHold(g, cosine(), {.step = 1e-2, .tolerance = 1e-5}));
}

TEST(EnergyScoreModelProperties, FailOnBrokenModels) {
  const auto check = [](IsotropicGaussian::Fault fault, const char* expected) {
    const auto r = dse::testing::energyScoreModelPropertiesHold(IsotropicGaussian{fault}, cosine());
    EXPECT_FALSE(r) << expected;
    EXPECT_THAT(std::string(r.message()), HasSubstr(expected));
  };
  check(IsotropicGaussian::Fault::kDataVariance, "energyGradientIsNoise");
  check(IsotropicGaussian::Fault::kFirstRowOnly, "energyBatchMatchesRows at t = 0");
  check(IsotropicGaussian::Fault::kNanAtTheEnd, "energiesAreDeterministic at t = 99: row 1");
  // The right energy for another schedule: abar_t differs, so the scale of the gradient does.
  const auto r = dse::testing::energyScoreModelPropertiesHold(IsotropicGaussian{}, dse::BetaSchedule::linear(100));
  EXPECT_FALSE(r);
  EXPECT_THAT(std::string(r.message()), HasSubstr("energyGradientIsNoise"));
}

}  // namespace
