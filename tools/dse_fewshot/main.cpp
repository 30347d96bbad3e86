// dse-fewshot: learn a new movement from a few demonstrations of your own by composing it with
// prior policies (Diffusion Score Equilibrium), on any serial robot described by a URDF.
//
//   dse-fewshot --demos my_demos.npy --prior line.npy --prior circle.dsepol [--reference ref.npy]
//   dse-fewshot --demos demo.hdf5 --key robot0_joint_pos --prior line.hdf5 --horizon 32
//
// Inputs: trajectories as .npy (shape (count, horizon, dof), radians), .npz or .csv
// (dse/data/trajectory_dataset.hpp), or as robomimic HDF5 episode files (.hdf5/.h5: data/demo_<k>/
// obs/<--key>, dse/hdf5/episode_file.hpp), each episode resampled to the horizon in time when every
// episode has time stamps, else in phase (--resample-by; the run prints which). The horizon is
// --horizon, else that of the first input that has one (the demos, --sample's composed policy, a
// prior policy or dataset, the reference, the fresh set); every input must agree with it. Priors
// are datasets (trained here, cached under --cache) or trained policy files (.dsepol, e.g. a
// previous run's). All policies share one normaliser: the one the given policy files carry (they
// must agree), else a min-max fit over the prior datasets and the demos.
// DSE's weights come from the held-out search (dse/pipeline/few_shot_experiment.hpp): every demo
// scored, from its own start, against a composition whose few-shot member never saw it.
// Outputs in --out: fewshot.dsepol (DSE's few-shot member), trained.dsepol and fine-tuned.dsepol
// (the two baselines), dse.composed and vanilla.composed (composed policies: members + weights,
// loadable with dse::loadComposedPolicy), weights.csv, rollouts-<method>.npy (vanilla, trained, fine-tuned, dse, bound)
// shaped (count, horizon, dof), and report.md; with --reference, MMD-FK of each method against it, from the starts of
// --fresh (independent trajectories of the skill), which scored themselves give the floor. With --view,
// also view.html: the 3-D viewer page of the demos, every method's rollouts and the reference (one
// self-contained file that opens from the file system; dse/view/view_page.hpp), each rollout's path
// error and, with --reference, its share of its method's MMD-FK shown on hover.
//   dse-fewshot --sample dse.composed --demos starts.npy --out DIR
// draws rollouts of a saved composed policy from the initial configurations of a trajectory file.
#include <CLI/CLI.hpp>

#include <algorithm>
#include <cctype>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <optional>
#include <string>
#include <vector>

#include "common/member_cli.hpp"
#include "common/sampling_cli.hpp"
#include "dse/dse.hpp"
#include "dse/persistence/composed_policy_file.hpp"
#include "dse/pipeline/rollout_figures.hpp"
#include "dse/view/view_page.hpp"
#if defined(DSE_HAS_HDF5)
#include "dse/hdf5.hpp"
#endif

