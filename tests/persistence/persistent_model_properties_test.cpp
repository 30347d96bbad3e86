// dse/testing/persistent_model_properties.hpp on dse's PersistentModels (the MLP, the DiT and the
// conv U-Net, in float and double, with a basis and a schedule of their own), and the suite
// failing on models broken on purpose.
#include "dse/testing/persistent_model_properties.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstdint>
#include <span>
#include <string>
#include <string_view>

#include "dse/models/conv_unet_denoiser.hpp"
#include "dse/models/dit_denoiser.hpp"
#include "dse/models/mlp_denoiser.hpp"

namespace {

using dse::BetaSchedule;
using dse::DiffusionPolicy;
using dse::Normalizer;
using ::testing::HasSubstr;

// An MLP whose persistence is broken on request.
enum class Fault {
  kNone,
  kForgetsWidth,      // fromHyperParameters leaves the width at its default
  kRoundsParameters,  // setParameters stores the parameters through float
};

template <Fault kFault>
struct FaultyArchitecture : dse::MlpArchitecture {
  static FaultyArchitecture fromHyperParameters(std::span<const std::int64_t> values) {
    FaultyArchitecture a{dse::MlpArchitecture::fromHyperParameters(values)};
    if (kFault == Fault::kForgetsWidth) a.width = dse::MlpArchitecture{}.width;
    return a;
  }
};

template <Fault kFault>
class FaultyMlp : public dse::MlpDenoiser<double> {
 public:
  using Architecture = FaultyArchitecture<kFault>;
  static constexpr std::string_view kArchitectureTag = "faulty-mlp";
  explicit FaultyMlp(const Architecture& a) : MlpDenoiser(a), architecture_(a) {}
  FaultyMlp(const Architecture& a, dse::Rng& rng) : MlpDenoiser(a, rng), architecture_(a) {}
  [[nodiscard]] const Architecture& architecture() const { return architecture_; }
  void setParameters(const Eigen::Ref<const dse::Vector<double>>& p) {
    if (kFault == Fault::kRoundsParameters)
      MlpDenoiser::setParameters(p.cast<float>().cast<double>());
    else
      MlpDenoiser::setParameters(p);
  }

 private:
  Architecture architecture_;
};
static_assert(dse::PersistentModel<FaultyMlp<Fault::kNone>>);

template <Fault kFault>
DiffusionPolicy<FaultyMlp<kFault>> faultyPolicy() {
  dse::Rng rng(2);
  const FaultyArchitecture<kFault> arch{dse::MlpArchitecture{6, 2, 8, 2, 4}};
  return {FaultyMlp<kFault>(arch, rng), BetaSchedule::cosine(10), Normalizer::identity(2), 3, 2};
}

template <class Scalar>
DiffusionPolicy<dse::MlpDenoiser<Scalar>> mlpPolicy() {
  dse::Rng rng(1);
  Eigen::VectorXd shift(2), scale(2);
  shift << 0.25, -1.5;
  scale << 2.0, 0.125;
  return {dse::MlpDenoiser<Scalar>(dse::MlpArchitecture{6, 2, 8, 2, 4}, rng), BetaSchedule::cosine(10),
          Normalizer(Normalizer::Kind::kMinMax, shift, scale), 3, 2};
}

TEST(PersistentModelProperties, HoldForTheMlp) {
  EXPECT_TRUE(dse::testing::persistentModelPropertiesHold(mlpPolicy<double>()));
  EXPECT_TRUE(dse::testing::persistentModelPropertiesHold(mlpPolicy<float>()));
  // 8 waypoints in 3 DCT coefficients per joint, a linear schedule of 50 steps.
  dse::Rng rng(4);
  const DiffusionPolicy<dse::MlpDenoiser<float>> dct(dse::MlpDenoiser<float>(dse::MlpArchitecture{6, 0, 8, 1, 4}, rng),
                                                     BetaSchedule::linear(50), Normalizer::identity(2), 8, 2,
                                                     dse::TemporalBasis::dct(8, 3));
  EXPECT_TRUE(dse::testing::persistentModelPropertiesHold(dct, {.batch = 7, .seed = 3}));
  EXPECT_TRUE(dse::testing::persistentModelPropertiesHold(faultyPolicy<Fault::kNone>()));
}

TEST(PersistentModelProperties, HoldForTheDitAndTheUnet) {
  dse::Rng rng(5);
  const dse::DitDenoiser<double> dit(dse::DitArchitecture{4, 2, 2, 8, 1, 2, 2, 4}, rng);
  EXPECT_TRUE(dse::testing::persistentModelPropertiesHold(
      DiffusionPolicy<dse::DitDenoiser<double>>(dit, BetaSchedule::cosine(20), Normalizer::identity(2), 4, 2)));
  const dse::ConvUnetDenoiser<float> unet(dse::ConvUnetArchitecture{8, 3, 3, 4, 2, 3, 2, 4}, rng);
  EXPECT_TRUE(dse::testing::persistentModelPropertiesHold(
      DiffusionPolicy<dse::ConvUnetDenoiser<float>>(unet, BetaSchedule::cosine(20), Normalizer::identity(3), 8, 3)));
}

TEST(PersistentModelProperties, FailOnBrokenModels) {
  const auto width = dse::testing::persistentModelPropertiesHold(faultyPolicy<Fault::kForgetsWidth>());
  EXPECT_FALSE(width);
  EXPECT_THAT(std::string(width.message()),
              HasSubstr("fromHyperParameters([6, 2, 8, 2, 4]) is another architecture; its integers are "
                        "[6, 2, 256, 2, 4]"));
  // Through the file the forgotten width is a parse error (the parameter count no longer fits).
  const auto file = dse::testing::policyFileRoundTrips(faultyPolicy<Fault::kForgetsWidth>());
  EXPECT_FALSE(file);
  EXPECT_THAT(std::string(file.message()), HasSubstr("policyFileRoundTrips: threw"));
  const auto rounded = dse::testing::persistentModelPropertiesHold(faultyPolicy<Fault::kRoundsParameters>());
  EXPECT_FALSE(rounded);
  EXPECT_THAT(std::string(rounded.message()), HasSubstr("policyFileRoundTrips: parameter 0 is "));
}

}  // namespace
