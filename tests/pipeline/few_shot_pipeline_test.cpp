// The few-shot pipeline end to end on a tiny configuration (seconds): prior library, cache,
// few-shot policy, both weight searches, scores, the composed-policy file and the dse-fewshot tool.
#include "dse/pipeline.hpp"

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <numeric>
#include <optional>
#include <span>
#include <sstream>
#include <string>
#include <vector>

#include "dse/data/prefix_equations.hpp"
#include "dse/diffusion/linear_constraint.hpp"
#include "dse/io/read_file.hpp"
#include "dse/kinematics/fr3.hpp"
#include "dse/persistence/composed_policy_file.hpp"
#include "dse/persistence/trajectory_dataset_file.hpp"
#include "scratch_directory.hpp"
#include "tiny_pipeline.hpp"

namespace {

using Model = dse::MlpDenoiser<float>;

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
  dse::test::ScratchDirectory scratch;
  std::filesystem::path dir = scratch.path();
  dse::SerialChain<double> chain = dse::fr3Chain<double>();
  dse::TrajectoryDataset demos = skillData(chain, "SpiralX", 4, 21);
  dse::TrajectoryDataset reference = skillData(chain, "SpiralX", 10, 22);
  std::vector<dse::TrajectoryDataset> fresh{skillData(chain, "SpiralX", 10, 23), skillData(chain, "SpiralX", 10, 24)};

  static dse::FewShotMemberOptions memberOptions(const dse::PriorLibrary& library) {
    dse::FewShotMemberOptions o;
    o.trained = library.options().training;
    o.trained.seed = 3;
    o.fine_tune.batch_size = 32;
    o.fine_tune.warmup_steps = 5;
    o.fine_tune_steps = {0, 10, 20};
    return o;
  }
  struct Outcome {
    dse::FewShotMembers members;
    dse::FewShotResult result;
  };
  Outcome run(dse::PriorLibrary& library, std::span<const dse::TrajectoryDataset> oracles = {},
              const std::function<void(dse::FewShotMemberOptions&)>& edit = {},
              const dse::FewShotOptions& options = tinyExperiment(),
              const std::vector<std::string>& prior_names = {"LineX", "CircleX"}, bool vanilla_beside = false) const {
    std::vector<dse::NamedPolicy> priors;
    std::vector<dse::BasePolicy> bases;
    for (const std::string& name : prior_names) {
      bases.push_back(library.base(name));
      priors.push_back({name, bases.back().policy});
    }
    const dse::FewShotExperiment experiment(chain, library.normalizer(), library.schedule(), options);
    dse::FewShotMemberOptions mo = memberOptions(library);
    if (edit) edit(mo);
    // With vanilla_beside, the vanilla composition is searched beside the trainings, as few_shot does.
    std::optional<dse::MethodResult> vanilla;
    std::function<void()> beside;
    if (vanilla_beside) beside = [&] { vanilla = experiment.vanillaComposition(priors, demos, nullptr); };
    dse::FewShotMembers m = dse::trainFewShotMembers(experiment, bases, demos, library.normalizer(), library.basis(),
                                                     library.schedule(), mo, library.cache(), "fewshot", beside);
    if (vanilla_beside) {
      EXPECT_TRUE(vanilla.has_value()) << "trainFewShotMembers did not run the work beside";
    }
    const dse::FewShotPolicies policies{priors,
                                        {"trained", m.trained},
                                        {"fine-tuned", m.fine_tuned},
                                        {"SpiralX demos", m.memberPolicy()},
                                        m.crossFitFolds()};
    dse::FewShotResult r = experiment.run(policies, demos, &reference, fresh, oracles, vanilla ? &*vanilla : nullptr);
    return {std::move(m), std::move(r)};
  }
};

TEST(FewShotPipeline, RunsEndToEndAndARerunReusesTheCache) {
  Tiny tiny;
  dse::PriorLibrary library(tiny.chain, dse::fr3ReadyPose(), tinyLibrary(tiny.dir / "cache"));
  ASSERT_EQ(dse::PriorLibrary::names().size(), 11u);
  EXPECT_EQ(library.data("Line+X/-Y").count(), 12);
  EXPECT_THROW((void)library.data("LineW"), dse::InvalidArgument);
  const auto [members, r] = tiny.run(library);
  // Misses: two priors, the trained policy, one fine-tune run per leave-one-out fold (its first
  // checkpoint is not there, so it runs and stores both, 10 and 20 steps), and the fine-tuned
  // policy at the chosen count (none when the prior itself, 0 steps, won).
  EXPECT_EQ(members.folds.size(), 4u);
  const int chosen = members.fine_tune_steps > 0 ? 1 : 0;
  EXPECT_EQ(library.cache().misses(), 3 + 4 + chosen);

  ASSERT_EQ(r.methods().size(), 5u);
  std::vector<std::string> ids;
  for (const dse::MethodResult* m : r.methods()) ids.push_back(m->id);
  EXPECT_EQ(ids, (std::vector<std::string>{"vanilla", "trained", "fine-tuned", "dse", "bound"}));
  EXPECT_GT(r.gamma, 0.0);
  ASSERT_EQ(r.vanilla.weights.size(), 2);
  ASSERT_EQ(r.dse.weights.size(), 3);
  ASSERT_EQ(r.bound.weights.size(), 3);
  expectOnSimplex(r.vanilla.weights);
  expectOnSimplex(r.dse.weights);
  expectOnSimplex(r.bound.weights);
  EXPECT_EQ(r.dse.members.back(), "SpiralX demos");
  EXPECT_EQ(r.floor.draws.size(), 2u);
  EXPECT_TRUE(std::isfinite(r.floor.sd));
  for (const dse::MethodResult* m : r.methods()) {
    EXPECT_TRUE(std::isfinite(m->mmd_fk)) << m->name;
    EXPECT_GT(m->mse, 0.0) << m->name;
    EXPECT_EQ(m->rollouts.rows(), 8);
    EXPECT_EQ(m->rollouts.cols(), 32 * 7);
    EXPECT_EQ(m->replays.rows(), tiny.demos.count());
    // The flange's distance at each rollout's first waypoint from its conditioning start (fresh[0], cycled).
    auto data = tiny.chain.makeData();
    double offset = 0.0;
    for (dse::Index i = 0; i < m->rollouts.rows(); ++i) {
      const Eigen::VectorXd q = m->rollouts.row(i).head(7).transpose();
      const Eigen::VectorXd s = tiny.fresh[0].trajectories().row(i % tiny.fresh[0].count()).head(7).transpose();
      offset += (tiny.chain.tipPose(data, q).translation() - tiny.chain.tipPose(data, s).translation()).norm() /
                static_cast<double>(m->rollouts.rows());
    }
    EXPECT_NEAR(m->start_offset, offset, 1e-12) << m->name;
    EXPECT_GT(m->start_offset, 0.0) << m->name;
  }
  for (const dse::MethodResult* m : {&r.vanilla, &r.dse, &r.bound}) {
    EXPECT_GT(m->evaluations, 0) << m->name;
    EXPECT_TRUE(std::isfinite(m->search_cost)) << m->name;
    EXPECT_TRUE(std::isfinite(m->search_cost_fresh)) << m->name;
    EXPECT_NE(m->search_cost, m->search_cost_fresh) << m->name << ": re-scored on the same tape";
  }
  // Fold k's member is the fine-tune of the closest prior on the demos less fold k's: its cache entry
  // was trained on exactly those bytes, never on the held-out demonstration.
  for (std::size_t k = 0; k < members.folds.size(); ++k) {
    const std::string kept = dse::dataFingerprint(dse::withoutDemos(tiny.demos, members.folds[k]));
    int entries = 0;
    for (const auto& entry : std::filesystem::directory_iterator(tiny.dir / "cache")) {
      const std::string file = entry.path().filename().string();
      if (entry.path().extension() != ".config" || file.rfind(dse::formatMessage("fewshot-fold", k, "-"), 0) != 0)
        continue;
      ++entries;
      EXPECT_NE(dse::readFile(entry.path()).find("\ndata.bytes = " + kept + "\n"), std::string::npos) << file;
    }
    EXPECT_EQ(entries, 2) << "fold " << k;
  }

  // A rerun: every model comes from the cache, and every number is the same.
  dse::PriorLibrary again(tiny.chain, dse::fr3ReadyPose(), tinyLibrary(tiny.dir / "cache"));
  EXPECT_EQ(again.normalizer(), library.normalizer());
  const auto [members2, r2] = tiny.run(again);
  // A rerun finds each of those, and each fold's two checkpoints separately.
  EXPECT_EQ(again.cache().hits(), 3 + 4 * 2 + chosen);
  EXPECT_EQ(again.cache().misses(), 0);
  for (std::size_t m = 0; m < r.methods().size(); ++m) {
    EXPECT_EQ(r2.methods()[m]->weights, r.methods()[m]->weights);
    EXPECT_EQ(r2.methods()[m]->mmd_fk, r.methods()[m]->mmd_fk);
    EXPECT_EQ(r2.methods()[m]->rollouts, r.methods()[m]->rollouts);
  }
}