namespace {

using Model = dse::MlpDenoiser<float>;

bool isPolicyFile(const std::filesystem::path& p) { return p.extension() == ".dsepol"; }

// A robomimic episode file (.hdf5 or .h5, any case): read with dse::readHdf5Episodes.
bool isEpisodeFile(const std::filesystem::path& p) {
  std::string extension = p.extension().string();
  for (char& c : extension) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return extension == ".hdf5" || extension == ".h5";
}

struct EpisodeReading {
  std::string key;
  dse::EpisodeTiming timing = dse::EpisodeTiming::kAutomatic;
};

// Built without HDF5, an episode file is refused (dse::Error) before anything else is read.
void requireEpisodeReader([[maybe_unused]] const std::filesystem::path& path, [[maybe_unused]] const std::string& key) {
#if !defined(DSE_HAS_HDF5)
  if (isEpisodeFile(path))
    throw dse::Error(dse::formatMessage(path.string(),
                                        ": dse-fewshot was built without HDF5, so it cannot read HDF5 episode files "
                                        "(install libhdf5-dev and rebuild, or convert the file: python3 -m "
                                        "dse.convert_episodes ",
                                        path.string(), " ", key, " --horizon H --out demos.npy)"));
#endif
}

// The trajectories of a file; an episode file's resampled to `horizon` (which must then be > 0).
dse::TrajectoryDataset loadTrajectories(const std::filesystem::path& path, const dse::SerialChain<double>& chain,
                                        dse::Index horizon, const EpisodeReading& episodes) {
  dse::DatasetLoadOptions o;
  o.expected_dof = chain.dof();
  o.lower_limits = chain.lowerLimits();
  o.upper_limits = chain.upperLimits();
  if (isEpisodeFile(path)) {
#if defined(DSE_HAS_HDF5)
    const dse::Hdf5Episodes e = dse::readHdf5Episodes(path, episodes.key, horizon, {episodes.timing, o});
    const auto [shortest, longest] = std::minmax_element(e.lengths.begin(), e.lengths.end());
    const bool chosen = episodes.timing == dse::EpisodeTiming::kAutomatic;
    std::cout << path.string() << ": " << e.dataset.count() << " episodes of " << *shortest << "-" << *longest
              << " samples of " << episodes.key << ", resampled in " << dse::episodeTimingName(e.resampled_by) << " to "
              << horizon << " waypoints ("
              << (!chosen                                       ? "--resample-by"
                  : e.resampled_by == dse::EpisodeTiming::kTime ? "every episode has time stamps"
                                                                : "not every episode has time stamps")
              << ")\n";
    return e.dataset;
#else
    requireEpisodeReader(path, episodes.key);
#endif
  }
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
  std::filesystem::path urdf = dse::fr3UrdfPath(), demos_path, reference_path, fresh_path, out = "out/dse-fewshot",
                        cache = "out/cache", sample_path;
  std::string base_link, tip_link, member = "chosen", objective = "held-out";
  std::vector<std::filesystem::path> prior_paths;
  dse::PolicyTrainingOptions training;
  dse::FewShotMemberOptions members;
  dse::FewShotOptions options;
  app.add_option("--urdf", urdf, "robot description (default: the bundled FR3)")->check(CLI::ExistingFile);
  app.add_option("--base-link", base_link, "first link of the chain (default: the URDF's root)");
  app.add_option("--tip-link", tip_link, "last link of the chain (default: the single leaf)");
  app.add_option("--demos", demos_path,
                 "few-shot demonstrations (.npy/.npz/.csv, or a robomimic .hdf5/.h5 episode file), at least 2")
      ->required()
      ->check(CLI::ExistingFile);
  app.add_option("--prior", prior_paths,
                 "a prior: a dataset (.npy/.npz/.csv or a robomimic .hdf5/.h5 episode file) or a policy (.dsepol); "
                 "repeatable")
      ->check(CLI::ExistingFile);
  EpisodeReading episodes{"robot0_joint_pos"};
  std::string resample_by = "automatic";
  dse::Index horizon_option = 0;
  app.add_option("--key", episodes.key,
                 "the joint positions in every HDF5 episode file given (demos, priors, reference, fresh): "
                 "data/demo_<k>/obs/<key>")
      ->capture_default_str();
  app.add_option("--resample-by", resample_by,
                 "episodes of HDF5 files resampled to the horizon in time (needs time stamps), in phase (the sample "
                 "index), or automatic: in time when every episode of a file has time stamps")
      ->capture_default_str()
      ->check(CLI::IsMember({"automatic", "time", "phase"}));
  app.add_option("--horizon", horizon_option,
                 "waypoints per trajectory, for HDF5 episode files (default: the horizon of the first input that has "
                 "one: a .npy/.npz/.csv file or a policy)")
      ->check(CLI::Range(dse::Index{1}, dse::Index{1000000}));
  app.add_option("--reference", reference_path, "held-out trajectories of the skill to score against")
      ->check(CLI::ExistingFile);
  app.add_option("--fresh", fresh_path,
                 "other held-out trajectories of the skill: their starts condition the scoring rollouts, and scored "
                 "against the reference they are the floor (default: the reference's own starts, no floor)")
      ->check(CLI::ExistingFile);
  app.add_option("--sample", sample_path, "draw rollouts of this composed policy from the demos' starts and exit")
      ->check(CLI::ExistingFile);
  app.add_option("--out", out, "output directory")->capture_default_str();
  dse_tools::addCacheOption(app, cache);
  app.add_option("--steps", training.steps, "training steps per prior dataset")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--few-shot-steps", members.trained.steps, "training steps of the policy trained on the demos")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--fine-tune-steps", members.fine_tune_steps,
                 "candidate fine-tuning step counts of the closest prior, chosen by the held-out score")
      ->capture_default_str();
  const dse_tools::MemberCli member_cli(app, members);
  app.add_option("--objective", objective,
                 "DSE's search objective: held-out (each demo from its own start), held-out-marginal (from every "
                 "demo's start) or in-sample (the paper's)")
      ->capture_default_str()
      ->check(CLI::IsMember({"held-out", "held-out-marginal", "in-sample"}));
  app.add_option("--rollouts", options.rollouts, "rollouts per method")
      ->capture_default_str()
      ->check(CLI::Range(2, 100000));
  dse_tools::addSamplingOptions(app, options);
  app.add_option("--seed", options.seed, "seed of training, search and sampling")->capture_default_str();
  bool view = false;
  app.add_flag("--view", view,
               "also write <out>/view.html, the 3-D viewer page of the demos, the rollouts and the reference");
  CLI11_PARSE(app, argc, argv);
  for (const auto& p : {demos_path, reference_path, fresh_path}) requireEpisodeReader(p, episodes.key);
  for (const auto& p : prior_paths) requireEpisodeReader(p, episodes.key);
  // The template first: a run of minutes should not end on a missing file.
  const std::filesystem::path view_template = view ? dse::viewTemplatePath() : std::filesystem::path();
  std::filesystem::create_directories(out);
  const dse::SerialChain<double> chain = dse::loadUrdfChain(urdf, {.base_link = base_link, .tip_link = tip_link});
  episodes.timing = dse::episodeTimingByName(resample_by);

