// A composed policy of an MLP and a DiT on disk: each member file names its architecture, so the
// manifest loads back into the right model types, and the loaded composition samples the same bits.
#include <gtest/gtest.h>

#include <unistd.h>
#include <filesystem>
#include <string>
#include <variant>

#include "dse/diffusion/noise_tape.hpp"
#include "dse/diffusion/sampler.hpp"
#include "dse/io/read_file.hpp"
#include "dse/models/dit_denoiser.hpp"
#include "dse/models/mlp_denoiser.hpp"
#include "dse/persistence/composed_policy_file.hpp"
#include "dse/rng.hpp"

namespace {

using Mlp = dse::MlpDenoiser<float>;
using Dit = dse::DitDenoiser<float>;
using Mixed = dse::ComposedPolicy<Mlp, Dit>;

constexpr dse::Index kHorizon = 4, kDof = 2;

struct Fixture {
  dse::BetaSchedule schedule = dse::BetaSchedule::cosine(20);
  dse::Normalizer normalizer{dse::Normalizer::Kind::kMinMax, Eigen::Vector2d(0.1, -0.2), Eigen::Vector2d(1.5, 0.5)};
  std::filesystem::path dir = std::filesystem::temp_directory_path() / ("dse_mixed_" + std::to_string(::getpid()));

  Fixture() { std::filesystem::create_directories(dir); }
  ~Fixture() { std::filesystem::remove_all(dir); }

  dse::DiffusionPolicy<Mlp> mlp() const {
    dse::Rng rng(1);
    return {Mlp(dse::MlpArchitecture{kHorizon * kDof, kDof, 16, 2, 8}, rng), schedule, normalizer, kHorizon, kDof};
  }
  dse::DiffusionPolicy<Dit> dit() const {
    Dit model(dse::DitArchitecture{kHorizon, kDof, kDof, 8, 1, 2, 2, 4});
    dse::Rng rng(2);
    dse::Vector<float> p(model.numParameters());
    for (dse::Index i = 0; i < p.size(); ++i) p[i] = static_cast<float>(0.2 * rng.normal());
    model.setParameters(p);
    return {std::move(model), schedule, normalizer, kHorizon, kDof};
  }
  Mixed composed() const {
    Mixed c;
    c.names = {"line (mlp)", "circle (dit)"};
    c.members = {mlp(), dit()};
    c.weights = (Eigen::VectorXd(2) << 0.3, 0.7).finished();
    return c;
  }
};

dse::Batch<float> sampleOf(const Mixed& c) {
  const auto composition = c.composition();
  const dse::SamplingPlan plan = dse::makeDdimPlan(dse::BetaSchedule::cosine(20), {.num_inference_steps = 5});
  const dse::NoiseTape<float> tape(plan, 9, composition.actionDim(), 4);
  dse::Batch<float> obs = dse::Batch<float>::Constant(9, kDof, 0.25f), out(9, composition.actionDim());
  dse::sample(composition, plan, tape, obs, out);
  return out;
}

TEST(MixedComposedPolicyFile, AnMlpAndADitRoundTripAndSampleTheSameBits) {
  Fixture fx;
  const Mixed before = fx.composed();
  const auto path = fx.dir / "mixed.composed";
  dse::saveComposedPolicy(before, path);
  const Mixed after = dse::loadComposedPolicy<Mlp, Dit>(path);
  ASSERT_EQ(after.members.size(), 2u);
  EXPECT_EQ(after.members[0].index(), 0u);  // the MLP
  EXPECT_EQ(after.members[1].index(), 1u);  // the DiT
  EXPECT_EQ(after.names, before.names);
  EXPECT_EQ(after.weights, before.weights);
  EXPECT_TRUE(std::get<1>(after.members[1]).model().parameters() ==
              std::get<1>(before.members[1]).model().parameters());
  const dse::Batch<float> expected = sampleOf(before);
  EXPECT_TRUE(sampleOf(after) == expected);
  // The check can fail: other weights sample other points.
  Mixed other = before;
  other.weights = (Eigen::VectorXd(2) << 0.7, 0.3).finished();
  EXPECT_FALSE(sampleOf(other) == expected);
  // The member files say which architecture they hold.
  EXPECT_EQ(dse::policyArchitectureTag(dse::readFile(fx.dir / "mixed.member0.dsepol")), "mlp");
  EXPECT_EQ(dse::policyArchitectureTag(dse::readFile(fx.dir / "mixed.member1.dsepol")), "dit");
}

TEST(MixedComposedPolicyFile, AModelTypeTheReaderDoesNotListIsAParseErrorNamingTheTag) {
  Fixture fx;
  const auto path = fx.dir / "mixed.composed";
  dse::saveComposedPolicy(fx.composed(), path);
  try {
    (void)dse::loadComposedPolicy<Mlp>(path);  // a DiT member, read as an MLP
    ADD_FAILURE() << "no error";
  } catch (const dse::ParseError& e) {
    EXPECT_NE(std::string(e.what()).find("mixed.member1.dsepol: field 'architecture.tag': 'dit'"), std::string::npos)
        << e.what();
  }
  try {
    (void)dse::decodePolicyOf<Mlp>(dse::readFile(fx.dir / "mixed.member1.dsepol"), "member1");
    ADD_FAILURE() << "no error";
  } catch (const dse::ParseError& e) {
    EXPECT_NE(std::string(e.what()).find("'dit' is not one of the model types 'mlp'"), std::string::npos) << e.what();
  }
}

}  // namespace