// An oracle is DSE's members searched with DSE's held-out objective on its own set: its cost is that
// objective at its weights on its tape, and it is scored like every method.
TEST(FewShotPipeline, AnOracleSearchesDsesObjectiveOnItsOwnSet) {
  Tiny tiny;
  dse::PriorLibrary library(tiny.chain, dse::fr3ReadyPose(), tinyLibrary(tiny.dir / "cache"));
  const std::vector<dse::TrajectoryDataset> oracles{skillData(tiny.chain, "SpiralX", 3, 25),
                                                    skillData(tiny.chain, "SpiralX", 6, 26)};
  const auto [members, r] = tiny.run(library, oracles);
  ASSERT_EQ(r.oracles.size(), 2u);
  ASSERT_EQ(r.methods().size(), 7u);
  EXPECT_EQ(r.methods()[5], &r.oracles[0]);
  EXPECT_EQ(r.oracles[1].name, "Oracle (DSE's search on 6 independent trajectories)");
  const dse::FewShotExperiment experiment(tiny.chain, library.normalizer(), library.schedule(), tinyExperiment());
  std::vector<dse::AnyScoreModel<float>> dse_members{library.policy("LineX"), library.policy("CircleX"),
                                                     members.memberPolicy()};
  for (std::size_t k = 0; k < oracles.size(); ++k) {
    const dse::MethodResult& o = r.oracles[k];
    EXPECT_EQ(o.id, dse::formatMessage("oracle-", k + 1));
    // The rollouts alone: the method's scored rollouts, and the samples composedMmd scores, bit for bit.
    const std::uint64_t score_tape = dse::fewShotTapeSeed(tinyExperiment().seed, dse::FewShotTape::kScore);
    const dse::Batch<double> rollouts = experiment.sample(dse_members, o.weights, tiny.fresh[0], 8, score_tape);
    EXPECT_EQ(rollouts, o.rollouts) << o.name;
    dse::Batch<double> scored;
    EXPECT_NEAR(
        experiment.composedMmd(dse_members, o.weights, tiny.reference, r.gamma, 8, score_tape, &scored, &tiny.fresh[0]),
        o.mmd_fk, 1e-9 * (1.0 + std::abs(o.mmd_fk)))
        << o.name;
    EXPECT_EQ(scored, rollouts) << o.name;
    expectOnSimplex(o.weights);
    EXPECT_EQ(o.members, r.dse.members);
    EXPECT_GT(o.evaluations, 0);
    EXPECT_EQ(o.rollouts.rows(), 8);
    EXPECT_TRUE(std::isfinite(o.mmd_fk));
    std::vector<dse::Index> all(static_cast<std::size_t>(oracles[k].count()));
    std::iota(all.begin(), all.end(), dse::Index{0});
    const std::uint64_t tape = dse::fewShotTapeSeed(tinyExperiment().seed, dse::FewShotTape::kOracleSearch, k + 1);
    EXPECT_NEAR(experiment.heldOutScore(dse_members, o.weights, oracles[k], all, r.search_gamma, tape), o.search_cost,
                1e-9 * (1.0 + std::abs(o.search_cost)))
        << o.name;
    // Not the objective on the other oracle's set.
    std::vector<dse::Index> other(static_cast<std::size_t>(oracles[1 - k].count()));
    std::iota(other.begin(), other.end(), dse::Index{0});
    EXPECT_NE(experiment.heldOutScore(dse_members, o.weights, oracles[1 - k], other, r.search_gamma, tape),
              o.search_cost);
  }
  // In the bound's form: MMD-FK against the whole set from the scoring starts, at the score's gamma.
  dse::FewShotOptions bound_form = tinyExperiment();
  bound_form.oracle_form = dse::OracleForm::kBound;
  const auto [members_b, b] = tiny.run(library, oracles, {}, bound_form);
  ASSERT_EQ(b.oracles.size(), 2u);
  EXPECT_EQ(b.oracles[0].name, "Oracle (the bound's search on 3 independent trajectories)");
  for (std::size_t k = 0; k < oracles.size(); ++k) {
    const dse::MethodResult& o = b.oracles[k];
    expectOnSimplex(o.weights);
    const std::uint64_t tape = dse::fewShotTapeSeed(tinyExperiment().seed, dse::FewShotTape::kOracleSearch, k + 1);
    EXPECT_NEAR(experiment.composedMmd(dse_members, o.weights, oracles[k], b.gamma, 8, tape, nullptr, &tiny.fresh[0]),
                o.search_cost, 1e-9 * (1.0 + std::abs(o.search_cost)))
        << o.name;
  }
  // The oracles change nothing else.
  dse::PriorLibrary again(tiny.chain, dse::fr3ReadyPose(), tinyLibrary(tiny.dir / "cache"));
  const auto [members2, without] = tiny.run(again);
  for (std::size_t m = 0; m < without.methods().size(); ++m)
    EXPECT_EQ(without.methods()[m]->weights, r.methods()[m]->weights) << r.methods()[m]->name;
  dse::DemonstrationOptions d;
  d.horizon = 16;
  const std::vector<dse::TrajectoryDataset> shorter{
      dse::generateDemonstrations(tiny.chain, dse::fr3ReadyPose(), dse::mixtureByName("SpiralX"), 2, d)};
  EXPECT_THROW(tiny.run(again, shorter), dse::DimensionMismatch);
}

