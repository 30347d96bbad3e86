// dse-fewshot: learn a new movement from a few demonstrations of your own by composing it with
// prior policies (Diffusion Score Equilibrium), on any serial robot described by a URDF.
//
//   dse-fewshot --demos my_demos.npy --prior line.npy --prior circle.dsepol [--reference ref.npy]
//
// Inputs: trajectories as .npy (shape (count, horizon, dof), radians), .npz or .csv
// (dse/data/trajectory_dataset.hpp); priors as datasets (trained here, cached under --cache) or as
// trained policy files (.dsepol, e.g. a previous run's). All policies share one normaliser: the
// one the given policy files carry (they must agree), else a min-max fit over the prior datasets
// and the demos.
// Outputs in --out: fewshot.dsepol (the policy trained on the demos), dse.composed and
// vanilla.composed (composed policies: members + weights, loadable with
// dse::loadComposedPolicy), weights.csv, rollouts-{vanilla,fine-tuned,dse}.npy shaped
// (count, horizon, dof), and report.md; with --reference, MMD-FK of each method against it.
//   dse-fewshot --sample dse.composed --demos starts.npy --out DIR
// draws rollouts of a saved composed policy from the initial configurations of a trajectory file.
#include <CLI/CLI.hpp>

#include <cstdio>
#include <filesystem>
#include <iostream>
#include <optional>
#include <string>
#include <vector>

#include "dse/dse.hpp"
#include "dse/persistence/composed_policy_file.hpp"

namespace {

using Model = dse::MlpDenoiser<float>;

bool isPolicyFile(const std::filesystem::path& p) { return p.extension() == ".dsepol"; }

dse::TrajectoryDataset loadTrajectories(const std::filesystem::path& path, const dse::SerialChain<double>& chain,
                                        dse::Index horizon) {
  dse::DatasetLoadOptions o;
  o.expected_dof = chain.dof();
  o.lower_limits = chain.lowerLimits();
  o.upper_limits = chain.upperLimits();
  dse::TrajectoryDataset d = dse::loadTrajectoryDataset(path, o);
  if (horizon > 0 && d.horizon() != horizon)
    throw dse::InvalidArgument(
        dse::formatMessage(path.string(), ": horizon ", d.horizon(), ", the other inputs have ", horizon));
  return d;
}

std::string fixed(double x, int digits) {
  char out[32];
  std::snprintf(out, sizeof out, "%.*f", digits, x);
  return out;
}

void writeRollouts(const dse::Batch<double>& rollouts, dse::Index horizon, const std::filesystem::path& path) {
  dse::saveTrajectoryDataset(dse::TrajectoryDataset(rollouts, horizon), path);
}

}  // namespace

