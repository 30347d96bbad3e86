// Few-shot learning of a new movement on the FR3 by composing diffusion policies (the paper's
// SpiralX experiment, §IV-D): priors Line +X/+Y and CircleX, a handful of SpiralX demonstrations,
// and three ways to get a SpiralX policy:
//   vanilla composition   the priors only, weights found by minimising MMD-FK to the demos
//   fine-tuned            a policy trained on the demos alone
//   DSE                   priors + the demo policy, weights found the same way
// each scored by MMD-FK of 50 rollouts against a held-out reference set of the skill (one gamma
// for all methods: the median heuristic on the reference set), and by the MSE to the demos
// rolled out from the demos' own initial configurations.
//
// Usage: few_shot [--demos N] [--seed S] [--steps K] [--out DIR]
//   --demos  few-shot demonstrations (default 5)        --steps  training steps per prior (3000)
//   --seed   of data, training and sampling (1)         --out    output directory (out/few_shot)
// Writes DIR/results.md, DIR/results.csv, DIR/weights.csv, and DIR/paths.png (gnuplot) of the
// end-effector paths. Everything is seeded: the same arguments print the same numbers.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include "dse/ceres/weight_search.hpp"
#include "dse/core.hpp"
#include "dse/models/mlp_denoiser.hpp"
#include "dse/training/ddpm_trainer.hpp"
#include "dse/training/training_progress.hpp"

namespace {

using Scalar = float;
using Model = dse::MlpDenoiser<Scalar>;
using Kernel = dse::RationalQuadraticKernel<double>;
using Objective = dse::ComposedMmdObjective<Scalar, dse::SerialChain<double>, Kernel>;
constexpr dse::Index kHorizon = 32, kDof = 7, kRollouts = 50, kReference = 50, kPriorDemos = 200;

struct Arguments {
  dse::Index demos = 5;
  std::uint64_t seed = 1;
  int steps = 3000;
  std::filesystem::path out = "out/few_shot";
};

Arguments parse(int argc, char** argv) {
  Arguments a;
  for (int i = 1; i < argc; ++i) {
    const std::string flag = argv[i];
    if (i + 1 >= argc) throw dse::InvalidArgument("few_shot: " + flag + " needs a value");
    const std::string value = argv[++i];
    if (flag == "--demos") a.demos = std::stol(value);
    else if (flag == "--seed") a.seed = std::stoull(value);
    else if (flag == "--steps") a.steps = std::stoi(value);
    else if (flag == "--out") a.out = value;
    else throw dse::InvalidArgument("few_shot: unknown option " + flag);
  }
  if (a.demos < 2) throw dse::InvalidArgument("few_shot: --demos must be >= 2 (MMD^2_u needs two)");
  if (a.steps < 1) throw dse::InvalidArgument("few_shot: --steps must be >= 1");
  return a;
}

double seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

Model train(const char* name, const dse::TrajectoryDataset& data, const dse::Normalizer& normalizer,
            const dse::BetaSchedule& schedule, int steps, std::uint64_t seed) {
  dse::Batch<double> x = data.trajectories();
  normalizer.normalize<double>(x);
  const dse::Batch<double> obs = x.leftCols(kDof);
  dse::MlpArchitecture arch;
  arch.action_dim = kHorizon * kDof;
  arch.observation_dim = kDof;
  dse::Rng rng(seed);
  Model model(arch, rng);
  dse::DdpmTrainerOptions options;
  options.steps = steps;
  options.warmup_steps = steps / 20;
  options.min_learning_rate = 1e-4;
  options.clip_norm = 1.0;
  options.seed = seed;
  options.progress_every = std::max(1, steps / 4);
  std::cout << "training " << name << " on " << data.count() << " trajectories, " << steps << " steps\n";
  options.progress = dse::progressPrinter(std::cout);
  dse::DdpmTrainer<Model> trainer(model, schedule, x, obs, options);
  trainer.train();
  return model;
}

struct Method {
  std::string name;
  std::vector<dse::AnyScoreModel<Scalar>> members;
  Eigen::VectorXd weights;
  double mmd = 0, mse = 0;
  dse::Batch<double> rollouts;
};

}  // namespace