// The extended library: 52 priors, of which the paper's 11 are the same policies (the same data,
// normaliser, basis and cache keys) as in the paper's library.
TEST(FewShotPipeline, TheExtendedLibraryKeepsThePapersPriors) {
  Tiny tiny;
  dse::PriorLibraryOptions options = tinyLibrary(tiny.dir / "cache");
  dse::PriorLibrary paper(tiny.chain, dse::fr3ReadyPose(), options);
  options.extended = true;
  dse::PriorLibrary extended(tiny.chain, dse::fr3ReadyPose(), options);
  ASSERT_EQ(paper.allNames(), dse::PriorLibrary::names());
  ASSERT_EQ(extended.allNames().size(), 52u);
  EXPECT_EQ(std::vector<std::string>(extended.allNames().begin(), extended.allNames().begin() + 11),
            dse::PriorLibrary::names());
  EXPECT_EQ(extended.allNames()[11], "Line-X-Y-Z");
  EXPECT_EQ(extended.allNames().back(), "OscZ-a20");
  EXPECT_TRUE(extended.normalizer() == paper.normalizer());
  EXPECT_TRUE(extended.basis() == paper.basis());
  for (const std::string& name : dse::PriorLibrary::names()) {
    EXPECT_EQ(extended.config(name).text(), paper.config(name).text()) << name;
    EXPECT_EQ(extended.data(name).trajectories(), paper.data(name).trajectories()) << name;
  }
  EXPECT_THROW((void)paper.data("Line-X"), dse::InvalidArgument);
  // An extension prior's data is its skill's: a line along -X moves the flange along -X only.
  const dse::TrajectoryDataset& back = extended.data("Line-X");
  auto data = tiny.chain.makeData();
  const dse::Index last = back.horizon() - 1;
  const Eigen::Vector3d move =
      tiny.chain.tipPose(data, back.trajectories().row(0).segment(last * 7, 7).transpose()).translation() -
      tiny.chain.tipPose(data, back.trajectories().row(0).head(7).transpose()).translation();
  EXPECT_NEAR(move.x(), -0.15, 0.005) << move.transpose();
  EXPECT_NEAR(move.tail<2>().norm(), 0.0, 0.005) << move.transpose();
}

// screen_priors = K composes only the K priors whose score alone on the demos is lowest: every
// composing method's members are those priors (in the library's order) and the member.
TEST(FewShotPipeline, ScreeningKeepsThePriorsWithTheLowestScoresAlone) {
  Tiny tiny;
  dse::PriorLibraryOptions library_options = tinyLibrary(tiny.dir / "cache");
  library_options.extended = true;
  dse::PriorLibrary library(tiny.chain, dse::fr3ReadyPose(), library_options);
  const std::vector<std::string> names{"LineX", "CircleX", "Line-X", "CircleX-r3"};
  dse::FewShotOptions options = tinyExperiment();
  options.screen_priors = 2;
  const auto [members, r] = tiny.run(library, {}, {}, options, names);
  std::vector<dse::NamedPolicy> priors;
  for (const std::string& name : names) priors.push_back({name, library.policy(name)});
  const dse::FewShotExperiment experiment(tiny.chain, library.normalizer(), library.schedule(), options);
  const std::vector<double> scores = experiment.priorScores(priors, tiny.demos, r.search_gamma);
  std::vector<std::size_t> order{0, 1, 2, 3};
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return scores[a] < scores[b]; });
  std::vector<std::string> kept{names[std::min(order[0], order[1])], names[std::max(order[0], order[1])]};
  EXPECT_EQ(r.vanilla.members, kept);
  kept.push_back("SpiralX demos");
  EXPECT_EQ(r.dse.members, kept);
  EXPECT_EQ(r.bound.members, kept);
  ASSERT_EQ(r.dse.weights.size(), 3);
  expectOnSimplex(r.dse.weights);
  // The paper's in-sample search starts from the kept priors' scores.
  dse::FewShotOptions in_sample = options;
  in_sample.objective = dse::SearchObjective::kInSample;
  const auto screened_in_sample = tiny.run(library, {}, {}, in_sample, names).result;
  EXPECT_EQ(screened_in_sample.dse.members, kept);
  expectOnSimplex(screened_in_sample.dse.weights);
  // Keeping as many as there are priors, or 0, keeps them all.
  options.screen_priors = 4;
  EXPECT_EQ(tiny.run(library, {}, {}, options, names).result.vanilla.members, names);
  options.screen_priors = -1;
  EXPECT_THROW(dse::FewShotExperiment(tiny.chain, library.normalizer(), library.schedule(), options),
               dse::InvalidArgument);
}

