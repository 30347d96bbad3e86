// The model cache and its key: a configuration's text determines the entry; an entry is reused
// only when its stored text matches exactly and its policy file loads.
#include "dse/pipeline/model_cache.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <sstream>

#include "dse/io/atomic_file.hpp"
#include "dse/io/read_file.hpp"
#include "dse/models/mlp_denoiser.hpp"
#include "dse/pipeline/config_text.hpp"
#include "dse/rng.hpp"

namespace {

using Model = dse::MlpDenoiser<float>;
using Policy = dse::DiffusionPolicy<Model>;

Policy makePolicy(std::uint64_t seed) {
  dse::MlpArchitecture arch{2 * 3, 3, 16, 2, 8};
  dse::Rng rng(seed);
  return {Model(arch, rng), dse::BetaSchedule::cosine(20), dse::Normalizer::identity(3), 2, 3};
}

std::filesystem::path freshDirectory(const std::string& name) {
  const auto dir = std::filesystem::temp_directory_path() / ("dse_model_cache_test_" + name);
  std::filesystem::remove_all(dir);
  return dir;
}

TEST(ConfigText, IsCanonicalAndItsFingerprintSeesEveryField) {
  dse::ConfigText a;
  a.add("steps", 3000).add("lr", 1e-3).add("name", "Line+X/+Y").add("flag", true);
  a.add("v", Eigen::Vector2d(0.1, -2.0).eval());
  EXPECT_EQ(a.text(), "steps = 3000\nlr = 0.001\nname = Line+X/+Y\nflag = true\nv = 0.10000000000000001 -2\n");
  dse::ConfigText nested;
  nested.add("inner", a);
  EXPECT_EQ(nested.text().substr(0, 20), "inner.steps = 3000\ni");
  dse::ConfigText b = a;
  EXPECT_EQ(a.fingerprint(), b.fingerprint());
  EXPECT_EQ(a.fingerprintHex().size(), 16u);
  b.add("seed", 1);
  EXPECT_NE(a.fingerprint(), b.fingerprint());
  dse::ConfigText c, d;
  c.add("lr", 1e-3);
  d.add("lr", std::nextafter(1e-3, 1.0));  // one ulp: a different configuration
  EXPECT_NE(c.text(), d.text());
  EXPECT_NE(c.fingerprint(), d.fingerprint());
  EXPECT_THROW(c.add("a=b", 1), dse::InvalidArgument);
  EXPECT_THROW(c.add("", 1), dse::InvalidArgument);
  EXPECT_THROW(c.add("k", "two\nlines"), dse::InvalidArgument);
}

TEST(ModelCache, TrainsOnceAndReloadsTheSameParameters) {
  const auto dir = freshDirectory("reload");
  std::ostringstream log;
  dse::ModelCache cache(dir, &log);
  dse::ConfigText config;
  config.add("seed", 5);
  int trained = 0;
  const auto train = [&] {
    ++trained;
    return makePolicy(5);
  };
  const Policy first = cache.getOrTrain<Model>("Line+X/+Y", config, train);
  const Policy second = cache.getOrTrain<Model>("Line+X/+Y", config, train);
  EXPECT_EQ(trained, 1);
  EXPECT_EQ(cache.hits(), 1);
  EXPECT_EQ(cache.misses(), 1);
  EXPECT_EQ(first.model().parameters(), second.model().parameters());
  EXPECT_EQ(second.normalizer(), first.normalizer());
  // The label is sanitised into the file name; the text is stored beside the policy.
  const auto path = cache.entryPath("Line+X/+Y", config);
  EXPECT_EQ(path.filename().string(), "Line_X__Y-" + config.fingerprintHex() + ".dsepol");
  EXPECT_EQ(dse::readFile(std::filesystem::path(path).replace_extension(".config")), config.text());
  // A new cache object on the same directory (a rerun) loads it too.
  dse::ModelCache rerun(dir);
  (void)rerun.getOrTrain<Model>("Line+X/+Y", config, train);
  EXPECT_EQ(trained, 1);
  EXPECT_EQ(rerun.hits(), 1);
  // Another configuration is another entry.
  dse::ConfigText other;
  other.add("seed", 6);
  (void)cache.getOrTrain<Model>("Line+X/+Y", other, [&] {
    ++trained;
    return makePolicy(6);
  });
  EXPECT_EQ(trained, 2);
}

TEST(ModelCache, RetrainsWhenAnEntryIsDamagedOrBelongsToAnotherConfiguration) {
  const auto dir = freshDirectory("damaged");
  std::ostringstream log;
  dse::ModelCache cache(dir, &log);
  dse::ConfigText config;
  config.add("seed", 9);
  int trained = 0;
  const auto train = [&] {
    ++trained;
    return makePolicy(9);
  };
  (void)cache.getOrTrain<Model>("prior", config, train);
  const auto path = cache.entryPath("prior", config);
  // A damaged policy file: truncated.
  const std::string bytes = dse::readFile(path);
  dse::writeFileAtomically(path, std::string_view(bytes).substr(0, bytes.size() / 2));
  const Policy rebuilt = cache.getOrTrain<Model>("prior", config, train);
  EXPECT_EQ(trained, 2);
  EXPECT_NE(log.str().find("unusable"), std::string::npos) << log.str();
  EXPECT_EQ(rebuilt.model().parameters(), makePolicy(9).model().parameters());
  // A stored text that is not the configuration (as after a fingerprint collision).
  dse::writeFileAtomically(std::filesystem::path(path).replace_extension(".config"), "seed = 10\n");
  (void)cache.getOrTrain<Model>("prior", config, train);
  EXPECT_EQ(trained, 3);
  EXPECT_NE(log.str().find("another configuration"), std::string::npos) << log.str();
  // Half an entry (no .config) is a miss.
  std::filesystem::remove(std::filesystem::path(path).replace_extension(".config"));
  (void)cache.getOrTrain<Model>("prior", config, train);
  EXPECT_EQ(trained, 4);
  EXPECT_EQ(cache.hits(), 0);
  // A disabled cache always trains and writes nothing.
  dse::ModelCache off;
  (void)off.getOrTrain<Model>("prior", config, train);
  EXPECT_EQ(trained, 5);
  EXPECT_FALSE(off.enabled());
}

}  // namespace