int main(int argc, char** argv) try {
  const Arguments args = parse(argc, argv);
  const auto start = std::chrono::steady_clock::now();
  std::filesystem::create_directories(args.out);
  const dse::SerialChain<double> chain = dse::fr3Chain<double>();
  const dse::BetaSchedule schedule = dse::BetaSchedule::cosine(100);
  // x0 clipped to the normalised data range [-1, 1]: a few-shot policy cannot throw samples out of
  // the joints' range (clip_sample, as LeRobot's diffusion policy with min-max normalisation).
  const dse::SamplingPlan plan = dse::makeDdpmPlan(schedule, {.clip = {.enabled = true, .lower = -1.0, .upper = 1.0}});

  // 1. Data: the priors' datasets, the few-shot demos and a held-out reference set of SpiralX.
  dse::DemonstrationOptions demo;
  demo.horizon = kHorizon;
  demo.seed = args.seed;
  const auto line = dse::generateDemonstrations(chain, dse::fr3ReadyPose(), dse::linePlusXOrPlusY(), kPriorDemos, demo);
  demo.seed = args.seed + 1;
  const auto circle =
      dse::generateDemonstrations(chain, dse::fr3ReadyPose(), dse::SkillMixture::of(dse::circleSkill(dse::Axis::kX)),
                                  kPriorDemos, demo);
  demo.seed = args.seed + 2;
  const auto spiral = dse::generateDemonstrations(chain, dse::fr3ReadyPose(), dse::SkillMixture::of(dse::spiralXSkill()),
                                                  args.demos + kReference, demo);
  std::vector<dse::Index> first(static_cast<std::size_t>(args.demos)), rest(static_cast<std::size_t>(kReference));
  for (dse::Index i = 0; i < args.demos; ++i) first[static_cast<std::size_t>(i)] = i;
  for (dse::Index i = 0; i < kReference; ++i) rest[static_cast<std::size_t>(i)] = args.demos + i;
  const dse::TrajectoryDataset demos = spiral.select(first), reference = spiral.select(rest);
  std::cout << "data: " << line.count() << " Line+X/+Y, " << circle.count() << " CircleX, " << demos.count()
            << " SpiralX demos, " << reference.count() << " held-out SpiralX (" << seconds(start) << " s)\n";

  // One normaliser for every policy of the composition: fitted on all the data they see.
  dse::Batch<double> all(line.count() + circle.count() + demos.count(), kHorizon * kDof);
  all << line.trajectories(), circle.trajectories(), demos.trajectories();
  const dse::Normalizer normalizer = dse::Normalizer::fit(dse::Normalizer::Kind::kMinMax, all, kDof);

  // 2. Policies.
  std::vector<dse::AnyScoreModel<Scalar>> priors;
  priors.emplace_back(train("Line+X/+Y", line, normalizer, schedule, args.steps, args.seed + 10));
  priors.emplace_back(train("CircleX", circle, normalizer, schedule, args.steps, args.seed + 11));
  const dse::AnyScoreModel<Scalar> few_shot = train("few-shot SpiralX", demos, normalizer, schedule,
                                                    std::max(200, args.steps / 3), args.seed + 12);

  // 3. MMD-FK: one gamma for every method, the median heuristic on the reference set.
  const dse::FkFeatures demo_features = dse::computeFkFeatures(chain, demos.trajectories(), kHorizon);
  const dse::FkFeatures reference_features = dse::computeFkFeatures(chain, reference.trajectories(), kHorizon);
  const double gamma = dse::medianHeuristicGamma(reference_features, reference_features);
  const dse::FkKernel<Kernel> kernel(Kernel(gamma), demo_features);
  std::cout << "MMD-FK: RQ kernel, gamma = " << gamma << " 1/m^2 (median heuristic on the reference set)\n";

  // Observations of the search's and the evaluation's samples: the demos' initial configurations.
  const auto observations = [&](const dse::TrajectoryDataset& from, dse::Index count) {
    dse::Batch<double> obs(count, kDof);
    for (dse::Index i = 0; i < count; ++i) obs.row(i) = from.trajectories().row(i % from.count()).leftCols(kDof);
    normalizer.normalize<double>(obs);
    return dse::Batch<Scalar>(obs.cast<Scalar>());
  };
  const auto objectiveFor = [&](std::vector<dse::AnyScoreModel<Scalar>> members, const dse::TrajectoryDataset& target,
                                const dse::FkFeatures& target_features, std::uint64_t seed) {
    dse::ComposedSamplingSetup<Scalar> setup;
    setup.members = std::move(members);
    setup.plan = plan;
    setup.normalizer = normalizer;
    setup.horizon = kHorizon;
    setup.observations = observations(target, kRollouts);
    setup.seed = seed;
    return Objective(std::move(setup), chain, dse::MmdFkObjective<Kernel>(kernel, target_features.positions));
  };

  std::vector<Method> methods(3);
  methods[0].name = "Vanilla composition";
  methods[0].members = priors;
  methods[1].name = "Fine-tuned policy";
  methods[1].members = {few_shot};
  methods[1].weights = Eigen::VectorXd::Ones(1);
  methods[2].name = "Diffusion Score Equilibrium";
  methods[2].members = priors;
  methods[2].members.push_back(few_shot);

  // 4. Weight searches against the demos (paper Algorithm 1, 4 starts).
  for (Method* m : {&methods[0], &methods[2]}) {
    Objective search = objectiveFor(m->members, demos, demo_features, args.seed + 20);
    dse::WeightSearchOptions options;
    options.seed = args.seed;
    options.max_iterations = 20;
    const auto found = dse::searchWeights(search, options);
    m->weights = found.weights;
    std::cout << m->name << ": weights " << found.weights.transpose() << ", MMD-FK to the demos " << found.cost
              << " (" << found.evaluations << " evaluations, " << found.seconds << " s)\n";
  }

  // 5. Evaluation: fresh rollouts from the reference's initial states against the reference, and
  // from the demos' initial states against the demos (MSE).
  for (Method& m : methods) {
    Objective eval = objectiveFor(m.members, reference, reference_features, args.seed + 30);
    m.mmd = eval.value(m.weights);
    m.rollouts = eval.lastSamples();
    Objective replay = objectiveFor(m.members, demos, demo_features, args.seed + 31);
    replay.value(m.weights);
    double se = 0;
    for (dse::Index i = 0; i < demos.count(); ++i)
      se += (replay.lastSamples().row(i) - demos.trajectories().row(i)).squaredNorm();
    m.mse = se / static_cast<double>(demos.count() * kHorizon * kDof);
  }

  // 6. Report.
  std::string md = "| Trajectories | demos | Vanilla Composition | Fine-tuned Policy | Diffusion Score Equilibrium |\n"
                   "|---|---|---|---|---|\n";
  md += dse::detail::message("| SpiralX | ", args.demos, " | ", methods[0].mmd, " / ", methods[0].mse, " | ",
                             methods[1].mmd, " / ", methods[1].mse, " | ", methods[2].mmd, " / ", methods[2].mse, " |\n");
  md += dse::detail::message("\nMMD-FK (50 rollouts vs ", kReference, " held-out) / MSE to the demos [rad^2]; gamma = ",
                             gamma, "; seed ", args.seed, "; ", seconds(start), " s\n");
  std::string csv = "method,demos,mmd_fk,mse,weights\n";
  for (const Method& m : methods) {
    std::string w;
    for (dse::Index i = 0; i < m.weights.size(); ++i) w += (i ? " " : "") + std::to_string(m.weights[i]);
    csv += dse::detail::message(m.name, ",", args.demos, ",", m.mmd, ",", m.mse, ",", w, "\n");
  }
  dse::writeFileAtomically(args.out / "results.md", md);
  dse::writeFileAtomically(args.out / "results.csv", csv);
  std::cout << "\n" << md;

  // End-effector paths: demos and each method's first rollouts, as x-y-z columns per path.
  std::string paths = "# set path x y z (blank lines between paths)\n";
  auto data = chain.makeData();
  const auto addPaths = [&](const char* set, const dse::Batch<double>& trajectories, dse::Index count) {
    for (dse::Index i = 0; i < std::min(count, trajectories.rows()); ++i) {
      for (dse::Index k = 0; k < kHorizon; ++k) {
        const Eigen::VectorXd q = trajectories.row(i).segment(k * kDof, kDof).transpose();
        const Eigen::Vector3d p = chain.tipPose(data, q).translation();
        paths += dse::detail::message(set, " ", i, " ", p.x(), " ", p.y(), " ", p.z(), "\n");
      }
      paths += "\n";
    }
    paths += "\n";
  };
  addPaths("demos", demos.trajectories(), 5);
  for (const Method& m : methods) addPaths(m.name.substr(0, m.name.find(' ')).c_str(), m.rollouts, 5);
  dse::writeFileAtomically(args.out / "paths.dat", paths);
  // Side views (x-z) of the end-effector paths: the spiral's progress along X and its turns.
  const std::string data_file = (args.out / "paths.dat").string();
  std::string script = dse::detail::message("set terminal pngcairo size 1600,420\nset output '",
                                            (args.out / "paths.png").string(),
                                            "'\nset multiplot layout 1,4\nset xlabel 'x [m]'\nset ylabel 'z [m]'\n");
  const char* titles[] = {"SpiralX demos", "Vanilla composition", "Fine-tuned policy", "DSE"};
  for (int panel = 0; panel < 4; ++panel)
    script += dse::detail::message("set title '", titles[panel], "'\nplot '", data_file, "' index ", panel,
                                   " u 3:5 w l lw 1.5 notitle\n");
  script += "unset multiplot\n";
  dse::writeFileAtomically(args.out / "paths.gp", script);
  if (std::system(("gnuplot '" + (args.out / "paths.gp").string() + "' 2>/dev/null").c_str()) == 0)
    std::cout << "wrote " << (args.out / "paths.png").string() << "\n";
  else
    std::cout << "gnuplot not found: wrote the paths to " << (args.out / "paths.dat").string() << " only\n";
  std::cout << "done in " << seconds(start) << " s\n";
  return 0;
} catch (const dse::Error& e) {
  std::cerr << "few_shot: " << e.what() << "\n";
  return 1;
}