  // The horizon: --horizon, else the first input's that has one; episode files are resampled to it.
  dse::Index horizon = horizon_option;
  std::optional<dse::TrajectoryDataset> demos_read;
  if (!isEpisodeFile(demos_path)) {
    demos_read = loadTrajectories(demos_path, chain, horizon, episodes);
    horizon = demos_read->horizon();
  }
  std::optional<dse::ComposedPolicy<Model>> composed;
  std::vector<std::optional<dse::PipelinePolicy>> loaded(prior_paths.size());
  std::vector<std::optional<dse::TrajectoryDataset>> datasets(prior_paths.size());
  std::optional<dse::TrajectoryDataset> reference, fresh;
  if (!sample_path.empty()) {
    composed = dse::loadComposedPolicy<Model>(sample_path);
    if (horizon == 0) horizon = composed->members.front().horizon();
  } else {
    for (std::size_t i = 0; i < prior_paths.size(); ++i) {
      if (isPolicyFile(prior_paths[i])) {
        loaded[i] = dse::loadPolicy<Model>(prior_paths[i]);
        if (horizon == 0) horizon = loaded[i]->horizon();
      } else if (!isEpisodeFile(prior_paths[i])) {
        datasets[i] = loadTrajectories(prior_paths[i], chain, horizon, episodes);
        horizon = datasets[i]->horizon();
      }
    }
    if (!reference_path.empty() && !isEpisodeFile(reference_path)) {
      reference = loadTrajectories(reference_path, chain, horizon, episodes);
      horizon = reference->horizon();
    }
    if (!fresh_path.empty() && !isEpisodeFile(fresh_path)) {
      fresh = loadTrajectories(fresh_path, chain, horizon, episodes);
      horizon = fresh->horizon();
    }
  }
  if (horizon == 0)
    throw dse::InvalidArgument(
        "dse-fewshot: every input is an HDF5 episode file, so none fixes the horizon: give --horizon H (waypoints "
        "per trajectory)");
  const dse::TrajectoryDataset demos =
      demos_read ? std::move(*demos_read) : loadTrajectories(demos_path, chain, horizon, episodes);
  std::cout << "robot: " << urdf.string() << " (" << chain.dof() << " joints); " << demos.count()
            << " demonstrations of horizon " << horizon << "\n";