// kChosen: DSE's member is the recipe with the lower held-out score over the same folds, and its
// folds are that recipe's.
TEST(FewShotPipeline, TheChosenMemberIsTheRecipeWithTheLowerHeldOutScore) {
  Tiny tiny;
  tiny.demos = skillData(tiny.chain, "LineZ", 6, 31);  // neither prior (LineX, CircleX) moves along z
  dse::PriorLibrary library(tiny.chain, dse::fr3ReadyPose(), tinyLibrary(tiny.dir / "cache"));
  std::vector<dse::FewShotMember> picked;
  for (const int trained_steps : {1, 2500}) {
    const auto [m, r] = tiny.run(library, {}, [&](dse::FewShotMemberOptions& o) {
      o.member = dse::FewShotMember::kChosen;
      o.choose_trained_from = 2;
      o.trained.steps = trained_steps;
      o.fine_tune_steps = {0};  // the closest prior itself
    });
    ASSERT_TRUE(std::isfinite(m.trained_score));
    const double fine_tuned = m.step_scores.at(0);
    EXPECT_EQ(m.member, m.trained_score < fine_tuned ? dse::FewShotMember::kTrained : dse::FewShotMember::kFineTuned)
        << trained_steps << " steps: trained " << m.trained_score << ", fine-tuned " << fine_tuned;
    picked.push_back(m.member);
    ASSERT_EQ(m.fold_members.size(), m.folds.size());
    for (std::size_t k = 0; k < m.folds.size(); ++k) {
      const bool is_prior = m.fold_members[k].model().parameters() == m.fine_tuned.model().parameters();
      EXPECT_EQ(is_prior, m.member == dse::FewShotMember::kFineTuned) << "fold " << k;
    }
    EXPECT_EQ(r.dse.members.size(), 3u);
  }
  EXPECT_EQ(picked[0], dse::FewShotMember::kFineTuned) << "a 1-step policy beat the prior";
  EXPECT_EQ(picked[1], dse::FewShotMember::kTrained) << "2500 steps on the demos did not beat a prior of another skill";
  // Below choose_trained_from the trained recipe is not tried.
  const auto [m, r] = tiny.run(library, {}, [](dse::FewShotMemberOptions& o) { o.choose_trained_from = 7; });
  EXPECT_TRUE(std::isnan(m.trained_score));
  EXPECT_EQ(m.member, dse::FewShotMember::kFineTuned);
  EXPECT_EQ(dse::fewShotMemberByName("chosen"), dse::FewShotMember::kChosen);
  EXPECT_THROW((void)dse::fewShotMemberByName("best"), dse::InvalidArgument);
  EXPECT_THROW(tiny.run(library, {}, [](dse::FewShotMemberOptions& o) { o.choose_trained_from = 1; }),
               dse::InvalidArgument);
}

// The cell's trainings run side by side, one per thread (IndependentTrainings): the same models,
// scores, member and weights as on one thread, to the bit, with the trained recipe's folds too.
TEST(FewShotPipeline, TrainingsSideBySideGiveTheResultsOfOneThread) {
  Tiny tiny;
  const auto runOn = [&](int threads) {
    dse::ThreadPool pool(threads);
    const dse::ThreadPoolScope scope(&pool);
    dse::PriorLibrary library(tiny.chain, dse::fr3ReadyPose(),
                              tinyLibrary(tiny.dir / ("cache-" + std::to_string(threads))));
    Tiny::Outcome outcome = tiny.run(library, {}, [](dse::FewShotMemberOptions& o) {
      o.choose_trained_from = 2;
      o.trained.steps = 60;
    });
    EXPECT_EQ(library.cache().misses(), 2 + 1 + 4 + (outcome.members.fine_tune_steps > 0 ? 1 : 0) + 4)
        << "two priors, the trained policy, four fold fine-tunes, the chosen one, four trained folds";
    return outcome;
  };
  const Tiny::Outcome one = runOn(1), two = runOn(2);
  EXPECT_EQ(one.members.trained.model().parameters(), two.members.trained.model().parameters());
  EXPECT_EQ(one.members.fine_tuned.model().parameters(), two.members.fine_tuned.model().parameters());
  ASSERT_EQ(one.members.fold_members.size(), 4u);
  ASSERT_EQ(two.members.fold_members.size(), 4u);
  for (std::size_t k = 0; k < 4; ++k)
    EXPECT_EQ(one.members.fold_members[k].model().parameters(), two.members.fold_members[k].model().parameters())
        << "fold " << k;
  EXPECT_EQ(one.members.step_scores, two.members.step_scores);
  EXPECT_EQ(one.members.trained_score, two.members.trained_score);
  EXPECT_TRUE(std::isfinite(one.members.trained_score));
  EXPECT_EQ(one.members.member, two.members.member);
  EXPECT_EQ(one.result.dse.weights, two.result.dse.weights);
  EXPECT_EQ(one.result.dse.mmd_fk, two.result.dse.mmd_fk);
}

