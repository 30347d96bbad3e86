// Few-shot learning of new movements on the FR3 by composing diffusion policies: the paper's
// experiments (§IV-D) end to end, on the held-out protocol of docs/reproduction.md.
//
// Quick (the README's main command): SpiralX from 5 demonstrations, priors Line+X/+Y and CircleX,
// one seed. --full: every novel skill of the paper's Tables II and III at 5/15/40 (simulated) and
// 5/15 (noisy) demonstrations over 3 seeds; --study: the few-shot study, 2, 3 and 5 demonstrations
// over 10 seeds. Models are cached under --cache keyed by their full configuration.
//
// For each (skill, demos, seed): the vanilla composition, the policy trained on the demos, the
// fine-tuned prior, DSE and the bound (dse/pipeline/few_shot_experiment.hpp), scored by MMD-FK of
// 50 rollouts against 50 held-out trajectories of the skill, beside the floor. Writes to --out:
// results.md, runs.csv (every run and method), paths-<skill>.png; with --view also view-<skill>.html, the
// 3-D viewer page of the same demos and rollouts beside the reference (dse/view/view_page.hpp).
#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include "common/corrector_cli.hpp"
#include "common/member_cli.hpp"
#include "common/process_ranks.hpp"
#include "common/sampling_cli.hpp"
#include "dse/dse.hpp"
#include "dse/pipeline/rollout_figures.hpp"
#include "dse/view/view_page.hpp"
#include "path_plot.hpp"
#include "report.hpp"

namespace {

struct NovelSkill {
  std::string name;
  std::vector<std::string> priors;
  std::vector<dse::Index> demo_counts;
  bool noisy = false;  // hand-guided-like demonstrations (paper Table III)
};

std::vector<NovelSkill> paperSkills() {
  const std::vector<std::string> base = dse::PriorLibrary::baseNames();
  return {{"SpiralX", {"Line+X/+Y", "CircleX"}, {5, 15, 40}, false},
          {"Step", base, {5, 15, 40}, false},
          {"OscX+LineXZ", base, {5, 15, 40}, false},
          {"SMotion", base, {5, 15}, true},
          {"Spring", base, {5, 15}, true}};
}

// A prior's rollouts against 50 held-out trajectories of the prior, conditioned on the starts of
// another 50, which also give the floor (the policy-quality gate).
struct PriorGate {
  std::string name;
  dse::PolicyQuality quality;
  dse::Batch<double> data, rollouts;
};

PriorGate gatePrior(dse::PriorLibrary& library, const dse::SerialChain<double>& chain, const std::string& name,
                    const dse::FewShotOptions& options) {
  const auto& names = library.allNames();
  const auto i = static_cast<std::uint64_t>(std::find(names.begin(), names.end(), name) - names.begin());
  dse::DemonstrationOptions demo = library.options().demonstrations;
  demo.seed = dse::FewShotSeedPlan::priorReference(i);
  const dse::TrajectoryDataset reference =
      dse::generateDemonstrations(chain, dse::fr3ReadyPose(), dse::mixtureByName(name), 50, demo);
  demo.seed = dse::FewShotSeedPlan::priorFresh(i);
  const dse::TrajectoryDataset fresh =
      dse::generateDemonstrations(chain, dse::fr3ReadyPose(), dse::mixtureByName(name), 50, demo);
  const dse::FewShotExperiment experiment(chain, library.normalizer(), library.schedule(), options);
  PriorGate gate{name, {}, library.data(name).trajectories(), {}};
  gate.rollouts = experiment.sample({library.policy(name)}, Eigen::VectorXd::Ones(1), fresh, 50,
                                    dse::fewShotTapeSeed(options.seed, dse::FewShotTape::kScore, i));
  gate.quality = dse::assessPolicyQuality(chain, gate.rollouts, reference.trajectories(), &fresh.trajectories());
  return gate;
}

std::string priorTable(const std::vector<PriorGate>& gates) {
  std::string md =
      "| prior | roughness ratio | path error [mm] (floor) | MMD-FK (floor) | p-value (floor) | gate |\n"
      "|---|---|---|---|---|---|\n";
  char row[256];
  for (const PriorGate& g : gates) {
    const dse::PolicyQuality& q = g.quality;
    std::snprintf(row, sizeof row, "| %s | %.2f | %.1f (%.1f) | %.4f (%.4f) | %.3f (%.3f) | %s |\n", g.name.c_str(),
                  q.roughness_ratio, 1e3 * q.path_error, 1e3 * q.path_error_floor, q.mmd, q.mmd_floor, q.p_value,
                  q.p_value_floor, q.passes() ? "passes" : "FAILS");
    md += row;
  }
  return md +
         "\nEach prior's 50 rollouts (DDIM as the experiments) against 50 held-out trajectories of the prior, "
         "conditioned on the starts of another 50 held-out trajectories, which scored the same way give the "
         "floor. Gate: roughness ratio <= 3 and permutation p > 0.05 (1000 permutations).\n";
}

double seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

dse::DemonstrationOptions demoOptions(bool noisy, std::uint64_t seed) {
  dse::DemonstrationOptions o;
  o.horizon = 32;
  o.seed = seed;
  if (noisy) {
    o.joint_noise = 0.002;   // rad
    o.timing_jitter = 0.15;  // relative
  }
  return o;
}

}  // namespace