int main(int argc, char** argv) try {
  CLI::App app{"dse-fewshot: few-shot learning of a movement by composing diffusion policies (DSE)"};
  std::filesystem::path urdf = dse::fr3UrdfPath(), demos_path, reference_path, out = "out/dse-fewshot",
                        cache = "out/cache", sample_path;
  std::string base_link, tip_link;
  std::vector<std::filesystem::path> prior_paths;
  dse::PolicyTrainingOptions training;
  int few_shot_steps = 1000;
  dse::FewShotOptions options;
  app.add_option("--urdf", urdf, "robot description (default: the bundled FR3)")->check(CLI::ExistingFile);
  app.add_option("--base-link", base_link, "first link of the chain (default: the URDF's root)");
  app.add_option("--tip-link", tip_link, "last link of the chain (default: the single leaf)");
  app.add_option("--demos", demos_path, "few-shot demonstrations (.npy/.npz/.csv)")
      ->required()
      ->check(CLI::ExistingFile);
  app.add_option("--prior", prior_paths, "a prior: a dataset (.npy/.npz/.csv) or a policy (.dsepol); repeatable")
      ->check(CLI::ExistingFile);
  app.add_option("--reference", reference_path, "held-out trajectories of the skill to score against")
      ->check(CLI::ExistingFile);
  app.add_option("--sample", sample_path, "draw rollouts of this composed policy from the demos' starts and exit")
      ->check(CLI::ExistingFile);
  app.add_option("--out", out, "output directory")->capture_default_str();
  app.add_option("--cache", cache, "model cache directory ('' disables)")->capture_default_str();
  app.add_option("--steps", training.steps, "training steps per prior dataset")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--few-shot-steps", few_shot_steps, "training steps of the few-shot policy")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--rollouts", options.rollouts, "rollouts per method")
      ->capture_default_str()
      ->check(CLI::Range(2, 100000));
  app.add_option("--inference-steps", options.inference_steps, "DDIM steps (0: DDPM over every training step)")
      ->capture_default_str();
  app.add_option("--clip", options.clip,
                 "x0 clipping bound in the model's units, standardised basis coefficients (0: off)")
      ->capture_default_str();
  app.add_option("--seed", options.seed, "seed of training, search and sampling")->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  std::filesystem::create_directories(out);
  const dse::SerialChain<double> chain = dse::loadUrdfChain(urdf, {.base_link = base_link, .tip_link = tip_link});
  const dse::TrajectoryDataset demos = loadTrajectories(demos_path, chain, 0);
  const dse::Index horizon = demos.horizon();
  std::cout << "robot: " << urdf.string() << " (" << chain.dof() << " joints); " << demos.count()
            << " demonstrations of horizon " << horizon << "\n";

  if (!sample_path.empty()) {
    const auto composed = dse::loadComposedPolicy<Model>(sample_path);
    std::vector<dse::AnyScoreModel<float>> members(composed.members.begin(), composed.members.end());
    const dse::FewShotExperiment experiment(chain, composed.members.front().normalizer(),
                                            composed.members.front().schedule(), options);
    dse::Batch<double> rollouts;
    experiment.composedMmd(members, composed.weights, demos, experiment.medianGamma(demos), options.rollouts,
                           options.seed, &rollouts);
    writeRollouts(rollouts, horizon, out / "rollouts.npy");
    std::cout << "wrote " << (out / "rollouts.npy").string() << " (" << rollouts.rows() << " rollouts)\n";
    return 0;
  }
  if (prior_paths.empty()) throw dse::InvalidArgument("dse-fewshot: give at least one --prior");
  std::optional<dse::TrajectoryDataset> reference;
  if (!reference_path.empty()) reference = loadTrajectories(reference_path, chain, horizon);

  // The shared normaliser: the policies' own, or fitted over the prior datasets and the demos.
  std::vector<std::optional<dse::PipelinePolicy>> loaded;
  std::vector<std::optional<dse::TrajectoryDataset>> datasets;
  std::optional<dse::Normalizer> normalizer;
  std::optional<dse::TemporalBasis> basis;
  std::optional<dse::BetaSchedule> schedule;
  dse::Batch<double> pooled = demos.trajectories();
  for (const auto& p : prior_paths) {
    if (isPolicyFile(p)) {
      loaded.push_back(dse::loadPolicy<Model>(p));
      const dse::PipelinePolicy& policy = *loaded.back();
      if (policy.horizon() != horizon || policy.dof() != chain.dof())
        throw dse::InvalidArgument(dse::formatMessage(p.string(), ": the policy is for horizon ", policy.horizon(),
                                                      " x ", policy.dof(), " joints, the demos are ", horizon, " x ",
                                                      chain.dof()));
      if (normalizer) normalizer->requireSame(policy.normalizer(), p.string() + " and an earlier prior policy");
      if (basis) basis->requireSame(policy.basis(), p.string() + " and an earlier prior policy");
      normalizer = policy.normalizer();
      basis = policy.basis();
      schedule = policy.schedule();
      datasets.emplace_back();
    } else {
      datasets.push_back(loadTrajectories(p, chain, horizon));
      loaded.emplace_back();
      pooled.conservativeResize(pooled.rows() + datasets.back()->count(), Eigen::NoChange);
      pooled.bottomRows(datasets.back()->count()) = datasets.back()->trajectories();
    }
  }
  if (!normalizer) normalizer = dse::Normalizer::fit(dse::Normalizer::Kind::kMinMax, pooled, chain.dof());
  if (!basis) basis = dse::fitTrainingBasis(training, *normalizer, pooled, horizon);
  if (!schedule) schedule = dse::BetaSchedule::cosine(100);

  dse::ModelCache model_cache(cache, &std::cout);
  std::vector<dse::NamedPolicy> priors;
  std::vector<dse::PipelinePolicy> prior_policies;
  for (std::size_t i = 0; i < prior_paths.size(); ++i) {
    const std::string name = prior_paths[i].stem().string();
    if (loaded[i]) {
      prior_policies.push_back(*loaded[i]);
    } else {
      dse::PolicyTrainingOptions t = training;
      t.seed = options.seed * 1000 + i;
      const auto config = dse::policyTrainingConfig(*datasets[i], *normalizer, *basis, *schedule, t);
      prior_policies.push_back(model_cache.getOrTrain<Model>(name, config, [&] {
        std::cout << "training prior " << name << " on " << datasets[i]->count() << " trajectories\n";
        return dse::trainPolicy(*datasets[i], *normalizer, *basis, *schedule, t, &std::cout);
      }));
    }
    priors.push_back({name, prior_policies.back()});
  }
  dse::PolicyTrainingOptions t = training;
  t.steps = few_shot_steps;
  t.seed = options.seed * 1000 + 999;
  const auto config = dse::policyTrainingConfig(demos, *normalizer, *basis, *schedule, t);
  const dse::PipelinePolicy few_shot = model_cache.getOrTrain<Model>("fewshot", config, [&] {
    std::cout << "training the few-shot policy on " << demos.count() << " demonstrations\n";
    return dse::trainPolicy(demos, *normalizer, *basis, *schedule, t, &std::cout);
  });
  dse::savePolicy(few_shot, out / "fewshot.dsepol");

  options.log = &std::cout;
  options.search.seed = options.seed;
  options.search.max_iterations = 20;
  const dse::FewShotExperiment experiment(chain, *normalizer, *schedule, options);
  const dse::FewShotResult r = experiment.run(priors, {"fewshot", few_shot}, demos, reference ? &*reference : nullptr);

  // Composed policies, weights, rollouts, report.
  const auto compose = [&](const dse::MethodResult& m, bool with_few_shot) {
    dse::ComposedPolicy<Model> c;
    c.names = m.members;
    c.members = prior_policies;
    if (with_few_shot) c.members.push_back(few_shot);
    c.weights = m.weights;
    return c;
  };
  dse::saveComposedPolicy(compose(r.methods[0], false), out / "vanilla.composed");
  dse::saveComposedPolicy(compose(r.methods[2], true), out / "dse.composed");
  std::string weights = "method,member,weight\n";
  std::string report = dse::formatMessage(
      "| method | MMD-FK vs reference | p-value | roughness ratio | path error [mm] | MSE to the demos [rad^2] |\n"
      "|---|---|---|---|---|---|\n");
  const char* files[] = {"rollouts-vanilla.npy", "rollouts-fine-tuned.npy", "rollouts-dse.npy"};
  for (int m = 0; m < 3; ++m) {
    const dse::MethodResult& method = r.methods[static_cast<std::size_t>(m)];
    for (dse::Index i = 0; i < method.weights.size(); ++i)
      weights += dse::formatMessage(method.name, ",", method.members[static_cast<std::size_t>(i)], ",",
                                    method.weights[i], "\n");
    const dse::PolicyQuality& q = method.quality;
    report +=
        dse::formatMessage("| ", method.name, " | ", reference ? fixed(method.mmd_fk, 4) : "—", " | ",
                           reference ? fixed(q.p_value, 3) : "—", " | ", reference ? fixed(q.roughness_ratio, 2) : "—",
                           " | ", reference ? fixed(1e3 * q.path_error, 1) : "—", " | ", fixed(method.mse, 5), " |\n");
    writeRollouts(method.rollouts, horizon, out / files[m]);
  }
  report +=
      dse::formatMessage("\nMMD^2_u-FK, RQ kernel gamma = ", fixed(r.gamma, 1), " 1/m^2 (median heuristic on the ",
                         reference ? "reference" : "demos", "); ", fixed(r.seconds, 1), " s\n");
  dse::writeFileAtomically(out / "weights.csv", weights);
  dse::writeFileAtomically(out / "report.md", report);
  std::cout << "\n"
            << report << "wrote " << out.string() << "/{fewshot.dsepol, dse.composed, vanilla.composed, "
            << "weights.csv, rollouts-*.npy, report.md}\n";
  return 0;
} catch (const dse::Error& e) {
  std::cerr << "dse-fewshot: " << e.what() << "\n";
  return 1;
}