// The vanilla composition searched beside the trainings (vanillaComposition, as few_shot runs it)
// is the one run() finds itself, to the bit, and so is everything after it; with screening too.
TEST(FewShotPipeline, TheVanillaSearchBesideTheTrainingsIsTheOneRunFinds) {
  Tiny tiny;
  dse::ThreadPool pool(2);
  const dse::ThreadPoolScope scope(&pool);
  for (const int screen : {0, 1}) {
    dse::FewShotOptions options = tinyExperiment();
    options.screen_priors = screen;
    const auto runWith = [&](bool beside) {
      dse::PriorLibrary library(tiny.chain, dse::fr3ReadyPose(),
                                tinyLibrary(tiny.dir / dse::formatMessage("cache-", screen, "-", beside)));
      return tiny.run(library, {}, {}, options, {"LineX", "CircleX"}, beside).result;
    };
    const dse::FewShotResult in_run = runWith(false), beside = runWith(true);
    EXPECT_EQ(in_run.vanilla.members, beside.vanilla.members) << "screen " << screen;
    EXPECT_EQ(beside.vanilla.members.size(), screen == 0 ? 2u : 1u);
    EXPECT_EQ(in_run.vanilla.weights, beside.vanilla.weights) << "screen " << screen;
    // One prior kept has nothing to search: its costs are NaN on both sides.
    const auto same = [](double a, double b) { return (std::isnan(a) && std::isnan(b)) || a == b; };
    EXPECT_TRUE(same(in_run.vanilla.search_cost, beside.vanilla.search_cost));
    EXPECT_TRUE(same(in_run.vanilla.search_cost_fresh, beside.vanilla.search_cost_fresh));
    EXPECT_EQ(std::isnan(beside.vanilla.search_cost), screen == 1);
    EXPECT_EQ(in_run.vanilla.evaluations, beside.vanilla.evaluations);
    EXPECT_EQ(in_run.vanilla.mmd_fk, beside.vanilla.mmd_fk);
    EXPECT_TRUE(std::isfinite(beside.vanilla.mmd_fk));
    EXPECT_EQ(in_run.dse.members, beside.dse.members);
    EXPECT_EQ(in_run.dse.weights, beside.dse.weights);
    EXPECT_EQ(in_run.dse.mmd_fk, beside.dse.mmd_fk);
  }
  // run() refuses a vanilla composition of a prior it does not have.
  dse::PriorLibrary library(tiny.chain, dse::fr3ReadyPose(), tinyLibrary(tiny.dir / "cache-0-0"));
  const dse::FewShotExperiment experiment(tiny.chain, library.normalizer(), library.schedule(), tinyExperiment());
  const std::vector<dse::NamedPolicy> priors{{"LineX", library.policy("LineX")},
                                             {"CircleX", library.policy("CircleX")}};
  dse::MethodResult stranger = experiment.vanillaComposition(priors, tiny.demos, nullptr);
  EXPECT_EQ(stranger.members, (std::vector<std::string>{"LineX", "CircleX"}));
  stranger.members = {"LineX", "LineY"};
  const dse::FewShotPolicies policies{
      priors, {"trained", priors[0].model}, {"fine-tuned", priors[0].model}, {"member", priors[0].model}, {}};
  dse::FewShotOptions in_sample = tinyExperiment();
  in_sample.objective = dse::SearchObjective::kInSample;
  const dse::FewShotExperiment in_sample_experiment(tiny.chain, library.normalizer(), library.schedule(), in_sample);
  EXPECT_THROW((void)in_sample_experiment.run(policies, tiny.demos, nullptr, {}, {}, &stranger), dse::InvalidArgument);
  EXPECT_THROW((void)experiment.vanillaComposition({}, tiny.demos, nullptr), dse::InvalidArgument);
  EXPECT_THROW((void)experiment.vanillaComposition(priors, tiny.demos.select(std::vector<dse::Index>{0}), nullptr),
               dse::InvalidArgument);
}

// A fine-tune's checkpoint after s steps is the policy of a run of s steps: one run serves every
// candidate step count.
TEST(FewShotPipeline, FineTuneCheckpointsAreThePoliciesOfShorterRuns) {
  Tiny tiny;
  dse::PriorLibrary library(tiny.chain, dse::fr3ReadyPose(), tinyLibrary({}));
  const dse::PipelinePolicy& base = library.policy("LineX");
  dse::FineTuneOptions o;
  o.batch_size = 16;
  o.warmup_steps = 4;
  std::vector<dse::Vector<float>> long_run, short_run;
  dse::fineTunePolicy(base, tiny.demos, o, {0, 6, 12},
                      [&](int, const dse::PipelinePolicy& p) { long_run.push_back(p.model().parameters()); });
  dse::fineTunePolicy(base, tiny.demos, o, {6},
                      [&](int, const dse::PipelinePolicy& p) { short_run.push_back(p.model().parameters()); });
  ASSERT_EQ(long_run.size(), 3u);
  EXPECT_EQ(long_run[0], base.model().parameters());
  EXPECT_EQ(long_run[1], short_run.at(0));
  EXPECT_NE(long_run[1], long_run[2]);
  EXPECT_NE(long_run[1], long_run[0]);
  EXPECT_THROW(dse::fineTunePolicy(base, tiny.demos, o, {6, 3}, [](int, const dse::PipelinePolicy&) {}),
               dse::InvalidArgument);
}