int main(int argc, char** argv) try {
  const dse_tools::ProcessRanks ranks(&argc, &argv);
  CLI::App app{"Few-shot learning of new FR3 movements by composing diffusion policies (DSE)"};
  std::string skill = "SpiralX", objective = "held-out";
  std::vector<dse::Index> demo_counts{5};
  int seeds = 1, floor_draws = 5;
  bool full = false, study = false, priors_only = false;
  int prior_steps = 6000;
  std::string basis = "dct", library_kind = "paper";
  dse::PolicyTrainingOptions training_defaults;
  dse::FewShotMemberOptions members;
  dse::FewShotOptions options;
  std::filesystem::path out = "out/few_shot", cache = "out/cache";
  app.add_option("--skill", skill, "novel skill: SpiralX, Step, OscX+LineXZ, SMotion, Spring, or any of the library")
      ->capture_default_str();
  app.add_option("--demos", demo_counts, "few-shot demonstration counts")->capture_default_str();
  app.add_option("--seeds", seeds, "seeds per cell; --full defaults to 3, --study to 10")->check(CLI::Range(1, 1000));
  app.add_flag("--full", full, "every skill and demo count of the paper's Tables II-III");
  app.add_flag("--study", study,
               "the few-shot study: every paper skill at 2, 3 and 5 demos (with --full or --study, an explicit --skill "
               "or --demos keeps only those cells, on their own seeds)");
  app.add_option("--library", library_kind,
                 "the priors: paper (the paper's, e.g. the nine base skills) or extended (all 52: the paper's 11 and "
                 "41 variations of the base skills' directions, planes, radii, cycles and amplitudes)")
      ->capture_default_str()
      ->check(CLI::IsMember({"paper", "extended"}));
  app.add_option("--screen-priors", options.screen_priors,
                 "compose only the K priors whose score alone on the demos is lowest (0: every prior)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--objective", objective,
                 "DSE's search objective: held-out (cross-fitted, each demo from its own start), held-out-marginal "
                 "(from every demo's start) or in-sample (the paper's)")
      ->capture_default_str()
      ->check(CLI::IsMember({"held-out", "held-out-marginal", "in-sample"}));
  const dse_tools::MemberCli member_cli(app, members);
  bool no_member_check = false;
  app.add_flag("--no-member-check", no_member_check,
               "keep DSE's weights even where its member alone scores as well on another noise tape");
  app.add_option("--member-check-tapes", options.member_check_tapes,
                 "noise tapes on each of which DSE's weights must beat its member alone to be kept")
      ->capture_default_str()
      ->check(CLI::Range(1, 100));
  bool diagnose_objective = false;
  app.add_flag("--diagnose-objective", diagnose_objective,
               "also print DSE's held-out objective on the reference (its member trained on every demo) at DSE's, "
               "the bound's and the member's weights");
  std::vector<dse::Index> oracle_sizes;
  app.add_option("--oracle-sizes", oracle_sizes,
                 "also search DSE's members' weights with DSE's objective on this many independent trajectories of "
                 "the skill (its member trained on every demo): what the search could find without cross-fitting; a "
                 "diagnostic, one per size")
      ->check(CLI::Range(1, 1000));
  std::string oracle_form = "dse";
  app.add_option("--oracle-form", oracle_form,
                 "the oracles' objective: dse (DSE's held-out one) or bound (the bound's: MMD-FK against the whole set "
                 "from the scoring starts)")
      ->capture_default_str()
      ->check(CLI::IsMember({"dse", "bound"}));
  bool no_fold_size_correction = false;
  app.add_flag("--no-fold-size-correction", no_fold_size_correction,
               "keep the held-out search's prior weights as found for the folds' members (no m/n scaling)");
  app.add_option("--floor-draws", floor_draws, "independent sets of the skill scored as the floor")
      ->capture_default_str()
      ->check(CLI::Range(1, 99));
  app.add_option("--prior-steps", prior_steps, "training steps per prior")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--trained-steps", members.trained.steps, "training steps of the policy trained on the demos")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--fine-tune-steps", members.fine_tune_steps, "candidate fine-tuning step counts (0: the prior)")
      ->capture_default_str();
  app.add_option("--fine-tune-batch", members.fine_tune.batch_size, "fine-tuning batch size")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--fine-tune-lr", members.fine_tune.learning_rate, "fine-tuning learning rate")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_flag("--priors", priors_only, "only the policy-quality gate of every prior (priors.md, priors.png)");
  std::filesystem::path export_dir;
  app.add_option("--export", export_dir,
                 "write --skill's demos (the largest --demos count, seed 1), its 50-trajectory reference and a fresh "
                 "set as .npy into this directory, for dse-fewshot, and exit");
  dse::Index family = 400;
  app.add_option("--standardization-family", family,
                 "smooth motions of up to 5 cycles pooled with the priors' data where the basis' standardisation "
                 "is fitted (0: the priors' data alone)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--basis", basis, "temporal basis of the actions: identity, dct, bspline")
      ->capture_default_str()
      ->check(CLI::IsMember({"identity", "dct", "bspline"}));
  app.add_option("--coefficients", training_defaults.coefficients, "basis coefficients per joint")
      ->capture_default_str()
      ->check(CLI::Range(1, 1 << 16));
  app.add_option("--width", training_defaults.width, "MLP width")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--depth", training_defaults.depth, "MLP hidden layers")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  dse_tools::addSamplingOptions(app, options);
  const dse_tools::CorrectorCli corrector_cli(app, options.corrector);
  app.add_option("--out", out, "output directory")->capture_default_str();
  dse_tools::addCacheOption(app, cache);
  bool view = false;
  app.add_flag(
      "--view", view,
      "also write view-<skill>.html: the 3-D viewer page of the demos and rollouts drawn in paths-<skill>.png");
  CLI11_PARSE(app, argc, argv);
  const std::filesystem::path view_template = view ? dse::viewTemplatePath() : std::filesystem::path();
  corrector_cli.apply();
  if (full && study) throw dse::InvalidArgument("few_shot: --full and --study are separate runs");
  if (app.count("--seeds") == 0) seeds = study ? 10 : (full ? 3 : 1);
  if (basis == "identity" && app.count("--clip") == 0) options.clip = 1.0;  // min-max normalised waypoints
  for (dse::Index n : demo_counts)
    if (n < 2) throw dse::InvalidArgument(dse::formatMessage("few_shot: --demos ", n, " < 2 (MMD^2_u needs two)"));
  options.objective = objective == "held-out"            ? dse::SearchObjective::kHeldOut
                      : objective == "held-out-marginal" ? dse::SearchObjective::kHeldOutMarginal
                                                         : dse::SearchObjective::kInSample;
  member_cli.apply();
  options.oracle_form = oracle_form == "bound" ? dse::OracleForm::kBound : dse::OracleForm::kDse;
  options.check_against_member = !no_member_check;
  options.fold_size_correction = !no_fold_size_correction;
  members.log = &std::cout;

  const auto start = std::chrono::steady_clock::now();
  std::filesystem::create_directories(out);
  const dse::SerialChain<double> chain = dse::fr3Chain<double>();
  const dse::Index horizon = 32;

  std::vector<NovelSkill> skills;
  if (full || study) {
    skills = paperSkills();
    for (NovelSkill& s : skills) {
      if (study) s.demo_counts = {2, 3, 5};
      if (app.count("--demos")) {
        std::erase_if(s.demo_counts, [&](dse::Index n) {
          return std::find(demo_counts.begin(), demo_counts.end(), n) == demo_counts.end();
        });
      }
    }
    // A skill's index sets its seeds, so the cells kept keep their seeds.
    if (app.count("--skill")) {
      if (std::none_of(skills.begin(), skills.end(), [&](const NovelSkill& s) { return s.name == skill; }))
        throw dse::InvalidArgument(dse::formatMessage("few_shot: --skill ", skill, " is not a paper skill"));
      for (NovelSkill& s : skills)
        if (s.name != skill) s.demo_counts.clear();
    }
    if (std::all_of(skills.begin(), skills.end(), [](const NovelSkill& s) { return s.demo_counts.empty(); }))
      throw dse::InvalidArgument("few_shot: --skill and --demos keep no cell of the run");
  } else {
    for (const NovelSkill& s : paperSkills())
      if (s.name == skill) skills.push_back({s.name, s.priors, demo_counts, s.noisy});
    if (skills.empty()) {
      (void)dse::skillByName(skill);  // InvalidArgument naming the known skills
      skills.push_back({skill, dse::PriorLibrary::baseNames(), demo_counts, false});
    }
  }

  dse::PriorLibraryOptions library_options;
  library_options.training = training_defaults;
  library_options.training.basis = basis == "identity"  ? dse::TemporalBasis::Kind::kIdentity
                                   : basis == "bspline" ? dse::TemporalBasis::Kind::kBSpline
                                                        : dse::TemporalBasis::Kind::kDct;
  library_options.training.steps = prior_steps;
  library_options.cache_directory = cache;
  library_options.standardization_family = family;
  library_options.log = &std::cout;
  library_options.extended = library_kind == "extended";
  dse::PriorLibrary library(chain, dse::fr3ReadyPose(), library_options);
  if (library_options.extended)
    for (NovelSkill& s : skills) s.priors = library.allNames();
  std::cout << "prior data: " << library.allNames().size() << " sets of " << library_options.demos_per_prior
            << " trajectories (" << seconds(start) << " s)\n";
  members.trained.basis = library_options.training.basis;
  members.trained.coefficients = training_defaults.coefficients;
  members.trained.width = training_defaults.width;
  members.trained.depth = training_defaults.depth;
  options.search.max_iterations = 20;
  options.log = &std::cout;
  // With mpirun -n N each rank trains its share of the priors into the shared cache.
  if (ranks.size() > 1) {
    std::vector<std::string> needed;
    for (const NovelSkill& s : skills)
      for (const std::string& name : s.demo_counts.empty() ? std::vector<std::string>{} : s.priors)
        if (std::find(needed.begin(), needed.end(), name) == needed.end()) needed.push_back(name);
    if (priors_only) needed = library.allNames();
    for (std::size_t i = 0; i < needed.size(); ++i)
      if (ranks.mine(i)) (void)library.policy(needed[i]);
    ranks.barrier();
  }
  if (priors_only) {
    if (ranks.rank() != 0) return 0;
    std::vector<PriorGate> gates;
    std::vector<few_shot::PathPanel> panels;
    for (const std::string& name : library.allNames()) {
      gates.push_back(gatePrior(library, chain, name, options));
      std::cout << name << ": " << gates.back().quality << "\n";
      panels.push_back({name + " data", gates.back().data});
      panels.push_back({name + " rollouts", gates.back().rollouts});
    }
    const std::string md = priorTable(gates);
    dse::writeFileAtomically(out / "priors.md", md);
    few_shot::plotPaths(chain, horizon, panels, 5, out / "priors", 4);
    std::cout << "\n" << md << "done in " << seconds(start) << " s\n";
    return 0;
  }

  const auto generate = [&](const std::string& name, dse::Index count, bool noisy, std::uint64_t seed) {
    return dse::generateDemonstrations(chain, dse::fr3ReadyPose(), dse::mixtureByName(name), count,
                                       demoOptions(noisy, seed));
  };
  // One run's demos (a seed's are nested: the 5 are the first of the 15, which are the first of the
  // 40) and its experiment's and members' options.
  struct Cell {
    dse::TrajectoryDataset demos;
    dse::FewShotOptions experiment;
    dse::FewShotMemberOptions members;
    std::string label;
  };
  const auto cellOf = [&](const NovelSkill& s, std::size_t si, dse::Index count, int seed) {
    const dse::Index most = *std::max_element(s.demo_counts.begin(), s.demo_counts.end());
    const dse::TrajectoryDataset pool =
        generate(s.name, most, s.noisy, dse::FewShotSeedPlan::demos(si, static_cast<std::uint64_t>(seed)));
    std::vector<dse::Index> first(static_cast<std::size_t>(count));
    for (dse::Index i = 0; i < count; ++i) first[static_cast<std::size_t>(i)] = i;
    Cell c{pool.select(first), options, members, dse::formatMessage("fewshot-", s.name, "-", count, "-seed", seed)};
    const auto cell_seed = [&](auto f) {
      return f(si, static_cast<std::uint64_t>(count), static_cast<std::uint64_t>(seed));
    };
    c.experiment.seed = cell_seed(dse::FewShotSeedPlan::experiment);
    c.experiment.search.seed = c.experiment.seed;
    c.members.trained.seed = cell_seed(dse::FewShotSeedPlan::training);
    c.members.fine_tune.seed = c.members.trained.seed;
    return c;
  };
  const auto basesOf = [&](const NovelSkill& s) {
    std::vector<dse::BasePolicy> bases;
    for (const std::string& name : s.priors) bases.push_back(library.base(name));
    return bases;
  };
  // With mpirun -n N each rank trains its share of the runs' few-shot members into the shared
  // cache; rank 0 then runs every experiment from it.
  if (ranks.size() > 1) {
    std::size_t task = 0;
    if (export_dir.empty())
      for (std::size_t si = 0; si < skills.size(); ++si)
        for (const dse::Index count : skills[si].demo_counts)
          for (int seed = 1; seed <= seeds; ++seed)
            if (ranks.mine(task++)) {
              const Cell c = cellOf(skills[si], si, count, seed);
              const dse::FewShotExperiment experiment(chain, library.normalizer(), library.schedule(), c.experiment);
              (void)dse::trainFewShotMembers(experiment, basesOf(skills[si]), c.demos, library.normalizer(),
                                             library.basis(), library.schedule(), c.members, library.cache(), c.label);
            }
    ranks.barrier();
    if (ranks.rank() != 0) return 0;
  }
  if (!export_dir.empty()) {
    if (full || study) throw dse::InvalidArgument("few_shot: --export writes one --skill, not --full's or --study's");
    const NovelSkill& s = skills.front();
    const std::size_t si = 0;
    const dse::Index most = *std::max_element(s.demo_counts.begin(), s.demo_counts.end());
    std::filesystem::create_directories(export_dir);
    dse::saveTrajectoryDataset(generate(s.name, most, s.noisy, dse::FewShotSeedPlan::demos(si, 1)),
                               export_dir / "demos.npy");
    dse::saveTrajectoryDataset(generate(s.name, 50, s.noisy, dse::FewShotSeedPlan::reference(si)),
                               export_dir / "reference.npy");
    dse::saveTrajectoryDataset(generate(s.name, 50, s.noisy, dse::FewShotSeedPlan::fresh(si, 0)),
                               export_dir / "fresh.npy");
    std::cout << "wrote " << most << " demos, 50 reference and 50 fresh trajectories of " << s.name << " to "
              << export_dir.string() << "\n";
    return 0;
  }
  // The gate of every prior the run composes, first: the comparison means nothing if they fail.
  std::vector<PriorGate> gates;
  for (const NovelSkill& s : skills)
    for (const std::string& name : s.demo_counts.empty() ? std::vector<std::string>{} : s.priors)
      if (std::none_of(gates.begin(), gates.end(), [&](const PriorGate& g) { return g.name == name; })) {
        gates.push_back(gatePrior(library, chain, name, options));
        std::cout << "prior " << name << ": " << gates.back().quality << "\n";
      }
  std::string table = few_shot::cellTableHeader(), runs_csv = few_shot::runsCsvHeader();
  std::vector<few_shot::Run> runs;
  std::vector<few_shot::CellSummary> cells;
  std::vector<std::string> cell_names;
  for (std::size_t si = 0; si < skills.size(); ++si) {
    const NovelSkill& s = skills[si];
    if (s.demo_counts.empty()) continue;  // not kept by --skill / --demos; its index still sets the others' seeds
    const std::vector<dse::BasePolicy> bases = basesOf(s);
    std::vector<dse::NamedPolicy> priors;
    for (const dse::BasePolicy& b : bases) priors.push_back({b.name, b.policy});
    const dse::TrajectoryDataset reference = generate(s.name, 50, s.noisy, dse::FewShotSeedPlan::reference(si));
    std::vector<dse::TrajectoryDataset> fresh;
    for (int d = 0; d < floor_draws; ++d)
      fresh.push_back(generate(s.name, 50, s.noisy, dse::FewShotSeedPlan::fresh(si, static_cast<std::uint64_t>(d))));
    std::vector<few_shot::PathPanel> panels;
    std::vector<std::string> view_names;  // the panels' groups on the viewer page, as dse-fewshot names them
    for (const dse::Index count : s.demo_counts) {
      std::vector<const few_shot::Run*> cell;
      const std::size_t first_run = runs.size();
      for (int seed = 1; seed <= seeds; ++seed) {
        std::cout << "\n== " << s.name << ", " << count << " demos, seed " << seed << " (" << seconds(start)
                  << " s) ==\n";
        const Cell c = cellOf(s, si, count, seed);
        const dse::TrajectoryDataset& demos = c.demos;
        (void)dse::warnOfCoefficientsBeyondTheClip(std::cout, demos, library.normalizer(), library.basis(),
                                                   options.clip, dse::formatMessage(s.name, " demos"));
        const dse::FewShotExperiment experiment(chain, library.normalizer(), library.schedule(), c.experiment);
        few_shot::Run run{s.name,
                          count,
                          seed,
                          dse::trainFewShotMembers(experiment, bases, demos, library.normalizer(), library.basis(),
                                                   library.schedule(), c.members, library.cache(), c.label),
                          {}};
        dse::FewShotPolicies policies{
            priors,
            {"trained on the demos", run.members.trained},
            {"fine-tuned " + run.members.base, run.members.fine_tuned},
            {s.name + " demos (" + dse::fewShotMemberName(run.members.member) + ")", run.members.memberPolicy()},
            run.members.crossFitFolds()};
        std::vector<dse::TrajectoryDataset> oracles;
        if (!oracle_sizes.empty()) {
          const dse::TrajectoryDataset oracle_pool =
              generate(s.name, *std::max_element(oracle_sizes.begin(), oracle_sizes.end()), s.noisy,
                       dse::FewShotSeedPlan::oracle(si, static_cast<std::uint64_t>(seed)));
          for (const dse::Index k : oracle_sizes) {
            std::vector<dse::Index> rows(static_cast<std::size_t>(k));
            for (dse::Index i = 0; i < k; ++i) rows[static_cast<std::size_t>(i)] = i;
            oracles.push_back(oracle_pool.select(rows));
          }
        }
        run.result = experiment.run(policies, demos, &reference, fresh, oracles);
        if (diagnose_objective) {
          // DSE's objective, each reference trajectory from its own start against the member trained
          // on every demo: does the held-out form, given enough data, prefer the bound's weights?
          std::vector<dse::AnyScoreModel<float>> all_members;
          for (const dse::NamedPolicy& p : policies.priors) all_members.push_back(p.model);
          all_members.push_back(policies.member.model);
          std::vector<dse::Index> every(static_cast<std::size_t>(reference.count()));
          for (dse::Index i = 0; i < reference.count(); ++i) every[static_cast<std::size_t>(i)] = i;
          auto f = experiment.heldOutObjective(all_members, reference, every, run.result.gamma,
                                               dse::fewShotTapeSeed(c.experiment.seed, dse::FewShotTape::kScore, 77));
          const Eigen::VectorXd vertex =
              Eigen::VectorXd::Unit(run.result.dse.weights.size(), run.result.dse.weights.size() - 1);
          std::cout << "  conditional score on the reference: DSE's weights " << f.value(run.result.dse.weights)
                    << ", the bound's " << f.value(run.result.bound.weights) << ", the member alone " << f.value(vertex)
                    << "\n";
        }
        std::cout << "  floor (" << floor_draws << " fresh sets): MMD-FK " << run.result.floor.mean << " ± "
                  << run.result.floor.sd << "\n";
        for (const dse::MethodResult* method : run.result.methods())
          std::cout << "  " << method->name << ": " << method->quality << ", MSE " << method->mse << ", start offset "
                    << 1000 * method->start_offset << " mm\n";
        runs_csv += few_shot::runsCsvRows(run);
        dse::writeFileAtomically(out / "runs.csv", runs_csv);  // after every run: a long run keeps its results
        if (seed == 1 && (panels.empty() || count == 15)) {
          panels = {{s.name + dse::formatMessage(" demos (", count, ")"), demos.trajectories()}};
          view_names = {"demos"};
          for (const dse::MethodResult* method : run.result.methods()) {
            panels.push_back({method->name, method->rollouts});
            const dse::FewShotResult& r = run.result;
            view_names.push_back(method == &r.vanilla      ? "vanilla"
                                 : method == &r.trained    ? "trained"
                                 : method == &r.fine_tuned ? "fine-tuned"
                                 : method == &r.dse        ? "dse"
                                                           : "bound");
          }
        }
        runs.push_back(std::move(run));
      }
      for (std::size_t i = first_run; i < runs.size(); ++i) cell.push_back(&runs[i]);
      cells.push_back(few_shot::summarizeCell(cell));
      cell_names.push_back(dse::formatMessage(s.name, " ", count));
      table += cells.back().row;
    }
    std::string stem = s.name;
    for (char& c : stem)
      if (!std::isalnum(static_cast<unsigned char>(c))) c = '_';
    few_shot::plotPaths(chain, horizon, panels, 5, out / ("paths-" + stem), 3);
    if (view && !panels.empty()) {
      // The panels' sets with each trajectory's path error and MMD-FK share against the reference.
      const double gamma = runs.back().result.gamma;
      dse::ViewScene scene(chain, "few_shot: " + panels.front().title);
      for (std::size_t p = 0; p < panels.size(); ++p) {
        const few_shot::PathPanel& panel = panels[p];
        scene.addGroup(view_names[p], panel.trajectories,
                       {{"path error to the reference [mm]",
                         1e3 * dse::rolloutPathErrors(chain, panel.trajectories, reference.trajectories())},
                        {"MMD-FK share", dse::mmdShares(chain, panel.trajectories, reference.trajectories(), gamma)}});
      }
      scene.addGroup("reference", reference.trajectories());
      dse::writeViewPage(out / ("view-" + stem + ".html"), scene, view_template);
    }
  }
  table += dse::formatMessage(
      "\nExcess MMD^2_u-FK over the floor (a method's MMD-FK minus the floor's mean) of 50 rollouts against 50 "
      "held-out "
      "trajectories of the skill, mean ± sd over seeds (seeds rejected by the permutation test at 0.05). Rollouts "
      "start from the starts of an independent set of the skill; ",
      floor_draws, " such sets scored the same way are the floor's draws. DSE's search: ", objective,
      "; its few-shot member: ", member_cli.name(), "; scored rollouts' corrector: ", corrector_cli.describe(),
      " (the searches sample without it)",
      ". The bound is DSE's members with weights searched against the reference itself.\n\n",
      few_shot::criteria(cells, cell_names), "\nPriors composed:\n\n", priorTable(gates));
  dse::writeFileAtomically(out / "results.md", table);
  dse::writeFileAtomically(out / "runs.csv", runs_csv);
  std::cout << "\n" << table;
  std::cout << "\ncache: " << library.cache().hits() << " models loaded, " << library.cache().misses()
            << " trained; done in " << seconds(start) << " s\n";
  return 0;
} catch (const dse::Error& e) {
  std::cerr << "few_shot: " << e.what() << "\n";
  return 1;
}
