// The few-shot pipeline end to end on a tiny configuration (seconds): prior library, cache,
// few-shot policy, both weight searches, scores, the composed-policy file and the dse-fewshot tool.
#include "dse/pipeline.hpp"

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <numeric>
#include <sstream>

#include "dse/io/read_file.hpp"
#include "dse/kinematics/fr3.hpp"
#include "dse/persistence/composed_policy_file.hpp"
#include "dse/persistence/trajectory_dataset_file.hpp"
#include "tiny_pipeline.hpp"

namespace {

using Model = dse::MlpDenoiser<float>;

std::filesystem::path freshDirectory(const std::string& name) {
  const auto dir = std::filesystem::temp_directory_path() / ("dse_pipeline_test_" + name);
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

using dse::testing::tinyExperiment;
using dse::testing::tinyLibrary;

dse::TrajectoryDataset skillData(const dse::SerialChain<double>& chain, const char* skill, dse::Index count,
                                 std::uint64_t seed) {
  dse::DemonstrationOptions d;
  d.seed = seed;
  return dse::generateDemonstrations(chain, dse::fr3ReadyPose(), dse::mixtureByName(skill), count, d);
}

void expectOnSimplex(const Eigen::VectorXd& w) {
  EXPECT_NEAR(w.sum(), 1.0, 1e-12) << w.transpose();
  EXPECT_GE(w.minCoeff(), 0.0) << w.transpose();
}

struct Tiny {
  std::filesystem::path dir = freshDirectory("tiny");
  dse::SerialChain<double> chain = dse::fr3Chain<double>();
  dse::TrajectoryDataset demos = skillData(chain, "SpiralX", 4, 21);
  dse::TrajectoryDataset reference = skillData(chain, "SpiralX", 10, 22);

  dse::FewShotResult run(dse::PriorLibrary& library) const {
    std::vector<dse::NamedPolicy> priors;
    for (const char* name : {"LineX", "CircleX"}) priors.push_back({name, library.policy(name)});
    dse::PolicyTrainingOptions t = library.options().training;
    t.seed = 3;
    const auto config = dse::policyTrainingConfig(demos, library.normalizer(), library.basis(), library.schedule(), t);
    const dse::PipelinePolicy few_shot = library.cache().getOrTrain<Model>("fewshot", config, [&] {
      return dse::trainPolicy(demos, library.normalizer(), library.basis(), library.schedule(), t);
    });
    const dse::FewShotExperiment experiment(chain, library.normalizer(), library.schedule(), tinyExperiment());
    return experiment.run(priors, {"SpiralX demos", few_shot}, demos, &reference);
  }
};

TEST(FewShotPipeline, RunsEndToEndAndARerunReusesTheCache) {
  Tiny tiny;
  dse::PriorLibrary library(tiny.chain, dse::fr3ReadyPose(), tinyLibrary(tiny.dir / "cache"));
  ASSERT_EQ(dse::PriorLibrary::names().size(), 11u);
  EXPECT_EQ(library.data("Line+X/-Y").count(), 12);
  EXPECT_THROW((void)library.data("LineW"), dse::InvalidArgument);
  const dse::FewShotResult r = tiny.run(library);
  EXPECT_EQ(library.cache().misses(), 3);  // two priors and the few-shot policy

  ASSERT_EQ(r.methods.size(), 3u);
  EXPECT_GT(r.gamma, 0.0);
  const auto& [vanilla, tuned, dse_method] = std::tie(r.methods[0], r.methods[1], r.methods[2]);
  ASSERT_EQ(vanilla.weights.size(), 2);
  ASSERT_EQ(dse_method.weights.size(), 3);
  EXPECT_EQ(tuned.weights, Eigen::VectorXd::Ones(1));
  expectOnSimplex(vanilla.weights);
  expectOnSimplex(dse_method.weights);
  EXPECT_EQ(dse_method.members.back(), "SpiralX demos");
  for (const auto& m : r.methods) {
    EXPECT_TRUE(std::isfinite(m.mmd_fk)) << m.name;
    EXPECT_GT(m.mse, 0.0) << m.name;
    EXPECT_EQ(m.rollouts.rows(), 8);
    EXPECT_EQ(m.rollouts.cols(), 32 * 7);
    EXPECT_EQ(m.replays.rows(), tiny.demos.count());
    // MSE is that of the replays against the demos.
    EXPECT_DOUBLE_EQ(m.mse, (m.replays - tiny.demos.trajectories()).squaredNorm() / (4.0 * 32 * 7));
  }
  // Search evaluations and the search cost (the best MMD-FK to the demos) are reported.
  EXPECT_GT(dse_method.evaluations, 0);
  EXPECT_TRUE(std::isfinite(dse_method.search_cost));

  // A rerun: every model comes from the cache, and every number is the same.
  dse::PriorLibrary again(tiny.chain, dse::fr3ReadyPose(), tinyLibrary(tiny.dir / "cache"));
  EXPECT_EQ(again.normalizer(), library.normalizer());
  const dse::FewShotResult r2 = tiny.run(again);
  EXPECT_EQ(again.cache().hits(), 3);
  EXPECT_EQ(again.cache().misses(), 0);
  for (std::size_t m = 0; m < 3; ++m) {
    EXPECT_EQ(r2.methods[m].weights, r.methods[m].weights);
    EXPECT_EQ(r2.methods[m].mmd_fk, r.methods[m].mmd_fk);
    EXPECT_EQ(r2.methods[m].rollouts, r.methods[m].rollouts);
  }
}

// The cross-fitted DSE search: its weights serve the full few-shot policy, and a fresh set gives
// the floor and the scoring starts.
TEST(FewShotPipeline, CrossFittedSearchAndFloor) {
  Tiny tiny;
  dse::PriorLibrary library(tiny.chain, dse::fr3ReadyPose(), tinyLibrary({}));
  std::vector<dse::NamedPolicy> priors;
  for (const char* name : {"LineX", "CircleX"}) priors.push_back({name, library.policy(name)});
  dse::PolicyTrainingOptions t = library.options().training;
  const auto train = [&](const dse::TrajectoryDataset& d) {
    return dse::trainPolicy(d, library.normalizer(), library.basis(), library.schedule(), t);
  };
  const std::vector<dse::Index> first{0, 1}, last{2, 3};
  const std::vector<dse::CrossFitFold> folds{{train(tiny.demos.select(last)), tiny.demos.select(first)},
                                             {train(tiny.demos.select(first)), tiny.demos.select(last)}};
  const dse::TrajectoryDataset fresh = skillData(tiny.chain, "SpiralX", 10, 23);
  const dse::FewShotExperiment experiment(tiny.chain, library.normalizer(), library.schedule(), tinyExperiment());
  const dse::FewShotResult r =
      experiment.run(priors, {"SpiralX demos", train(tiny.demos)}, tiny.demos, &tiny.reference, &fresh, folds);
  expectOnSimplex(r.methods[2].weights);
  ASSERT_EQ(r.methods[2].weights.size(), 3);
  EXPECT_GT(r.methods[2].evaluations, 0);
  EXPECT_TRUE(std::isfinite(r.floor.mmd));
  EXPECT_GT(r.floor.p_value, 0.0);
  EXPECT_LE(r.floor.p_value, 1.0);
  EXPECT_GT(r.search_gamma, 0.0);
  EXPECT_NE(r.search_gamma, r.gamma);  // the demos' median, not the reference's
  for (const auto& m : r.methods) {
    EXPECT_TRUE(std::isfinite(m.quality.p_value)) << m.name;
    EXPECT_EQ(m.quality.mmd, m.mmd_fk) << m.name;
  }
}

TEST(FewShotPipeline, RejectsBadInput) {
  Tiny tiny;
  dse::PriorLibrary library(tiny.chain, dse::fr3ReadyPose(), tinyLibrary({}));
  const auto opts = [](auto edit) {
    dse::FewShotOptions o = tinyExperiment();
    edit(o);
    return o;
  };
  EXPECT_THROW(dse::FewShotExperiment(tiny.chain, library.normalizer(), library.schedule(),
                                      opts([](auto& o) { o.rollouts = 1; })),
               dse::InvalidArgument);
  EXPECT_THROW(dse::FewShotExperiment(tiny.chain, library.normalizer(), library.schedule(),
                                      opts([](auto& o) { o.inference_steps = 101; })),
               dse::InvalidArgument);
  EXPECT_THROW(dse::FewShotExperiment(tiny.chain, library.normalizer(), library.schedule(),
                                      opts([](auto& o) { o.clip = -1.0; })),
               dse::InvalidArgument);
  const dse::FewShotExperiment experiment(tiny.chain, library.normalizer(), library.schedule(), tinyExperiment());
  const dse::PipelinePolicy prior = library.policy("LineX");
  EXPECT_THROW(experiment.run({}, {"f", prior}, tiny.demos, nullptr), dse::InvalidArgument);
  EXPECT_THROW(experiment.run({{"p", prior}}, {"f", prior}, tiny.demos.select(std::vector<dse::Index>{0}), nullptr),
               dse::InvalidArgument);
  // A policy trained under another normaliser cannot join the composition.
  dse::PolicyTrainingOptions t = library.options().training;
  t.steps = 5;
  const dse::PipelinePolicy stranger =
      dse::trainPolicy(tiny.demos, dse::Normalizer::fit(dse::Normalizer::Kind::kGaussian, tiny.demos.trajectories(), 7),
                       library.basis(), library.schedule(), t);
  EXPECT_THROW(experiment.run({{"p", prior}}, {"f", stranger}, tiny.demos, nullptr), dse::InvalidArgument);
  // So can a policy in another temporal basis, even with the same normaliser and shapes.
  const dse::TemporalBasis other = library.basis().withStandardization({});
  const dse::PipelinePolicy elsewhere =
      dse::trainPolicy(tiny.demos, library.normalizer(), other, library.schedule(), t);
  try {
    const std::vector<dse::AnyScoreModel<float>> members{prior, elsewhere};
    (void)dse::DynamicComposition<float>(members, Eigen::Vector2d(0.5, 0.5));
    ADD_FAILURE() << "a member in another basis was composed";
  } catch (const dse::InvalidArgument& e) {
    EXPECT_THAT(e.what(), testing::HasSubstr("temporal bases differ"));
  }
  EXPECT_THROW(dse::mixtureByName("Line+X/+Z"), dse::InvalidArgument);
}

TEST(ComposedPolicyFile, RoundTripsAndRejectsDamage) {
  Tiny tiny;
  dse::PriorLibrary library(tiny.chain, dse::fr3ReadyPose(), tinyLibrary(tiny.dir / "cache"));
  dse::ComposedPolicy<Model> composed;
  composed.names = {"LineX", "CircleX"};
  composed.members = {library.policy("LineX"), library.policy("CircleX")};
  composed.weights = Eigen::Vector2d(0.1 + 0.2, 1.0 - (0.1 + 0.2));
  const auto path = tiny.dir / "policy.composed";
  dse::saveComposedPolicy(composed, path);
  const auto loaded = dse::loadComposedPolicy<Model>(path);
  EXPECT_EQ(loaded.names, composed.names);
  EXPECT_EQ(loaded.weights, composed.weights);  // bit for bit
  EXPECT_EQ(loaded.members[1].model().parameters(), composed.members[1].model().parameters());
  EXPECT_EQ(loaded.composition().numMembers(), 2);

  const std::string good = dse::readFile(path);
  const auto expectParseError = [&](const std::string& text, const std::string& needle) {
    dse::writeFileAtomically(path, text);
    try {
      (void)dse::loadComposedPolicy<Model>(path);
      ADD_FAILURE() << "no error for:\n" << text;
    } catch (const dse::ParseError& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(path.string()), std::string::npos) << e.what();
    }
  };
  expectParseError("dse-composed-policy 2\n", "line 1");
  expectParseError("dse-composed-policy 1\n", "no members");
  expectParseError("dse-composed-policy 1\nmember x policy.member0.dsepol LineX\n", "line 2: weight 'x'");
  expectParseError("dse-composed-policy 1\nmember 0.5 policy.member0.dsepol LineX\n", "sum to");
  expectParseError("dse-composed-policy 1\nmember 1 policy.member0.dsepol\n", "line 2");
  expectParseError("dse-composed-policy 1\nmumble 1 policy.member0.dsepol LineX\n", "expected 'member'");
  // A member file that is not there cannot be read: IoError naming it.
  dse::writeFileAtomically(path, "dse-composed-policy 1\nmember 1 missing.dsepol LineX\n");
  try {
    (void)dse::loadComposedPolicy<Model>(path);
    ADD_FAILURE() << "no error";
  } catch (const dse::IoError& e) {
    EXPECT_NE(std::string(e.what()).find("missing.dsepol"), std::string::npos) << e.what();
  }
}

#ifdef DSE_FEWSHOT_TOOL
// The command-line tool on files a user would bring: .npy priors and demos, a reference set.
TEST(DseFewshotTool, LearnsFromFilesAndWritesLoadableResults) {
  Tiny tiny;
  const auto in = tiny.dir / "in", out = tiny.dir / "out";
  std::filesystem::create_directories(in);
  dse::saveTrajectoryDataset(skillData(tiny.chain, "LineX", 12, 31), in / "linex.npy");
  dse::saveTrajectoryDataset(skillData(tiny.chain, "CircleX", 12, 32), in / "circlex.npy");
  dse::saveTrajectoryDataset(tiny.demos, in / "demos.npy");
  dse::saveTrajectoryDataset(tiny.reference, in / "reference.npz");
  const std::string tool = DSE_FEWSHOT_TOOL;
  const std::string common = " --steps 100 --few-shot-steps 50 --rollouts 6 --inference-steps 4 --cache '" +
                             (tiny.dir / "cache").string() + "' --out '" + out.string() + "'";
  const std::string run = "'" + tool + "' --demos '" + (in / "demos.npy").string() + "' --prior '" +
                          (in / "linex.npy").string() + "' --prior '" + (in / "circlex.npy").string() +
                          "' --reference '" + (in / "reference.npz").string() + "'" + common + " > '" +
                          (tiny.dir / "log.txt").string() + "' 2>&1";
  ASSERT_EQ(std::system(run.c_str()), 0) << dse::readFile(tiny.dir / "log.txt");
  const auto composed = dse::loadComposedPolicy<Model>(out / "dse.composed");
  ASSERT_EQ(composed.weights.size(), 3);
  expectOnSimplex(composed.weights);
  EXPECT_EQ(composed.names.back(), "fewshot");
  const auto vanilla = dse::loadComposedPolicy<Model>(out / "vanilla.composed");
  EXPECT_EQ(vanilla.weights.size(), 2);
  const auto rollouts = dse::loadTrajectoryDataset(out / "rollouts-dse.npy");
  EXPECT_EQ(rollouts.count(), 6);
  EXPECT_EQ(rollouts.horizon(), 32);
  EXPECT_EQ(rollouts.dof(), 7);
  const std::string report = dse::readFile(out / "report.md");
  EXPECT_NE(report.find("Diffusion Score Equilibrium"), std::string::npos) << report;
  (void)dse::loadPolicy<Model>(out / "fewshot.dsepol");

  // A bad input is a clear error naming the file, with a non-zero exit.
  const auto bad = in / "bad.npy";
  dse::writeFileAtomically(bad, dse::readFile(in / "demos.npy").substr(0, 60));
  const std::string fail = "'" + tool + "' --demos '" + bad.string() + "' --prior '" + (in / "linex.npy").string() +
                           "'" + common + " > '" + (tiny.dir / "fail.txt").string() + "' 2>&1";
  EXPECT_NE(std::system(fail.c_str()), 0);
  EXPECT_NE(dse::readFile(tiny.dir / "fail.txt").find("bad.npy"), std::string::npos)
      << dse::readFile(tiny.dir / "fail.txt");
}
#endif

}  // namespace