// Training with bfloat16 products is another configuration (its own cache entries; float keys
// unchanged, so the float caches stay valid) and another, nearby policy, handed back in float.
TEST(FewShotPipeline, Bfloat16TrainingProductsAreAnotherCacheKeyAndANearbyPolicy) {
  Tiny tiny;
  dse::PriorLibrary library(tiny.chain, dse::fr3ReadyPose(), tinyLibrary({}));
  dse::PolicyTrainingOptions t = library.options().training;
  t.steps = 20;
  dse::PolicyTrainingOptions bf16 = t;
  bf16.bfloat16_products = true;
  const auto key = [&](const dse::PolicyTrainingOptions& o) {
    return dse::policyTrainingConfig(tiny.demos, library.normalizer(), library.basis(), library.schedule(), o).text();
  };
  EXPECT_EQ(key(t).find("products"), std::string::npos);
  EXPECT_NE(key(bf16).find("products = bfloat16\n"), std::string::npos);
  const auto without_products = [](std::string text) {
    return text.erase(text.find("products = bfloat16\n"), std::string("products = bfloat16\n").size());
  };
  EXPECT_EQ(without_products(key(bf16)), key(t));
  dse::FineTuneOptions fine, fine_bf16;
  fine_bf16.bfloat16_products = true;
  EXPECT_NE(dse::fineTuneConfig({}, tiny.demos, fine, 5).text(),
            dse::fineTuneConfig({}, tiny.demos, fine_bf16, 5).text());

  const auto train = [&](const dse::PolicyTrainingOptions& o) {
    return dse::trainPolicy(tiny.demos, library.normalizer(), library.basis(), library.schedule(), o);
  };
  const dse::PipelinePolicy a = train(t), b = train(bf16);
  EXPECT_FALSE(b.model().bfloat16TrainingProducts());
  dse::Rng init(t.seed);  // trainPolicy's initial parameters
  const dse::Vector<float> start = dse::MlpDenoiser<float>(a.model().architecture(), init).parameters();
  const double moved = (a.model().parameters() - start).norm();
  const double apart = (b.model().parameters() - a.model().parameters()).norm();
  EXPECT_GT(apart, 0.0);
  EXPECT_LT(apart, 0.05 * moved) << "bfloat16 training moved the parameters " << apart << " from float's, which moved "
                                 << moved;
  std::vector<dse::Vector<float>> checkpoints;
  dse::fineTunePolicy(a, tiny.demos, fine_bf16, {3}, [&](int, const dse::PipelinePolicy& p) {
    EXPECT_FALSE(p.model().bfloat16TrainingProducts());
    checkpoints.push_back(p.model().parameters());
  });
  EXPECT_EQ(checkpoints.size(), 1u);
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
  EXPECT_THROW(dse::FewShotExperiment(tiny.chain, library.normalizer(), library.schedule(),
                                      opts([](auto& o) { o.member_check_tapes = 0; })),
               dse::InvalidArgument);
  // Corrector options are the sampler's to check, at construction: MALA needs an energy policies lack.
  EXPECT_THROW(dse::FewShotExperiment(tiny.chain, library.normalizer(), library.schedule(), opts([](auto& o) {
                                        o.corrector = {dse::CorrectorKind::kMala, 1, 0.1, 1};
                                      })),
               dse::InvalidArgument);
  EXPECT_THROW(dse::FewShotExperiment(tiny.chain, library.normalizer(), library.schedule(), opts([](auto& o) {
                                        o.corrector = {dse::CorrectorKind::kHmc, 1, 0.1, 0};
                                      })),
               dse::InvalidArgument);
  dse::FewShotOptions in_sample = tinyExperiment();
  in_sample.objective = dse::SearchObjective::kInSample;
  const dse::FewShotExperiment experiment(tiny.chain, library.normalizer(), library.schedule(), in_sample);
  const dse::PipelinePolicy prior = library.policy("LineX");
  const auto policies = [&](std::vector<dse::NamedPolicy> priors, const dse::PipelinePolicy& member) {
    return dse::FewShotPolicies{std::move(priors), {"t", member}, {"f", member}, {"m", member}, {}};
  };
  EXPECT_THROW(experiment.run(policies({}, prior), tiny.demos, nullptr), dse::InvalidArgument);
  // An oracle in the bound's form scores against the reference's starts and gamma: none, no oracle.
  dse::FewShotOptions bound_form = in_sample;
  bound_form.oracle_form = dse::OracleForm::kBound;
  const std::vector<dse::TrajectoryDataset> oracle{tiny.reference};
  EXPECT_THROW(dse::FewShotExperiment(tiny.chain, library.normalizer(), library.schedule(), bound_form)
                   .run(policies({{"p", prior}}, prior), tiny.demos, nullptr, {}, oracle),
               dse::InvalidArgument);
  EXPECT_THROW(experiment.run(policies({{"p", prior}}, prior), tiny.demos.select(std::vector<dse::Index>{0}), nullptr),
               dse::InvalidArgument);
  // A policy trained under another normaliser cannot join the composition.
  dse::PolicyTrainingOptions t = library.options().training;
  t.steps = 5;
  const dse::PipelinePolicy stranger =
      dse::trainPolicy(tiny.demos, dse::Normalizer::fit(dse::Normalizer::Kind::kGaussian, tiny.demos.trajectories(), 7),
                       library.basis(), library.schedule(), t);
  EXPECT_THROW(experiment.run(policies({{"p", prior}}, stranger), tiny.demos, nullptr), dse::InvalidArgument);
  // So can a policy in another temporal basis, even with the same normaliser and shapes.
  const dse::TemporalBasis other = library.basis().withStandardization({});
  const dse::PipelinePolicy elsewhere =
      dse::trainPolicy(tiny.demos, library.normalizer(), other, library.schedule(), t);
  try {
    const std::vector<dse::AnyScoreModel<float>> members{prior, elsewhere};
    (void)dse::DynamicComposition<float>(members, Eigen::VectorXd::Constant(2, 0.5));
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
  composed.weights.resize(2);
  composed.weights << 0.1 + 0.2, 1.0 - (0.1 + 0.2);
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
  const std::string common =
      " --steps 100 --few-shot-steps 50 --fine-tune-steps 0 10 20 --rollouts 6 --inference-steps 4 --cache '" +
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
  // DSE's member and both baselines are policies a user can load and sample on their own.
  const auto member = dse::loadPolicy<Model>(out / "fewshot.dsepol");
  const auto trained = dse::loadPolicy<Model>(out / "trained.dsepol");
  const auto fine_tuned = dse::loadPolicy<Model>(out / "fine-tuned.dsepol");
  EXPECT_EQ(member.model().parameters(), fine_tuned.model().parameters());  // the default member
  EXPECT_NE(trained.model().parameters(), fine_tuned.model().parameters());
  EXPECT_EQ(composed.members.back().model().parameters(), member.model().parameters());

  // A bad input is a clear error naming the file, with a non-zero exit.
  const auto bad = in / "bad.npy";
  dse::writeFileAtomically(bad, dse::readFile(in / "demos.npy").substr(0, 60));
  const std::string fail = "'" + tool + "' --demos '" + bad.string() + "' --prior '" + (in / "linex.npy").string() +
                           "'" + common + " > '" + (tiny.dir / "fail.txt").string() + "' 2>&1";
  EXPECT_NE(std::system(fail.c_str()), 0);
  EXPECT_NE(dse::readFile(tiny.dir / "fail.txt").find("bad.npy"), std::string::npos)
      << dse::readFile(tiny.dir / "fail.txt");

#ifdef DSE_REPLAN_TOOL
  // dse-replan on the composed policy just written: batch-1 replanning from the FR3 ready pose.
  const auto replan = [&](const std::string& args, const std::string& log) {
    const std::string command =
        "'" + std::string(DSE_REPLAN_TOOL) + "' " + args + " > '" + (tiny.dir / log).string() + "' 2>&1";
    return std::system(command.c_str());
  };
  const int ticks = 6, execute = 4;
  const dse::Index dof = 7;
  const std::uint64_t seed = 5;
  // --commit 0: every plan conditioned on q alone (the default, committing the path, is below).
  const std::string policy =
      "--policy '" + (out / "dse.composed").string() + "' --ticks 6 --execute 4 --seed 5 --commit 0";
  ASSERT_EQ(
      replan(policy + " --out '" + (out / "replan.npy").string() + "' --plans '" + (out / "plans.npy").string() + "'",
             "replan.txt"),
      0)
      << dse::readFile(tiny.dir / "replan.txt");
  const std::string replan_log = dse::readFile(tiny.dir / "replan.txt");
  EXPECT_NE(replan_log.find("over 6 ticks: p50 "), std::string::npos) << replan_log;
  // The loop allocates nothing (counted on glibc builds without a sanitizer).
  EXPECT_TRUE(replan_log.find("heap allocations in the loop: 0\n") != std::string::npos ||
              replan_log.find("heap allocations in the loop: not counted") != std::string::npos)
      << replan_log;
  const auto path = dse::loadTrajectoryDataset(out / "replan.npy");
  const auto plans = dse::loadTrajectoryDataset(out / "plans.npy");
  ASSERT_EQ(path.count(), 1);
  ASSERT_EQ(path.horizon(), ticks * execute + 1);
  ASSERT_EQ(path.dof(), dof);
  ASSERT_EQ(plans.count(), ticks);
  ASSERT_EQ(plans.horizon(), 32);
  ASSERT_EQ(plans.dof(), dof);
  const auto waypoint = [&](const dse::TrajectoryDataset& set, dse::Index i, dse::Index k) {
    return set.trajectories().row(i).segment(k * dof, dof).transpose();
  };
  for (dse::Index j = 0; j < dof; ++j)  // exactly the start
    EXPECT_EQ(path.trajectories()(0, j), dse::fr3ReadyPose()[j]) << "joint " << j;
  EXPECT_TRUE(path.trajectories().allFinite());
  int outside = 0;
  for (dse::Index k = 0; k < path.horizon(); ++k)
    for (dse::Index j = 0; j < dof; ++j) {
      const double x = path.trajectories()(0, k * dof + j);
      outside += x < tiny.chain.lowerLimits()[j] || x > tiny.chain.upperLimits()[j];
    }
  EXPECT_EQ(outside, 0) << "executed waypoint entries outside the FR3's joint limits";
  // Executing: tick t moves the robot along waypoints 1..K of its plan, and the next tick plans
  // from waypoint K.
  for (int t = 0; t < ticks; ++t)
    for (int k = 1; k <= execute; ++k)
      ASSERT_EQ(Eigen::VectorXd(waypoint(path, 0, t * execute + k)), Eigen::VectorXd(waypoint(plans, t, k)))
          << "tick " << t << ", waypoint " << k;
  // Replanning: tick t's plan is the composed policy's batch-1 sample conditioned on where the
  // executed path is at tick t (waypoint t K), drawn as the pipeline draws it (observation
  // normalised in double then float, DDIM 10 trailing, clip 4, decoded, denormalised) on the tape
  // of seed Rng(seed, t)().
  // The default network is the members fused into one (FusedMlpComposition); --network members
  // samples them one by one, as the weight search did, --network half fuses them with half-
  // precision weights and --network bf16 with bfloat16 products. Each run's plans are that
  // composition's samples.
  const dse::PipelinePolicy& first = composed.members.front();
  const dse::FewShotExperiment experiment(tiny.chain, first.normalizer(), first.schedule(), dse::FewShotOptions{});
  const auto expectPlansOf = [&](const auto& composition, const dse::TrajectoryDataset& run_path,
                                 const dse::TrajectoryDataset& run_plans, const std::string& network) {
    for (int t = 0; t < ticks; ++t) {
      const dse::NoiseTape<float> tape(experiment.plan(), 1, first.actionDim(),
                                       dse::Rng(seed, static_cast<std::uint64_t>(t))());
      dse::Batch<double> obs = waypoint(run_path, 0, t * execute).transpose();
      first.normalizer().normalize<double>(obs);
      const dse::Batch<float> obs_f = obs.cast<float>();
      dse::Batch<float> x(1, first.actionDim());
      dse::sample(composition, experiment.plan(), tape, obs_f, x);
      dse::Batch<double> joints = first.basis().decode<double>(x.cast<double>());
      first.normalizer().denormalize<double>(joints);
      EXPECT_LE((joints.row(0) - run_plans.trajectories().row(t)).cwiseAbs().maxCoeff(), 1e-12)
          << network << ", tick " << t;
    }
  };
  expectPlansOf(composed.fusedComposition(), path, plans, "fused");
  for (const std::string network : {"members", "half", "bf16"}) {
    ASSERT_EQ(replan(policy + " --network " + network + " --out '" + (out / (network + ".npy")).string() +
                         "' --plans '" + (out / (network + "-plans.npy")).string() + "'",
                     network + ".txt"),
              0)
        << dse::readFile(tiny.dir / (network + ".txt"));
    EXPECT_NE(dse::readFile(tiny.dir / (network + ".txt")).find("; network " + network + "\n"), std::string::npos);
    const auto run_path = dse::loadTrajectoryDataset(out / (network + ".npy"));
    const auto run_plans = dse::loadTrajectoryDataset(out / (network + "-plans.npy"));
    if (network == "members")
      expectPlansOf(composed.composition(), run_path, run_plans, network);
    else if (network == "half")
      expectPlansOf(composed.fusedComposition<Eigen::half>(), run_path, run_plans, network);
    else
      expectPlansOf(composed.fusedComposition<Eigen::bfloat16>(), run_path, run_plans, network);
    // From the same start, the first plan is the fused one's up to float rounding (members), the
    // weights' rounding to half (half) or the products' to bfloat16 (bf16): differences in rad.
    const double first_plan_gap = (run_plans.trajectories().row(0) - plans.trajectories().row(0)).cwiseAbs().maxCoeff();
    std::cout << "dse-replan --network " << network << ": first plan within " << first_plan_gap
              << " rad of the fused one\n";
    EXPECT_LE(first_plan_gap, network == "members" ? 1e-4 : 2e-2) << network;
  }
  // Smoothness. Within a plan the steps are the policy's imitation of its data's: at most 1.5 times
  // the largest per-waypoint step of the priors' data and the demos (this run: 0.073 rad, the
  // data's largest 0.121; 0.091 at most over seeds 1..40). Across a replan the robot goes from q
  // to the new plan's waypoint 1, which adds how far the plan's waypoint 0 is from q. These members
  // are trained for 100 (few-shot: 50) steps and barely condition on q (waypoint 0 a median 0.5 rad
  // off; across-replan steps 0.72 rad here, up to 1.02 over seeds 1..40 of these 6 ticks; 10 of
  // the pipeline's 6000-step priors composed: median 0.04 rad), so that bound, 1.5 rad, catches
  // divergence, not drift.
  double data_step = 0.0;
  for (const char* file : {"linex.npy", "circlex.npy", "demos.npy"}) {
    const auto data = dse::loadTrajectoryDataset(in / file);
    for (dse::Index i = 0; i < data.count(); ++i)
      for (dse::Index k = 0; k + 1 < data.horizon(); ++k)
        data_step = std::max(data_step, (waypoint(data, i, k + 1) - waypoint(data, i, k)).cwiseAbs().maxCoeff());
  }
  double within = 0.0, across = 0.0;
  for (dse::Index k = 0; k + 1 < path.horizon(); ++k) {
    const double step = (waypoint(path, 0, k + 1) - waypoint(path, 0, k)).cwiseAbs().maxCoeff();
    double& largest = k % execute == 0 ? across : within;
    largest = std::max(largest, step);
  }
  EXPECT_GT(data_step, 0.05);
  EXPECT_LE(within, 1.5 * data_step) << "the data's largest step " << data_step;
  EXPECT_LE(across, 1.5);
  // Bit-identical on two threads.
  ASSERT_EQ(replan(policy + " --threads 2 --out '" + (out / "replan2.npy").string() + "'", "replan2.txt"), 0)
      << dse::readFile(tiny.dir / "replan2.txt");
  EXPECT_EQ(dse::loadTrajectoryDataset(out / "replan2.npy").trajectories(), path.trajectories());

  // Committing the executed path (the default): tick t's plan starts where the episode started,
  // conditioned there, on the path executed so far up to q (waypoint tK), exact at both ends and
  // within the tolerance between; the robot executes the plan's waypoints after q. The plans are
  // the constrained sampler's, recomputed here.
  const std::string committing = "--policy '" + (out / "dse.composed").string() + "' --ticks 6 --execute 4 --seed 5";
  ASSERT_EQ(replan(committing + " --out '" + (out / "committed.npy").string() + "' --plans '" +
                       (out / "committed-plans.npy").string() + "' --demos '" + (in / "demos.npy").string() + "'",
                   "committed.txt"),
            0)
      << dse::readFile(tiny.dir / "committed.txt");
  const std::string committed_log = dse::readFile(tiny.dir / "committed.txt");
  EXPECT_NE(committed_log.find("plans start on up to 28 committed waypoints of the executed path"), std::string::npos)
      << committed_log;
  EXPECT_TRUE(committed_log.find("heap allocations in the loop: 0\n") != std::string::npos ||
              committed_log.find("heap allocations in the loop: not counted") != std::string::npos)
      << committed_log;
  EXPECT_NE(committed_log.find("executed / demos: largest step across a replan "), std::string::npos) << committed_log;
  const auto committed = dse::loadTrajectoryDataset(out / "committed.npy");
  const auto committed_plans = dse::loadTrajectoryDataset(out / "committed-plans.npy");
  ASSERT_EQ(committed.horizon(), ticks * execute + 1);
  ASSERT_EQ(committed_plans.count(), ticks);
  const dse::FusedMlpComposition<float> fused = composed.fusedComposition();
  for (int t = 0; t < ticks; ++t) {
    const dse::Index now = static_cast<dse::Index>(t) * execute, m = now + 1;
    const dse::PrefixEquations prefix(first.basis(), first.normalizer(), m);
    dse::LinearConstraint<float> constraint(prefix.matrix(), 1, prefix.softness(0.03, {0, m - 1}));
    prefix.targets<float>(committed.trajectories().leftCols(m * dof), constraint.targets());
    const dse::NoiseTape<float> tape(experiment.plan(), 1, first.actionDim(),
                                     dse::Rng(seed, static_cast<std::uint64_t>(t))());
    dse::Batch<double> obs = waypoint(committed, 0, 0).transpose();
    first.normalizer().normalize<double>(obs);
    dse::Batch<float> x(1, first.actionDim());
    dse::Sampler<dse::FusedMlpComposition<float>>(experiment.plan())
        .sample(fused, tape, obs.cast<float>(), constraint, x);
    dse::Batch<double> joints = first.basis().decode<double>(x.cast<double>());
    first.normalizer().denormalize<double>(joints);
    EXPECT_LE((joints.row(0) - committed_plans.trajectories().row(t)).cwiseAbs().maxCoeff(), 1e-12) << "tick " << t;
    // Exact where the episode started and where the robot is (float rounding of the coefficients).
    EXPECT_LE((waypoint(committed_plans, t, 0) - waypoint(committed, 0, 0)).cwiseAbs().maxCoeff(), 1e-5) << t;
    EXPECT_LE((waypoint(committed_plans, t, now) - waypoint(committed, 0, now)).cwiseAbs().maxCoeff(), 1e-5) << t;
    for (int k = 1; k <= execute; ++k)
      EXPECT_EQ(Eigen::VectorXd(waypoint(committed, 0, now + k)),
                Eigen::VectorXd(waypoint(committed_plans, t, now + k)))
          << "tick " << t << ", waypoint " << k;
  }
  // The hand-overs join: from q the robot steps to the plan's next waypoint, no further than
  // within a plan (this run: 0.035 rad, against 0.77 across a replan conditioned on q alone).
  double committed_within = 0.0, committed_across = 0.0;
  for (dse::Index k = 0; k + 1 < committed.horizon(); ++k) {
    const double step = (waypoint(committed, 0, k + 1) - waypoint(committed, 0, k)).cwiseAbs().maxCoeff();
    double& largest = k % execute == 0 ? committed_across : committed_within;
    largest = std::max(largest, step);
  }
  std::cout << "dse-replan committing the path: largest step within a plan " << committed_within
            << " rad, across a replan " << committed_across << " (conditioned on q alone: " << across << ")\n";
  EXPECT_LE(committed_across, 1.5 * data_step) << "the data's largest step " << data_step;
  EXPECT_LT(committed_across, across);
  // --commit out of range: a clear error.
  EXPECT_NE(replan(committing + " --commit 29", "replan_commit.txt"), 0);
  EXPECT_NE(dse::readFile(tiny.dir / "replan_commit.txt").find("--commit 29 is outside [0, 28]"), std::string::npos)
      << dse::readFile(tiny.dir / "replan_commit.txt");

  // A start of the wrong number of joints: a clear error naming the file.
  dse::saveTrajectoryDataset(dse::TrajectoryDataset(dse::Batch<double>::Zero(1, 2 * 6), 2), in / "start6.npy");
  EXPECT_NE(replan(policy + " --start '" + (in / "start6.npy").string() + "'", "replan_bad.txt"), 0);
  const std::string bad_log = dse::readFile(tiny.dir / "replan_bad.txt");
  EXPECT_NE(bad_log.find("dse-replan: " + (in / "start6.npy").string() + ": waypoints of 6 joints"), std::string::npos)
      << bad_log;
  EXPECT_EQ(replan("--help", "replan_help.txt"), 0);
  EXPECT_NE(dse::readFile(tiny.dir / "replan_help.txt").find("--execute"), std::string::npos);
  EXPECT_NE(replan(policy + " --no-such-option", "replan_unknown.txt"), 0);
#endif
}
#endif

}  // namespace