  if (composed) {
    std::vector<dse::AnyScoreModel<float>> members_of(composed->members.begin(), composed->members.end());
    const dse::FewShotExperiment experiment(chain, composed->members.front().normalizer(),
                                            composed->members.front().schedule(), options);
    const dse::Batch<double> rollouts =
        experiment.sample(members_of, composed->weights, demos, options.rollouts, options.seed);
    writeRollouts(rollouts, horizon, out / "rollouts.npy");
    std::cout << "wrote " << (out / "rollouts.npy").string() << " (" << rollouts.rows() << " rollouts)\n";
    if (view) {
      dse::ViewScene scene(chain, "dse-fewshot --sample " + sample_path.filename().string());
      scene.addGroup("starts", demos.trajectories());
      scene.addGroup("rollouts", rollouts);
      dse::writeViewPage(out / "view.html", scene, view_template);
      std::cout << "wrote " << (out / "view.html").string() << "\n";
    }
    return 0;
  }
  // Every count and shape is checked before anything trains.
  if (demos.count() < 2)
    throw dse::InvalidArgument(dse::formatMessage("dse-fewshot: ", demos_path.string(), ": ", demos.count(),
                                                  " demonstration; the weight search and MMD^2_u need at least 2"));
  if (prior_paths.empty()) throw dse::InvalidArgument("dse-fewshot: give at least one --prior");
  if (!reference_path.empty() && !reference) reference = loadTrajectories(reference_path, chain, horizon, episodes);
  if (!fresh_path.empty()) {
    if (!reference) throw dse::InvalidArgument("dse-fewshot: --fresh scores against --reference; give both");
    if (!fresh) fresh = loadTrajectories(fresh_path, chain, horizon, episodes);
    if (fresh->count() < 2)
      throw dse::InvalidArgument(dse::formatMessage("dse-fewshot: ", fresh_path.string(), ": ", fresh->count(),
                                                    " trajectory; the floor needs at least 2"));
  }
  if (reference && reference->count() < 2)
    throw dse::InvalidArgument(dse::formatMessage("dse-fewshot: ", reference_path.string(), ": ", reference->count(),
                                                  " trajectory; MMD^2_u needs at least 2"));

  // The shared normaliser: the policies' own, or fitted over the prior datasets and the demos.
  std::optional<dse::Normalizer> normalizer;
  std::optional<dse::TemporalBasis> basis;
  std::optional<dse::BetaSchedule> schedule;
  dse::Batch<double> pooled = demos.trajectories();
  for (std::size_t i = 0; i < prior_paths.size(); ++i) {
    const std::filesystem::path& p = prior_paths[i];
    if (loaded[i]) {
      const dse::PipelinePolicy& policy = *loaded[i];
      if (policy.horizon() != horizon || policy.dof() != chain.dof())
        throw dse::InvalidArgument(dse::formatMessage(p.string(), ": the policy is for horizon ", policy.horizon(),
                                                      " x ", policy.dof(), " joints, the demos are ", horizon, " x ",
                                                      chain.dof()));
      if (normalizer) normalizer->requireSame(policy.normalizer(), p.string() + " and an earlier prior policy");
      if (basis) basis->requireSame(policy.basis(), p.string() + " and an earlier prior policy");
      normalizer = policy.normalizer();
      basis = policy.basis();
      schedule = policy.schedule();
    } else {
      if (!datasets[i]) datasets[i] = loadTrajectories(p, chain, horizon, episodes);
      pooled.conservativeResize(pooled.rows() + datasets[i]->count(), Eigen::NoChange);
      pooled.bottomRows(datasets[i]->count()) = datasets[i]->trajectories();
    }
  }
  if (!normalizer) normalizer = dse::Normalizer::fit(dse::Normalizer::Kind::kMinMax, pooled, chain.dof());
  if (!basis) basis = dse::fitTrainingBasis(training, *normalizer, pooled, horizon);
  if (!schedule) schedule = dse::BetaSchedule::cosine(100);
  options.log = &std::cout;
  options.search.seed = options.seed;
  options.search.max_iterations = 20;
  options.objective = objective == "held-out"            ? dse::SearchObjective::kHeldOut
                      : objective == "held-out-marginal" ? dse::SearchObjective::kHeldOutMarginal
                                                         : dse::SearchObjective::kInSample;
  const dse::FewShotExperiment experiment(chain, *normalizer, *schedule, options);
  dse::warnOfCoefficientsBeyondTheClip(std::cout, demos, *normalizer, *basis, options.clip, demos_path.string());

