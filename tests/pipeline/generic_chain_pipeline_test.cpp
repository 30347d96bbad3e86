// The pipeline takes any chain that models the concepts it needs, not only SerialChain: the prior
// library, the policy-quality gate and a whole few-shot experiment run on a chain of the user's
// own type (tests/forwarding_chain.hpp) give the SerialChain's numbers to the bit.
#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <cstdint>

#include "dse/kinematics/fr3.hpp"
#include "dse/kinematics/serial_chain.hpp"
#include "dse/pipeline.hpp"
#include "forwarding_chain.hpp"
#include "tiny_pipeline.hpp"

namespace {

using dse::testing::DifferentiableForwardingChain;

// Equal to the bit, NaN included (the fine-tuned method has no search cost).
bool sameBits(double a, double b) { return std::bit_cast<std::uint64_t>(a) == std::bit_cast<std::uint64_t>(b); }

TEST(GenericChainPipeline, LibraryGateAndExperimentOnAUsersChainGiveTheSerialChainsBits) {
  const dse::SerialChain<double> serial = dse::fr3Chain<double>();
  const DifferentiableForwardingChain other(serial);

  const dse::PriorLibraryOptions o = dse::testing::tinyLibrary({});
  dse::PriorLibrary library(serial, dse::fr3ReadyPose(), o);
  const dse::PriorLibrary other_library(other, dse::fr3ReadyPose(), o);
  for (const std::string& name : dse::PriorLibrary::names())
    EXPECT_TRUE(library.data(name).trajectories() == other_library.data(name).trajectories()) << name;
  EXPECT_TRUE(library.normalizer().shift() == other_library.normalizer().shift());
  EXPECT_TRUE(library.normalizer().scale() == other_library.normalizer().scale());

  dse::DemonstrationOptions d;
  d.seed = 21;
  const dse::TrajectoryDataset demos =
      dse::generateDemonstrations(serial, dse::fr3ReadyPose(), dse::mixtureByName("SpiralX"), 4, d);
  d.seed = 22;
  const dse::TrajectoryDataset reference =
      dse::generateDemonstrations(serial, dse::fr3ReadyPose(), dse::mixtureByName("SpiralX"), 10, d);
  std::vector<dse::NamedPolicy> priors;
  for (const char* name : {"LineX", "CircleX"}) priors.push_back({name, library.policy(name)});
  const auto train = [&](const dse::TrajectoryDataset& data) {
    return dse::trainPolicy(data, library.normalizer(), library.basis(), library.schedule(),
                            library.options().training);
  };
  const dse::PipelinePolicy few_shot = train(demos);
  dse::FewShotPolicies policies{
      priors, {"trained", few_shot}, {"fine-tuned", few_shot}, {"SpiralX demos", few_shot}, {}};
  for (const auto& held_out : dse::crossFitFoldsOf(demos.count(), 8, 5))
    policies.folds.push_back({train(dse::withoutDemos(demos, held_out)), held_out});

  const dse::FewShotOptions f = dse::testing::tinyExperiment();
  const dse::FewShotExperiment a(serial, library.normalizer(), library.schedule(), f);
  const dse::FewShotExperiment b(other, library.normalizer(), library.schedule(), f);
  const dse::FewShotResult ra = a.run(policies, demos, &reference);
  const dse::FewShotResult rb = b.run(policies, demos, &reference);
  EXPECT_EQ(ra.search_gamma, rb.search_gamma);
  EXPECT_EQ(ra.gamma, rb.gamma);
  ASSERT_EQ(ra.methods().size(), 5u);
  ASSERT_EQ(rb.methods().size(), 5u);
  for (std::size_t m = 0; m < ra.methods().size(); ++m) {
    const dse::MethodResult &x = *ra.methods()[m], &y = *rb.methods()[m];
    EXPECT_TRUE(x.weights == y.weights) << x.name;
    EXPECT_TRUE(sameBits(x.search_cost, y.search_cost)) << x.name;
    EXPECT_EQ(x.evaluations, y.evaluations) << x.name;
    EXPECT_TRUE(sameBits(x.mmd_fk, y.mmd_fk)) << x.name;
    EXPECT_TRUE(sameBits(x.quality.path_error, y.quality.path_error)) << x.name;
    EXPECT_TRUE(sameBits(x.quality.roughness_ratio, y.quality.roughness_ratio)) << x.name;
    EXPECT_TRUE(x.rollouts == y.rollouts) << x.name;
    EXPECT_TRUE(std::isfinite(x.mmd_fk)) << x.name;
    EXPECT_GT(x.quality.path_error, 0.0) << x.name;
  }
  // The DSE search moved off its starts: the comparison is of a real search, not of two no-ops.
  EXPECT_GT(ra.dse.evaluations, 1);
}

}  // namespace
