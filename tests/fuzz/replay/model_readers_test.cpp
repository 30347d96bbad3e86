// Every seed and every past finding of the URDF, STL, policy-file, composed-policy and model-cache
// fuzzers (tests/fuzz/) through the fuzzers' own reader code: each must load or throw a dse::Error,
// and the properties the readers check (finite kinematics, a cache that hits or retrains) hold.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "fuzz/model_readers.hpp"
#include "fuzz/replay.hpp"

namespace {

TEST(FuzzRegression, UrdfInputsGiveFiniteChainsOrThrowDseErrors) { dse::fuzz::replay("urdf", dse::fuzz::readUrdf); }
TEST(FuzzRegression, StlFilesGiveValidMeshesOrThrowDseErrors) { dse::fuzz::replay("stl", dse::fuzz::readStl); }
TEST(FuzzRegression, PolicyFilesLoadOrThrowDseErrors) { dse::fuzz::replay("policy", dse::fuzz::readPolicy); }
TEST(FuzzRegression, ComposedPolicyManifestsLoadOrThrowDseErrors) {
  dse::fuzz::replay("composed_policy", dse::fuzz::readComposedPolicy);
}
TEST(FuzzRegression, ModelCacheEntriesHitOrRetrain) { dse::fuzz::replay("model_cache", dse::fuzz::readModelCache); }

// The in-memory entry point the fuzzer drives is the one loadComposedPolicy runs.
TEST(FuzzRegression, ParseComposedPolicyReadsAManifestSeed) {
  const auto composed = dse::parseComposedPolicy<dse::fuzz::Model>(
      dse::readFile(dse::fuzz::fuzzDirectory() / "corpus/composed_policy/two_members.txt"), "two.txt",
      [](const std::string& file) { return dse::fuzz::tinyPolicy(file == "a.dsepol" ? 1 : 2); });
  EXPECT_EQ(composed.names, (std::vector<std::string>{"first prior", "second"}));
  EXPECT_EQ(composed.weights, Eigen::Vector2d(0.25, 0.75));
  EXPECT_EQ(composed.members[1].model().parameters(), dse::fuzz::tinyPolicy(2).model().parameters());
}

// The committed seeds are what make_seeds.cpp writes: regenerate them if the policy format changes.
TEST(FuzzRegression, PolicySeedsAreCurrent) {
  EXPECT_EQ(dse::readFile(dse::fuzz::fuzzDirectory() / "corpus/policy/identity.dsepol"),
            dse::encodePolicy(dse::fuzz::tinyPolicy(1)));
}

// What the fixed findings report now (tests/fuzz/regressions/).
TEST(FuzzRegression, UrdfCyclesDeepNestingAndFarOriginsAreParseErrors) {
  using dse::fuzz::parseErrorOf, dse::fuzz::regression, testing::HasSubstr;
  const auto chain = [](const std::string& file, const dse::UrdfChainOptions& options = {}) {
    return parseErrorOf([&] { (void)dse::parseUrdfChain(regression("urdf/" + file), options, file); });
  };
  // urdfdom accepts a cycle of joints that does not hold the root. Below the root (a link with two
  // parent joints) the leaf search recursed without end, a stack overflow; away from it the walk
  // from the tip up never ended; and where urdfdom rejects the file it leaked the cycle's links.
  EXPECT_THAT(chain("cycle_below_root.urdf"),
              HasSubstr("cycle_below_root.urdf: the joints form a cycle: link 'b' is its own ancestor"));
  EXPECT_THAT(chain("detached_cycle.urdf", {.base_link = "", .tip_link = "b", .require_limits = false}),
              HasSubstr("detached_cycle.urdf: the joints form a cycle: link 'b' is its own ancestor"));
  EXPECT_THAT(chain("leak_cycle_without_root.urdf"), HasSubstr("the joints form a cycle"));
  // Two parents without a cycle: the leaf below both was reached twice.
  EXPECT_THAT(chain("two_parents.urdf"), HasSubstr("two_parents.urdf: link 'd' is reached twice below link 'a'"));
  // 40000 nested elements overflowed TinyXML's recursive parser (and 10000 took seconds).
  EXPECT_THAT(chain("deep_nesting.urdf"), HasSubstr("deep_nesting.urdf: elements nested 40001 deep, more than 256"));
  // Two origins of 1e308 m: the link positions overflowed to inf.
  EXPECT_THAT(chain("overflowing_origins.urdf"),
              HasSubstr("overflowing_origins.urdf: joint 'j1': <origin xyz=\"1e+308 0 0\"> is beyond 1000000000 m"));
}

TEST(FuzzRegression, APolicyFileWhoseBasisDoesNotFitItsModelFailsBeforeTheBasisIsBuilt) {
  // A version-1 file (the identity basis, K = horizon) of horizon 8196 for a model of actionDim 8:
  // the 8196 x 8196 basis (537 MB) was built before the shapes were compared.
  EXPECT_THAT(dse::fuzz::parseErrorOf([] {
                (void)dse::decodePolicy<dse::fuzz::Model>(
                    dse::fuzz::withPolicyChecksum(dse::fuzz::regression("policy/identity_basis_horizon_8196.dsepol")),
                    "h8196.dsepol");
              }),
              testing::HasSubstr("h8196.dsepol: field 'shapes': basis coefficients 8196 x dof 2"));
  // Bases that fit their model but not in memory or time: a 12 KB file asked for a 65536 x 1024 DCT
  // (512 MB per matrix), a 3 KB one for a 65536 x 256 B-spline (over 10 s to build).
  const auto basis = [](const std::string& file) {
    return dse::fuzz::parseErrorOf(
        [&] { (void)dse::decodePolicy<dse::fuzz::Model>(dse::fuzz::regression(file), "big.dsepol"); });
  };
  EXPECT_THAT(basis("policy/dct_basis_65536x1024.dsepol"),
              testing::HasSubstr("big.dsepol: field 'basis': TemporalBasis(dct): horizon 65536 x 1024 coefficients = "
                                 "67108864 entries, more than 1048576"));
  EXPECT_THAT(basis("policy/bspline_basis_65536x256.dsepol"),
              testing::HasSubstr("field 'basis': TemporalBasis(bspline): horizon 65536 x 256 coefficients"));
}

}  // namespace