  dse::ModelCache model_cache(cache, &std::cout);
  std::vector<dse::NamedPolicy> priors;
  std::vector<dse::BasePolicy> bases;
  for (std::size_t i = 0; i < prior_paths.size(); ++i) {
    const std::string name = prior_paths[i].stem().string();
    if (loaded[i]) {
      dse::ConfigText config;
      const std::string bytes = dse::readFile(prior_paths[i]);
      config.add("policy_file.bytes", dse::formatMessage(bytes.size(), ":", dse::crc32(bytes)));
      bases.push_back({name, *loaded[i], config});
    } else {
      dse::PolicyTrainingOptions t = training;
      t.seed = options.seed * 1000 + i;
      const auto config = dse::policyTrainingConfig(*datasets[i], *normalizer, *basis, *schedule, t);
      bases.push_back({name,
                       model_cache.getOrTrain<Model>(name, config,
                                                     [&] {
                                                       std::cout << "training prior " << name << " on "
                                                                 << datasets[i]->count() << " trajectories\n";
                                                       return dse::trainPolicy(*datasets[i], *normalizer, *basis,
                                                                               *schedule, t, &std::cout);
                                                     }),
                       config});
    }
    priors.push_back({name, bases.back().policy});
  }
  members.trained.basis = training.basis;
  members.trained.coefficients = training.coefficients;
  members.trained.seed = options.seed * 1000 + 999;
  members.fine_tune.seed = members.trained.seed;
  member_cli.apply();
  members.log = &std::cout;
  const dse::FewShotMembers m = dse::trainFewShotMembers(experiment, bases, demos, *normalizer, *basis, *schedule,
                                                         members, model_cache, "fewshot");
  dse::savePolicy(m.memberPolicy(), out / "fewshot.dsepol");
  dse::savePolicy(m.trained, out / "trained.dsepol");
  dse::savePolicy(m.fine_tuned, out / "fine-tuned.dsepol");
  const dse::FewShotPolicies policies{priors,
                                      {"trained", m.trained},
                                      {"fine-tuned " + m.base, m.fine_tuned},
                                      {"fewshot", m.memberPolicy()},
                                      m.crossFitFolds()};
  std::vector<dse::TrajectoryDataset> fresh_sets;
  if (fresh) fresh_sets.push_back(*fresh);
  const dse::FewShotResult r = experiment.run(policies, demos, reference ? &*reference : nullptr, fresh_sets);

