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
#include <filesystem>
#include <iostream>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "command_line.hpp"
#include "common/process_ranks.hpp"
#include "dse/dse.hpp"
#include "path_plot.hpp"
#include "report.hpp"

namespace {

double seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

}  // namespace

int main(int argc, char** argv) try {
  const dse_tools::ProcessRanks ranks(&argc, &argv);
  CLI::App app{"Few-shot learning of new FR3 movements by composing diffusion policies (DSE)"};
  few_shot::CommandLine cli(app);
  CLI11_PARSE(app, argc, argv);
  const std::filesystem::path view_template = cli.view ? dse::viewTemplatePath() : std::filesystem::path();
  cli.apply();
  const int seeds = cli.seeds, floor_draws = cli.floor_draws;
  const std::filesystem::path& out = cli.out;
  const dse::FewShotOptions& options = cli.options;

  const auto start = std::chrono::steady_clock::now();
  std::filesystem::create_directories(out);
  const dse::SerialChain<double> chain = dse::fr3Chain<double>();
  const dse::Index horizon = 32;
  std::vector<dse::FewShotSkill> skills = dse::selectFewShotSkills(cli.selection);

  const dse::PriorLibraryOptions library_options = cli.libraryOptions();
  dse::PriorLibrary library(chain, dse::fr3ReadyPose(), library_options);
  if (library_options.extended)
    for (dse::FewShotSkill& s : skills) s.priors = library.allNames();
  std::cout << "prior data: " << library.allNames().size() << " sets of " << library_options.demos_per_prior
            << " trajectories (" << seconds(start) << " s)\n";
  // With mpirun -n N each rank trains its share of the priors into the shared cache.
  if (ranks.size() > 1) {
    std::vector<std::string> needed;
    for (const dse::FewShotSkill& s : skills)
      for (const std::string& name : s.demo_counts.empty() ? std::vector<std::string>{} : s.priors)
        if (std::find(needed.begin(), needed.end(), name) == needed.end()) needed.push_back(name);
    if (cli.priors_only) needed = library.allNames();
    for (std::size_t i = 0; i < needed.size(); ++i)
      if (ranks.mine(i)) (void)library.policy(needed[i]);
    ranks.barrier();
  }
  if (cli.priors_only) {
    if (ranks.rank() != 0) return 0;
    std::vector<dse::PriorGate> gates;
    std::vector<few_shot::PathPanel> panels;
    for (const std::string& name : library.allNames()) {
      gates.push_back(dse::gatePrior(library, chain, name, options));
      std::cout << name << ": " << gates.back().quality << "\n";
      panels.push_back({name + " data", gates.back().data});
      panels.push_back({name + " rollouts", gates.back().rollouts});
    }
    const std::string md = dse::priorGateTable(gates);
    dse::writeFileAtomically(out / "priors.md", md);
    few_shot::plotPaths(chain, horizon, panels, 5, out / "priors", 4);
    std::cout << "\n" << md << "done in " << seconds(start) << " s\n";
    return 0;
  }
  const auto basesOf = [&](const dse::FewShotSkill& s) {
    std::vector<dse::BasePolicy> bases;
    for (const std::string& name : s.priors) bases.push_back(library.base(name));
    return bases;
  };
  // With mpirun -n N each rank trains its share of the runs' few-shot members into the shared
  // cache; rank 0 then runs every experiment from it.
  if (ranks.size() > 1) {
    std::size_t task = 0;
    if (cli.export_dir.empty())
      for (std::size_t si = 0; si < skills.size(); ++si)
        for (const dse::Index count : skills[si].demo_counts)
          for (int seed = 1; seed <= seeds; ++seed)
            if (ranks.mine(task++)) {
              const dse::FewShotCell c = dse::fewShotCell(chain, skills[si], si, count, seed, options, cli.members);
              const dse::FewShotExperiment experiment(chain, library.normalizer(), library.schedule(), c.experiment);
              (void)dse::trainFewShotMembers(experiment, basesOf(skills[si]), c.demos, library.normalizer(),
                                             library.basis(), library.schedule(), c.members, library.cache(), c.label);
            }
    ranks.barrier();
    if (ranks.rank() != 0) return 0;
  }
  if (!cli.export_dir.empty()) {
    if (cli.selection.full || cli.selection.study)
      throw dse::InvalidArgument("few_shot: --export writes one --skill, not --full's or --study's");
    dse::writeFewShotSets(chain, skills.front(), cli.export_dir, std::cout);
    return 0;
  }
  // The gate of every prior the run composes, first: the comparison means nothing if they fail.
  std::vector<dse::PriorGate> gates;
  for (const dse::FewShotSkill& s : skills)
    for (const std::string& name : s.demo_counts.empty() ? std::vector<std::string>{} : s.priors)
      if (std::none_of(gates.begin(), gates.end(), [&](const dse::PriorGate& g) { return g.name == name; })) {
        gates.push_back(dse::gatePrior(library, chain, name, options));
        std::cout << "prior " << name << ": " << gates.back().quality << "\n";
      }
  std::string table = few_shot::cellTableHeader(), runs_csv = few_shot::runsCsvHeader();
  std::vector<few_shot::Run> runs;
  std::vector<few_shot::CellSummary> cells;
  std::vector<std::string> cell_names;
  for (std::size_t si = 0; si < skills.size(); ++si) {
    const dse::FewShotSkill& s = skills[si];
    if (s.demo_counts.empty()) continue;  // not kept by --skill / --demos; its index still sets the others' seeds
    const std::vector<dse::BasePolicy> bases = basesOf(s);
    std::vector<dse::NamedPolicy> priors;
    for (const dse::BasePolicy& b : bases) priors.push_back({b.name, b.policy});
    const dse::TrajectoryDataset reference = dse::fewShotSet(chain, s, 50, dse::FewShotSeedPlan::reference(si));
    std::vector<dse::TrajectoryDataset> fresh;
    for (int d = 0; d < floor_draws; ++d)
      fresh.push_back(dse::fewShotSet(chain, s, 50, dse::FewShotSeedPlan::fresh(si, static_cast<std::uint64_t>(d))));
    std::vector<few_shot::PathPanel> panels;
    std::vector<std::string> view_names;  // the panels' groups on the viewer page, as dse-fewshot names them
    for (const dse::Index count : s.demo_counts) {
      std::vector<const few_shot::Run*> cell;
      const std::size_t first_run = runs.size();
      for (int seed = 1; seed <= seeds; ++seed) {
        std::cout << "\n== " << s.name << ", " << count << " demos, seed " << seed << " (" << seconds(start)
                  << " s) ==\n";
        const dse::FewShotCell c = dse::fewShotCell(chain, s, si, count, seed, options, cli.members);
        const dse::TrajectoryDataset& demos = c.demos;
        (void)dse::warnOfCoefficientsBeyondTheClip(std::cout, demos, library.normalizer(), library.basis(),
                                                   options.clip, dse::formatMessage(s.name, " demos"));
        const dse::FewShotExperiment experiment(chain, library.normalizer(), library.schedule(), c.experiment);
        // The vanilla composition needs no member: it is searched beside their trainings.
        std::optional<dse::MethodResult> vanilla;
        std::ostringstream vanilla_log;
        few_shot::Run run{
            s.name,
            count,
            seed,
            dse::trainFewShotMembers(experiment, bases, demos, library.normalizer(), library.basis(),
                                     library.schedule(), c.members, library.cache(), c.label,
                                     [&] { vanilla = experiment.vanillaComposition(priors, demos, &vanilla_log); }),
            {}};
        std::cout << vanilla_log.str();
        const dse::FewShotPolicies policies = dse::fewShotPolicies(priors, run.members, s.name);
        run.result =
            experiment.run(policies, demos, &reference, fresh,
                           dse::fewShotOracleSets(chain, s, si, seed, cli.oracle_sizes), vanilla ? &*vanilla : nullptr);
        if (cli.diagnose_objective) {
          const dse::ObjectiveDiagnosis d = dse::diagnoseObjective(experiment, policies, reference, run.result);
          std::cout << "  conditional score on the reference: DSE's weights " << d.dse << ", the bound's " << d.bound
                    << ", the member alone " << d.member << "\n";
        }
        few_shot::printRun(std::cout, run, floor_draws);
        runs_csv += few_shot::runsCsvRows(run);
        dse::writeFileAtomically(out / "runs.csv", runs_csv);  // after every run: a long run keeps its results
        if (seed == 1 && (panels.empty() || count == 15)) {
          panels = {{s.name + dse::formatMessage(" demos (", count, ")"), demos.trajectories()}};
          view_names = {"demos"};
          for (const dse::MethodResult* method : run.result.methods()) {
            panels.push_back({method->name, method->rollouts});
            view_names.push_back(method->id);
          }
        }
        runs.push_back(std::move(run));
      }
      for (std::size_t i = first_run; i < runs.size(); ++i) cell.push_back(&runs[i]);
      cells.push_back(few_shot::summarizeCell(cell));
      cell_names.push_back(dse::formatMessage(s.name, " ", count));
      table += cells.back().row;
    }
    const std::string stem = few_shot::fileStem(s.name);
    few_shot::plotPaths(chain, horizon, panels, 5, out / ("paths-" + stem), 3);
    if (cli.view && !panels.empty())
      few_shot::writePanelsPage(chain, panels, view_names, reference, runs.back().result.gamma,
                                out / ("view-" + stem + ".html"), view_template);
  }
  table += few_shot::resultsNote(floor_draws, cli.objective, cli.member_cli.name(), cli.corrector_cli.describe()) +
           few_shot::criteria(cells, cell_names) + "\nPriors composed:\n\n" + dse::priorGateTable(gates);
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
