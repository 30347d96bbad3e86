// Few-shot learning of new movements on the FR3 by composing diffusion policies: the paper's
// experiments (§IV-C, §IV-D) end to end.
//
// Quick (the README's main command): SpiralX from 5 demonstrations, priors Line+X/+Y and CircleX,
// one seed. --full: every novel skill of the paper's Tables II and III at 5/15/40 (simulated) and
// 5/15 (noisy, "real-robot-like") demonstrations over --seeds seeds, and the composition table
// (Table I). Priors and few-shot policies are cached under --cache keyed by their full
// configuration, so a rerun only samples and searches.
//
// For each (skill, demos, seed): vanilla composition, the fine-tuned policy and DSE
// (dse/pipeline/few_shot_experiment.hpp), scored by MMD-FK of 50 rollouts against 50 held-out
// trajectories of the skill and by the MSE to the demonstrations. Writes to --out: results.md and
// results.csv (mean and sample standard deviation over seeds), runs.csv (every run with its
// weights), paths-<skill>.png, composition.md (with --full or --composition).
#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <map>
#include <string>
#include <vector>

#include "dse/dse.hpp"
#include "path_plot.hpp"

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

double seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

struct Stats {
  double mean = 0, sd = 0;
};
Stats stats(const std::vector<double>& v) {
  Stats s;
  for (double x : v) s.mean += x / static_cast<double>(v.size());
  if (v.size() > 1) {
    for (double x : v) s.sd += (x - s.mean) * (x - s.mean);
    s.sd = std::sqrt(s.sd / static_cast<double>(v.size() - 1));
  }
  return s;
}
std::string fmt(const std::vector<double>& v, int digits) {
  const Stats s = stats(v);
  char out[64];
  if (v.size() > 1)
    std::snprintf(out, sizeof out, "%.*f ± %.*f", digits, s.mean, digits, s.sd);
  else
    std::snprintf(out, sizeof out, "%.*f", digits, s.mean);
  return out;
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

// Seeds of the generated sets, from disjoint ranges so that no two sets share a trajectory: the
// priors' data use 1000 * 1 + i (dse/pipeline/prior_library.hpp), the demos 100 * seed + skill.
constexpr std::uint64_t kReferenceSeed = 1'000'000, kFreshSeed = 2'000'000;
constexpr std::uint64_t kPriorReferenceSeed = 3'000'000, kPriorFreshSeed = 4'000'000;

struct PriorGate {
  std::string name;
  dse::PolicyQuality quality;
  dse::Batch<double> data, rollouts;
};

// A prior's rollouts against 50 held-out trajectories of the prior, conditioned on the starts of
// another 50, which also give the floor.
PriorGate gatePrior(dse::PriorLibrary& library, const dse::SerialChain<double>& chain, const std::string& name,
                    const dse::FewShotOptions& options) {
  const auto& names = dse::PriorLibrary::names();
  const auto i = static_cast<std::uint64_t>(std::find(names.begin(), names.end(), name) - names.begin());
  dse::DemonstrationOptions demo = library.options().demonstrations;
  demo.seed = kPriorReferenceSeed + i;
  const dse::TrajectoryDataset reference =
      dse::generateDemonstrations(chain, dse::fr3ReadyPose(), dse::mixtureByName(name), 50, demo);
  demo.seed = kPriorFreshSeed + i;
  const dse::TrajectoryDataset fresh =
      dse::generateDemonstrations(chain, dse::fr3ReadyPose(), dse::mixtureByName(name), 50, demo);
  const dse::FewShotExperiment experiment(chain, library.normalizer(), library.schedule(), options);
  PriorGate gate{name, {}, library.data(name).trajectories(), {}};
  experiment.composedMmd({library.policy(name)}, Eigen::VectorXd::Ones(1), reference, experiment.medianGamma(reference),
                         50, options.seed + 40, &gate.rollouts, &fresh);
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

}  // namespace

int main(int argc, char** argv) try {
  CLI::App app{"Few-shot learning of new FR3 movements by composing diffusion policies (DSE)"};
  std::string skill = "SpiralX";
  std::vector<dse::Index> demo_counts{5};
  int seeds = 1;
  bool full = false, composition = false, priors_only = false, cross_fit = false;
  int prior_steps = 6000, few_shot_steps = 1000;
  std::string basis = "dct";
  dse::PolicyTrainingOptions training_defaults;
  dse::FewShotOptions options;
  std::filesystem::path out = "out/few_shot", cache = "out/cache";
  app.add_option("--skill", skill, "novel skill: SpiralX, Step, OscX+LineXZ, SMotion, Spring")->capture_default_str();
  app.add_option("--demos", demo_counts, "few-shot demonstration counts")->capture_default_str();
  app.add_option("--seeds", seeds, "seeds per cell (1..N); --full defaults to 3")->check(CLI::Range(1, 100));
  app.add_flag("--full", full, "every skill and demo count of the paper's Tables II-III, and Table I");
  app.add_flag("--composition", composition, "the composition table (Table I)");
  app.add_option("--prior-steps", prior_steps, "training steps per prior")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--few-shot-steps", few_shot_steps, "training steps of a few-shot policy")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_flag("--cross-fit", cross_fit,
               "cross-fit DSE's search: two few-shot policies, each trained on half the demos, scored on the other "
               "half (default: the paper's search, on the demos the few-shot policy was trained on)");
  std::filesystem::path export_dir;
  app.add_option("--export", export_dir,
                 "write --skill's demos (the largest --demos count, seed 1) and its 50-trajectory reference as .npy "
                 "into this directory, for dse-fewshot, and exit");
  app.add_flag("--priors", priors_only, "only the policy-quality gate of every prior (priors.md, priors.png)");
  app.add_option("--basis", basis, "temporal basis of the actions: identity, dct, bspline")
      ->capture_default_str()
      ->check(CLI::IsMember({"identity", "dct", "bspline"}));
  app.add_option("--coefficients", training_defaults.coefficients, "basis coefficients per joint")
      ->capture_default_str()
      ->check(CLI::Range(1, 1 << 16));
  app.add_option("--coefficient-floor", training_defaults.coefficient_floor,
                 "floor under each basis coefficient's standardisation scale (0: none)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--width", training_defaults.width, "MLP width")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--depth", training_defaults.depth, "MLP hidden layers")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--inference-steps", options.inference_steps, "DDIM steps (0: DDPM over every training step)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--clip", options.clip, "x0 clipping bound in model units (0: off)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--out", out, "output directory")->capture_default_str();
  app.add_option("--cache", cache, "model cache directory ('' disables)")->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  if (full && app.count("--seeds") == 0) seeds = 3;
  if (basis == "identity" && app.count("--clip") == 0) options.clip = 1.0;  // min-max normalised waypoints
  for (dse::Index n : demo_counts)
    if (n < 2) throw dse::InvalidArgument(dse::formatMessage("few_shot: --demos ", n, " < 2 (MMD^2_u needs two)"));

  const auto start = std::chrono::steady_clock::now();
  std::filesystem::create_directories(out);
  const dse::SerialChain<double> chain = dse::fr3Chain<double>();
  const dse::Index horizon = 32;

  std::vector<NovelSkill> skills;
  if (full) {
    skills = paperSkills();
  } else {
    for (const NovelSkill& s : paperSkills())
      if (s.name == skill) skills.push_back({s.name, s.priors, demo_counts, s.noisy});
    if (skills.empty()) {
      (void)dse::skillByName(skill);  // InvalidArgument naming the known skills
      skills.push_back({skill, dse::PriorLibrary::baseNames(), demo_counts, false});
    }
  }

  if (!export_dir.empty()) {
    const NovelSkill& s = skills.front();
    const dse::Index most = *std::max_element(s.demo_counts.begin(), s.demo_counts.end());
    std::filesystem::create_directories(export_dir);
    dse::saveTrajectoryDataset(dse::generateDemonstrations(chain, dse::fr3ReadyPose(), dse::mixtureByName(s.name), most,
                                                           demoOptions(s.noisy, 100)),
                               export_dir / "demos.npy");
    dse::saveTrajectoryDataset(dse::generateDemonstrations(chain, dse::fr3ReadyPose(), dse::mixtureByName(s.name), 50,
                                                           demoOptions(s.noisy, kReferenceSeed)),
                               export_dir / "reference.npy");
    std::cout << "wrote " << most << " demos and 50 reference trajectories of " << s.name << " to "
              << export_dir.string() << "\n";
    return 0;
  }

  dse::PriorLibraryOptions library_options;
  library_options.training = training_defaults;
  library_options.training.basis = basis == "identity"  ? dse::TemporalBasis::Kind::kIdentity
                                   : basis == "bspline" ? dse::TemporalBasis::Kind::kBSpline
                                                        : dse::TemporalBasis::Kind::kDct;
  library_options.training.steps = prior_steps;
  library_options.cache_directory = cache;
  library_options.log = &std::cout;
  dse::PriorLibrary library(chain, dse::fr3ReadyPose(), library_options);
  std::cout << "prior data: " << dse::PriorLibrary::names().size() << " sets of " << library_options.demos_per_prior
            << " trajectories (" << seconds(start) << " s)\n";

  options.search.max_iterations = 20;
  options.log = &std::cout;
  dse::PolicyTrainingOptions few_shot_training = library_options.training;
  few_shot_training.steps = few_shot_steps;

  if (priors_only) {
    std::vector<PriorGate> gates;
    std::vector<few_shot::PathPanel> panels;
    for (const std::string& name : dse::PriorLibrary::names()) {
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

  // The gate of every prior the run composes, first: the comparison means nothing if they fail.
  std::vector<PriorGate> gates;
  for (const NovelSkill& s : skills)
    for (const std::string& name : s.priors)
      if (std::none_of(gates.begin(), gates.end(), [&](const PriorGate& g) { return g.name == name; })) {
        gates.push_back(gatePrior(library, chain, name, options));
        std::cout << "prior " << name << ": " << gates.back().quality << "\n";
      }

  std::string table =
      "| skill | demos | vanilla composition | fine-tuned policy | DSE | floor |\n|---|---|---|---|---|---|\n";
  std::string table_csv = "skill,demos,seeds,method,mmd_fk_mean,mmd_fk_sd,mse_mean,mse_sd,p_median,rejected\n";
  std::string runs_csv =
      "skill,demos,seed,search_gamma,gamma,method,mmd_fk,p_value,roughness_ratio,path_error_m,mse,search_cost,"
      "evaluations,search_seconds,floor_mmd_fk,floor_p_value,weights\n";
  const auto median = [](std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v.empty() ? NAN : v[v.size() / 2];
  };
  for (std::size_t si = 0; si < skills.size(); ++si) {
    const NovelSkill& s = skills[si];
    std::vector<dse::NamedPolicy> priors;
    for (const std::string& name : s.priors) priors.push_back({name, library.policy(name)});
    // Held-out sets per skill, from seeds no other set uses: the reference scores, the fresh set's
    // starts condition the scoring rollouts and, scored itself, give the floor.
    const dse::Index most = *std::max_element(s.demo_counts.begin(), s.demo_counts.end());
    const dse::TrajectoryDataset reference = dse::generateDemonstrations(
        chain, dse::fr3ReadyPose(), dse::mixtureByName(s.name), 50, demoOptions(s.noisy, kReferenceSeed + si));
    const dse::TrajectoryDataset fresh = dse::generateDemonstrations(
        chain, dse::fr3ReadyPose(), dse::mixtureByName(s.name), 50, demoOptions(s.noisy, kFreshSeed + si));
    std::vector<few_shot::PathPanel> panels;
    for (dse::Index count : s.demo_counts) {
      std::vector<double> mmd[3], mse[3], p[3], floor_mmd;
      int rejected[3] = {0, 0, 0};
      for (int seed = 1; seed <= seeds; ++seed) {
        std::cout << "\n== " << s.name << ", " << count << " demos, seed " << seed << " (" << seconds(start)
                  << " s) ==\n";
        // The demos of a seed are nested: the 5 are the first of the 15, which are the first of the 40.
        const dse::TrajectoryDataset pool = dse::generateDemonstrations(
            chain, dse::fr3ReadyPose(), dse::mixtureByName(s.name), most, demoOptions(s.noisy, 100 * seed + si));
        std::vector<dse::Index> first(static_cast<std::size_t>(count));
        for (dse::Index i = 0; i < count; ++i) first[static_cast<std::size_t>(i)] = i;
        const dse::TrajectoryDataset demos = pool.select(first);
        dse::PolicyTrainingOptions training = few_shot_training;
        training.seed = 7000 + 100 * seed + count;
        const auto config =
            dse::policyTrainingConfig(demos, library.normalizer(), library.basis(), library.schedule(), training);
        const std::string label = dse::formatMessage("fewshot-", s.name, "-", count, "-seed", seed);
        const dse::PipelinePolicy policy = library.cache().getOrTrain<dse::MlpDenoiser<float>>(label, config, [&] {
          std::cout << "training the few-shot policy on " << count << " demos, " << training.steps << " steps\n";
          return dse::trainPolicy(demos, library.normalizer(), library.basis(), library.schedule(), training,
                                  &std::cout);
        });
        // Cross-fitting: fold f holds out one half of the demos and trains on the other.
        std::vector<dse::CrossFitFold> folds;
        if (cross_fit && count >= 4) {
          const dse::Index half = count / 2;
          for (int f = 0; f < 2; ++f) {
            std::vector<dse::Index> held, kept;
            for (dse::Index i = 0; i < count; ++i) ((i < half) == (f == 0) ? held : kept).push_back(i);
            const dse::TrajectoryDataset fold_demos = demos.select(kept);
            dse::PolicyTrainingOptions fold_training = training;
            fold_training.seed = training.seed + 1 + static_cast<std::uint64_t>(f);
            const auto fold_config = dse::policyTrainingConfig(fold_demos, library.normalizer(), library.basis(),
                                                               library.schedule(), fold_training);
            const dse::PipelinePolicy fold_policy = library.cache().getOrTrain<dse::MlpDenoiser<float>>(
                dse::formatMessage(label, "-fold", f), fold_config, [&] {
                  std::cout << "training the fold-" << f << " policy on " << fold_demos.count() << " demos\n";
                  return dse::trainPolicy(fold_demos, library.normalizer(), library.basis(), library.schedule(),
                                          fold_training);
                });
            folds.push_back({fold_policy, demos.select(held)});
          }
        }
        options.seed = 10 * seed;
        options.search.seed = seed;
        const dse::FewShotExperiment experiment(chain, library.normalizer(), library.schedule(), options);
        const dse::FewShotResult r =
            experiment.run(priors, {s.name + " demos", policy}, demos, &reference, &fresh, folds);
        floor_mmd.push_back(r.floor.mmd);
        std::cout << "  floor (50 fresh trajectories of the skill): MMD-FK " << r.floor.mmd
                  << ", p = " << r.floor.p_value << "\n";
        for (int m = 0; m < 3; ++m) {
          const dse::MethodResult& method = r.methods[static_cast<std::size_t>(m)];
          mmd[m].push_back(method.mmd_fk);
          mse[m].push_back(method.mse);
          p[m].push_back(method.quality.p_value);
          rejected[m] += method.quality.p_value <= 0.05;
          std::string w;
          for (dse::Index i = 0; i < method.weights.size(); ++i)
            w += dse::formatMessage(i ? " " : "", method.members[static_cast<std::size_t>(i)], "=", method.weights[i]);
          runs_csv += dse::formatMessage(s.name, ",", count, ",", seed, ",", r.search_gamma, ",", r.gamma, ",",
                                         method.name, ",", method.mmd_fk, ",", method.quality.p_value, ",",
                                         method.quality.roughness_ratio, ",", method.quality.path_error, ",",
                                         method.mse, ",", method.search_cost, ",", method.evaluations, ",",
                                         method.search_seconds, ",", r.floor.mmd, ",", r.floor.p_value, ",", w, "\n");
          std::cout << "  " << method.name << ": " << method.quality << ", MSE " << method.mse << "\n";
        }
        dse::writeFileAtomically(out / "runs.csv", runs_csv);  // after every run: a long run keeps its results
        if (seed == 1 && (panels.empty() || count == 15)) {
          panels = {{s.name + dse::formatMessage(" demos (", count, ")"), demos.trajectories()}};
          for (const auto& method : r.methods) panels.push_back({method.name, method.rollouts});
        }
      }
      const auto cell = [&](int m) {
        return dse::formatMessage(fmt(mmd[m], 4), " / ", fmt(mse[m], 4), " (p ", fmt({median(p[m])}, 2),
                                  rejected[m] ? dse::formatMessage(", ", rejected[m], " rejected") : "", ")");
      };
      table += dse::formatMessage("| ", s.name, " | ", count, " | ", cell(0), " | ", cell(1), " | ", cell(2), " | ",
                                  fmt(floor_mmd, 4), " |\n");
      const char* names[] = {"vanilla", "fine-tuned", "dse"};
      for (int m = 0; m < 3; ++m)
        table_csv += dse::formatMessage(s.name, ",", count, ",", seeds, ",", names[m], ",", stats(mmd[m]).mean, ",",
                                        stats(mmd[m]).sd, ",", stats(mse[m]).mean, ",", stats(mse[m]).sd, ",",
                                        median(p[m]), ",", rejected[m], "\n");
    }
    std::string stem = s.name;
    for (char& c : stem)
      if (!std::isalnum(static_cast<unsigned char>(c))) c = '_';
    few_shot::plotPaths(chain, horizon, panels, 5, out / ("paths-" + stem));
  }
  table += dse::formatMessage(
      "\nMMD^2_u-FK of 50 rollouts against 50 held-out trajectories of the skill / MSE to the demos [rad^2]; mean ± "
      "sample sd over ",
      seeds,
      " seed(s); (median permutation p-value over the seeds, and how many seeds rejected at "
      "0.05). Rollouts start from the starts of 50 other held-out trajectories, which scored the same way are the "
      "floor. Search gamma: the median heuristic on the demos; score gamma: on the reference (runs.csv).\n\n"
      "Priors composed:\n\n",
      priorTable(gates));
  dse::writeFileAtomically(out / "results.md", table);
  dse::writeFileAtomically(out / "results.csv", table_csv);
  dse::writeFileAtomically(out / "runs.csv", runs_csv);
  std::cout << "\n" << table;

  if (full || composition) {
    // Table I: weights 1/2, 1/2; each set's rollouts from the target's initial configurations.
    dse::FewShotExperiment experiment(chain, library.normalizer(), library.schedule(), options);
    // Held-out sets of each prior (as the gate's), and one fresh set whose starts condition every
    // rollout: all skills start from the same distribution of poses.
    const auto heldOut = [&](const std::string& name, std::uint64_t base) {
      const auto& names = dse::PriorLibrary::names();
      const auto i = static_cast<std::uint64_t>(std::find(names.begin(), names.end(), name) - names.begin());
      dse::DemonstrationOptions demo = library.options().demonstrations;
      demo.seed = base + i;
      return dse::generateDemonstrations(chain, dse::fr3ReadyPose(), dse::mixtureByName(name), 50, demo);
    };
    const dse::TrajectoryDataset spiral = dse::generateDemonstrations(
        chain, dse::fr3ReadyPose(), dse::mixtureByName("SpiralX"), 50, demoOptions(false, kReferenceSeed));
    const dse::TrajectoryDataset starts = heldOut("LineX", kPriorFreshSeed);
    std::map<std::string, dse::TrajectoryDataset> target;
    for (const char* name : {"Line+X/+Y", "Line+X/-Y", "LineX", "CircleX"})
      target.emplace(name, heldOut(name, kPriorReferenceSeed));
    target.emplace("SpiralX", spiral);
    dse::Batch<double> pooled(0, spiral.trajectories().cols());
    for (const auto& [name, set] : target) {
      pooled.conservativeResize(pooled.rows() + set.count(), Eigen::NoChange);
      pooled.bottomRows(set.count()) = set.trajectories();
    }
    const double gamma = experiment.medianGamma(dse::TrajectoryDataset(pooled, horizon));
    const auto mmd = [&](std::vector<dse::AnyScoreModel<float>> members, const std::string& against) {
      const Eigen::VectorXd w =
          Eigen::VectorXd::Constant(static_cast<dse::Index>(members.size()), 1.0 / members.size());
      return fmt({experiment.composedMmd(members, w, target.at(against), gamma, 50, 77, nullptr, &starts)}, 3);
    };
    const auto A = library.policy("Line+X/+Y"), B = library.policy("Line+X/-Y");
    const auto L = library.policy("LineX"), C = library.policy("CircleX");
    std::string md = dse::formatMessage(
        "| composed (w = 1/2, 1/2) | vs +X/+Y data | vs +X/-Y data | vs LineX (+X) data | vs CircleX data | vs SpiralX "
        "|\n"
        "|---|---|---|---|---|---|\n| Line+X/+Y ∘ Line+X/-Y | ",
        mmd({A, B}, "Line+X/+Y"), " | ", mmd({A, B}, "Line+X/-Y"), " | ", mmd({A, B}, "LineX"), " | | |\n",
        "| LineX ∘ CircleX (spiral) | | | ", mmd({L, C}, "LineX"), " | ", mmd({L, C}, "CircleX"), " | ",
        mmd({L, C}, "SpiralX"), " |\n", "| self-comparison | ", mmd({A}, "Line+X/+Y"), " | ", mmd({B}, "Line+X/-Y"),
        " | ", mmd({L}, "LineX"), " | ", mmd({C}, "CircleX"), " | |\n",
        "\nMMD^2_u-FK of 50 rollouts, from the starts of 50 fresh trajectories, against 50 held-out trajectories "
        "of each set (self-comparison: a prior against its own held-out set); gamma = ",
        fmt({gamma}, 1), " 1/m^2, the median heuristic on the pooled held-out sets\n");
    dse::writeFileAtomically(out / "composition.md", md);
    std::cout << "\n" << md;
  }
  std::cout << "\ncache: " << library.cache().hits() << " models loaded, " << library.cache().misses()
            << " trained; done in " << seconds(start) << " s\n";
  return 0;
} catch (const dse::Error& e) {
  std::cerr << "few_shot: " << e.what() << "\n";
  return 1;
}