  // Composed policies, weights, rollouts, report.
  const auto compose = [&](const dse::MethodResult& method, bool with_few_shot) {
    dse::ComposedPolicy<Model> c;
    c.names = method.members;
    for (const dse::BasePolicy& b : bases) c.members.push_back(b.policy);
    if (with_few_shot) c.members.push_back(m.memberPolicy());
    c.weights = method.weights;
    return c;
  };
  dse::saveComposedPolicy(compose(r.vanilla, false), out / "vanilla.composed");
  dse::saveComposedPolicy(compose(r.dse, true), out / "dse.composed");
  std::string weights = "method,member,weight\n";
  std::string report = dse::formatMessage(
      "| method | MMD-FK vs reference | excess over the floor | p-value | roughness ratio | path error [mm] | MSE to "
      "the demos [rad^2] |\n|---|---|---|---|---|---|---|\n");
  const auto file = [&](const dse::MethodResult* m) { return "rollouts-" + m->id + ".npy"; };
  for (const dse::MethodResult* method : r.methods()) {
    for (dse::Index i = 0; i < method->weights.size(); ++i)
      weights += dse::formatMessage(method->name, ",", method->members[static_cast<std::size_t>(i)], ",",
                                    method->weights[i], "\n");
    const dse::PolicyQuality& q = method->quality;
    const bool scored = reference.has_value();
    report +=
        dse::formatMessage("| ", method->name, " | ", scored ? fixed(method->mmd_fk, 4) : "—", " | ",
                           fresh ? fixed(method->mmd_fk - r.floor.mean, 4) : "—", " | ",
                           scored ? fixed(q.p_value, 3) : "—", " | ", scored ? fixed(q.roughness_ratio, 2) : "—", " | ",
                           scored ? fixed(1e3 * q.path_error, 1) : "—", " | ", fixed(method->mse, 5), " |\n");
    writeRollouts(method->rollouts, horizon, out / file(method));
  }
  if (fresh)
    report += dse::formatMessage("| floor (the fresh set) | ", fixed(r.floor.mean, 4), " | 0 | ",
                                 fixed(r.floor.draws.front().p_value, 3), " | | | |\n");
  report +=
      dse::formatMessage("\nMMD^2_u-FK, RQ kernel gamma = ", fixed(r.gamma, 1), " 1/m^2 (median heuristic on the ",
                         reference ? "reference" : "demos", "); rollouts from the starts of the ",
                         fresh ? "fresh set" : (reference ? "reference (no --fresh: biased low)" : "demos"),
                         "; DSE's search: ", objective, ", its member: ", dse::fewShotMemberName(m.member), " (",
                         m.base, ", ", m.fine_tune_steps, " fine-tuning steps); ", fixed(r.seconds, 1), " s\n");
  dse::writeFileAtomically(out / "weights.csv", weights);
  dse::writeFileAtomically(out / "report.md", report);
  if (view) {
    // Each rollout's figures against the reference (the demos without one), as the report scores them.
    const dse::TrajectoryDataset& target = reference ? *reference : demos;
    const auto figures = [&](const dse::Batch<double>& set) {
      std::vector<dse::ViewFigure> f{{reference ? "path error to the reference [mm]" : "path error to the demos [mm]",
                                      1e3 * dse::rolloutPathErrors(chain, set, target.trajectories())}};
      if (reference) f.push_back({"MMD-FK share", dse::mmdShares(chain, set, reference->trajectories(), r.gamma)});
      return f;
    };
    dse::ViewScene scene(chain, "dse-fewshot: " + demos_path.filename().string());
    scene.addGroup("demos", demos.trajectories(),
                   reference ? figures(demos.trajectories()) : std::vector<dse::ViewFigure>{});
    for (const dse::MethodResult* method : r.methods())
      scene.addGroup(method->id, method->rollouts, figures(method->rollouts));
    if (reference) scene.addGroup("reference", reference->trajectories());
    dse::writeViewPage(out / "view.html", scene, view_template);
  }
  std::cout << "\n"
            << report << "wrote " << out.string() << "/{fewshot.dsepol, trained.dsepol, fine-tuned.dsepol, "
            << "dse.composed, vanilla.composed, weights.csv, rollouts-*.npy, report.md" << (view ? ", view.html" : "")
            << "}\n";
  return 0;
} catch (const dse::Error& e) {
  std::cerr << "dse-fewshot: " << e.what() << "\n";
  return 1;
}
