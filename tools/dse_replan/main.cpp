// dse-replan: a composed policy replanning in real time, the way a deployed policy runs. At every
// control tick it samples ONE trajectory (batch 1) that starts on the waypoints already committed,
// executes the plan's next K waypoints (q becomes the last of them) and replans; it reports the
// latency distribution of the replanning calls and how smooth the executed path is.
//
//   dse-replan --policy out/dse-fewshot/dse.composed [--start starts.npy] [--episodes 1] [--ticks 7]
//              [--execute 4] [--commit 28] [--commit-source path] [--commit-tolerance 0.03]
//              [--demos demos.npy] [--inference-steps 10] [--clip 4] [--seed 1] [--threads 1]
//              [--network fused] [--out path.npy] [--plans plans.npy]
//
// Committed waypoints. The policy learned trajectories from their starts, conditioned on the start
// (the observation); the robot in mid-motion is not at a start. With --commit-source path (the
// default) a plan starts where the executed path began (the episode's start, or --commit
// waypoints back once the path is longer) and is conditioned there, and its first waypoints are
// the path executed since, up to q: the policy continues the movement it is in. With plan, a plan
// starts at q, conditioned on q, on the previous plan's waypoints from q on. The waypoints are
// imposed during sampling by moving each step's denoised estimate onto them
// (dse/data/prefix_equations.hpp, dse/diffusion/linear_constraint.hpp): exact at q (and, from the
// path, at the plan's start), the others within --commit-tolerance (normalised joint units), for
// matched exactly, three or more neighbouring waypoints of the 12-coefficient basis ask for large,
// rough coefficient changes that grow from plan to plan. --commit 0 conditions every plan on q
// alone, as the policy was trained, and joins nothing. docs/replanning.md measures the three.
//
// --network chooses how the composition is evaluated: `members`, one MLP after another as the
// weight search sampled it (a plan then has the search's bits); `fused` (the default), the members
// as one network (dse/models/fused_mlp_composition.hpp: the same function to float rounding,
// fewer bytes per call); `half`, fused with the weights stored in half precision (half the bytes
// again, the weights rounded to 11 significant bits: a different, nearby policy); `bf16`, fused with
// its products in bfloat16 (weights and activations rounded to 8 significant bits, the sums in
// float: about twice as fast where the CPU has AVX512_BF16; a nearby policy again).
//
// The policy is a composed-policy manifest (dse-fewshot's dse.composed or vanilla.composed; see
// dse/persistence/composed_policy_file.hpp). Episode e starts at the first waypoint of trajectory e
// of --start (.npy/.npz/.csv, radians; e modulo their count), else (one episode) at the FR3 ready
// pose. A replan is
// sampled as the pipeline samples (dse/pipeline/few_shot_sampling.hpp): the observation q normalised in double
// and rounded to float, DDIM with trailing spacing (0 steps: DDPM), x0 clipped to +-clip, the
// model-space sample decoded by the basis and denormalised in double.
//
// Real-time discipline: the Sampler, its workspaces, the noise tape and every buffer are made
// before the loop and warmed up by one untimed call, so a tick allocates nothing. New noise per
// tick comes from NoiseTape::redraw, which refills the one tape's buffers in place: tick t draws
// the tape of seed dse::Rng(seed, t)() (constructing a NoiseTape per tick would allocate, and a
// tape per tick made up front would cost memory in the number of ticks, which a controller that
// runs until stopped does not know; the redraw is a few dozen normals, inside the timed call).
// Ticks are numbered across episodes: tick t of episode e is tick e * ticks + t.
// On glibc the program counts the heap allocations made inside the loop and prints the count.
//
// Outputs: --out, the executed paths, shape (episodes, ticks * K + 1, dof): each the start, then
// the K waypoints after q of every tick's plan; --plans, every tick's whole plan, (episodes *
// ticks, horizon, dof), from where it starts. Latency is the wall time (steady_clock) of one replan: drawing the tick's
// noise, setting the committed waypoints, normalising q, sampling, decoding and denormalising; percentiles are
// nearest-rank. Smoothness: the largest joint step between executed waypoints, within a plan and across a replan, and
// the roughness (mean squared second difference, as the policy gate measures it), over the whole paths and centred on
// the hand-overs (waypoints tK and tK + 1, t >= 1); with --demos, beside the demos' own largest step, roughness and
// speed, and, when the demos are the trajectories from the episodes' starts (--start and --demos one file), how far the
// flange strays from them, beside the first plan alone.
#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <optional>
#include <string>
#include <type_traits>
#include <vector>

#include "dse/dse.hpp"
#include "dse/persistence/composed_policy_file.hpp"
// Counts the program's heap allocations (glibc, no sanitizer); this is its only translation unit.
#include "common/sampling_cli.hpp"
#include "dse/testing/heap_allocation_counter.hpp"

namespace {

using Model = dse::MlpDenoiser<float>;
using Clock = std::chrono::steady_clock;

// The episodes' start configurations, one per row: the first waypoints of the trajectories of
// `path` in turn (cycling when there are more episodes), or the FR3 ready pose when `path` is
// empty (one episode). InvalidArgument naming the file for the wrong number of joints or a start
// outside the chain's joint limits.
Eigen::MatrixXd startConfigurations(const std::filesystem::path& path, int episodes,
                                    const std::filesystem::path& policy_path, const dse::SerialChain<double>& chain) {
  const dse::Index dof = chain.dof();
  Eigen::MatrixXd q;
  std::string source;
  if (path.empty()) {
    if (dof != dse::kFr3Dof)
      throw dse::InvalidArgument(dse::formatMessage("the default start is the FR3 ready pose (", dse::kFr3Dof,
                                                    " joints), the policy ", policy_path.string(), " is for ", dof,
                                                    ": give --start"));
    if (episodes != 1)
      throw dse::InvalidArgument(dse::formatMessage("--episodes ", episodes, " needs --start with that many starts"));
    q = dse::fr3ReadyPose().transpose();
    source = "the FR3 ready pose";
  } else {
    const dse::TrajectoryDataset starts = dse::loadTrajectoryDataset(path);
    if (starts.dof() != dof)
      throw dse::InvalidArgument(dse::formatMessage(path.string(), ": waypoints of ", starts.dof(),
                                                    " joints, the policy ", policy_path.string(), " is for ", dof));
    q.resize(episodes, dof);  // episode e from trajectory e, cycling through the file
    for (int e = 0; e < episodes; ++e) q.row(e) = starts.trajectories().row(e % starts.count()).head(dof);
    source = path.string();
  }
  for (dse::Index e = 0; e < q.rows(); ++e)
    for (dse::Index j = 0; j < dof; ++j)
      if (!(q(e, j) >= chain.lowerLimits()[j] && q(e, j) <= chain.upperLimits()[j]))
        throw dse::InvalidArgument(dse::formatMessage(
            source, ": start ", e, "'s joint ", j, " (", chain.jointNames()[static_cast<std::size_t>(j)],
            ") = ", q(e, j), " is outside [", chain.lowerLimits()[j], ", ", chain.upperLimits()[j], "]"));
  return q;
}

// Over consecutive waypoints of every trajectory of `set`: the largest joint step, and the mean
// joint-space length of a step (how fast the set moves).
struct Steps {
  double largest = 0.0, mean = 0.0;
};
Steps stepsOf(const dse::TrajectoryDataset& set) {
  const dse::Index n = set.dof();
  Steps steps;
  for (dse::Index i = 0; i < set.count(); ++i)
    for (dse::Index k = 0; k + 1 < set.horizon(); ++k) {
      const auto step = set.trajectories().row(i).segment((k + 1) * n, n) - set.trajectories().row(i).segment(k * n, n);
      steps.largest = std::max(steps.largest, step.cwiseAbs().maxCoeff());
      steps.mean += step.norm();
    }
  steps.mean /= static_cast<double>(set.count() * (set.horizon() - 1));
  return steps;
}

// Nearest-rank percentile p (0 < p <= 100) of ascending values.
double percentile(const std::vector<double>& ascending, double p) {
  const auto n = static_cast<double>(ascending.size());
  const auto rank = static_cast<std::size_t>(std::max(1.0, std::ceil(p / 100.0 * n)));
  return ascending[std::min(rank, ascending.size()) - 1];
}

std::vector<double> sorted(std::vector<double> values) {
  std::sort(values.begin(), values.end());
  return values;
}

std::string fixed(double x, int digits) {
  char out[32];
  std::snprintf(out, sizeof out, "%.*f", digits, x);
  return out;
}

}  // namespace

int main(int argc, char** argv) try {
  CLI::App app{"dse-replan: real-time replanning with a composed policy, one trajectory per control tick"};
  std::filesystem::path policy_path, start_path, demos_path, out_path, plans_path, urdf = dse::fr3UrdfPath();
  std::string base_link, tip_link;
  int ticks = 0, execute = 4, threads = 1, episodes = 1, commit = -1;  // ticks, commit: by the horizon
  double commit_tolerance = 0.03;
  std::string commit_source = "path";
  std::string network = "fused";
  dse::FewShotOptions options;  // inference_steps 10, clip 4, seed 1: the pipeline's plan
  app.add_option("--policy", policy_path, "composed-policy manifest (e.g. dse-fewshot's dse.composed)")
      ->required()
      ->check(CLI::ExistingFile);
  app.add_option("--start", start_path,
                 "trajectory file (.npy/.npz/.csv); episode e starts at trajectory e's first waypoint (default: the "
                 "FR3 ready pose)")
      ->check(CLI::ExistingFile);
  app.add_option("--episodes", episodes, "episodes, episode e from start e of --start (cycling)")
      ->capture_default_str()
      ->check(CLI::Range(1, 100000));
  app.add_option("--demos", demos_path,
                 "trajectory file whose largest joint step and roughness the executed paths are compared with")
      ->check(CLI::ExistingFile);
  app.add_option("--urdf", urdf, "robot description, for the joint limits (default: the bundled FR3)")
      ->check(CLI::ExistingFile);
  app.add_option("--base-link", base_link, "first link of the chain (default: the URDF's root)");
  app.add_option("--tip-link", tip_link, "last link of the chain (default: the single leaf)");
  app.add_option("--ticks", ticks,
                 "control ticks per episode, one replan each (default: one horizon's worth, (horizon - 1) / execute)")
      ->check(CLI::PositiveNumber);
  app.add_option("--execute", execute, "waypoints of each plan executed before replanning (1 .. horizon - 1)")
      ->capture_default_str();
  app.add_option("--commit", commit,
                 "committed waypoints each plan starts on, from --commit-source (default: as many as a plan holds, "
                 "horizon - execute); 0: plans conditioned on q alone")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--commit-source", commit_source,
                 "plan: the previous plan's waypoints from q on; path: the executed path up to q, the plan starting "
                 "where the path has the most of them")
      ->capture_default_str()
      ->check(CLI::IsMember({"plan", "path"}));
  app.add_option("--commit-tolerance", commit_tolerance,
                 "how far, in normalised joint units, a plan may leave its committed waypoints to stay smooth; q, "
                 "where the robot is, and (from the path) the plan's start are exact; 0: all exact")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  dse_tools::addSamplingOptions(app, options);
  app.add_option("--seed", options.seed, "seed of the noise (tick t draws from (seed, t))")->capture_default_str();
  app.add_option("--threads", threads, "threads of the sampler's pool (a batch of 1 is one row chunk: 1 is fastest)")
      ->capture_default_str()
      ->check(CLI::Range(1, 256));
  app.add_option("--network", network,
                 "members: one MLP after another, as the weight search; fused: one network; half: fused, weights in "
                 "half precision; bf16: fused, products in bfloat16")
      ->capture_default_str()
      ->check(CLI::IsMember({"members", "fused", "half", "bf16"}));
  app.add_option("--out", out_path, "write the executed paths, (episodes, ticks * execute + 1, dof)");
  app.add_option("--plans", plans_path, "write every tick's plan, (episodes * ticks, horizon, dof)");
  CLI11_PARSE(app, argc, argv);
  bool from_path = commit_source == "path";

  // ---- Setup: everything the loop touches is made here -----------------------------------------
  const auto composed = dse::loadComposedPolicy<Model>(policy_path);
  const dse::PipelinePolicy& first = composed.members.front();
  const dse::Index horizon = first.horizon(), dof = first.dof();
  const dse::SerialChain<double> chain = dse::loadUrdfChain(urdf, {.base_link = base_link, .tip_link = tip_link});
  if (chain.dof() != dof)
    throw dse::InvalidArgument(dse::formatMessage(policy_path.string(), ": the policy is for ", dof, " joints, ",
                                                  urdf.string(), " has ", chain.dof()));
  if (execute < 1 || execute > horizon - 1)
    throw dse::InvalidArgument(dse::formatMessage("--execute ", execute, " is outside [1, ", horizon - 1,
                                                  "] (the plans have ", horizon,
                                                  " waypoints; waypoint 0 is where the robot is)"));
  const dse::TemporalBasis& basis = first.basis();
  if (commit < 0) commit = static_cast<int>(horizon) - execute;
  from_path = from_path && commit > 0;
  if (ticks == 0) ticks = std::max(1, static_cast<int>(horizon - 1) / execute);
  if (execute + commit > horizon)
    throw dse::InvalidArgument(dse::formatMessage(
        "--commit ", commit, " is outside [0, ", horizon - execute, "] (a plan of ", horizon,
        " waypoints holds at most ", horizon - execute, " committed ones before the ", execute, " to execute)"));
  for (const auto* file : {&out_path, &plans_path})  // fail now, not after the loop
    if (!file->empty() && file->extension() != ".npy" && file->extension() != ".npz" && file->extension() != ".csv")
      throw dse::InvalidArgument(
          dse::formatMessage(file->string(), ": unknown dataset extension (expected .npy, .npz or .csv)"));
  const Eigen::MatrixXd starts = startConfigurations(start_path, episodes, policy_path, chain);
  std::optional<dse::TrajectoryDataset> demos;
  if (!demos_path.empty()) {
    demos = dse::loadTrajectoryDataset(demos_path);
    if (demos->dof() != dof || demos->horizon() < 3)
      throw dse::InvalidArgument(dse::formatMessage(demos_path.string(), ": trajectories of ", demos->horizon(),
                                                    " waypoints of ", demos->dof(), " joints, the policy's have ", dof,
                                                    " joints (and >= 3 waypoints are needed)"));
  }
  const dse::Normalizer& normalizer = first.normalizer();
  const dse::DynamicComposition<float> members = composed.composition();
  const dse::Index action_dim = members.actionDim(), obs_dim = members.observationDim();
  if (obs_dim != 0 && obs_dim != dof)
    throw dse::InvalidArgument(dse::formatMessage(policy_path.string(), ": the members observe ", obs_dim,
                                                  " numbers, not the ", dof, " joint positions"));
  // The plan the weight search sampled with (validated there: inference steps in [0, T], clip >= 0).
  const dse::SamplingPlan plan = dse::FewShotExperiment(chain, normalizer, first.schedule(), options).plan();

  // The loop, for the composition as `network` evaluates it.
  const auto replanningLoop = [&](const auto& composition) {
    dse::ThreadPool pool(threads);
    dse::Sampler<std::remove_cvref_t<decltype(composition)>> sampler(plan, {.pool = &pool});
    dse::NoiseTape<float> tape(plan, 1, action_dim, options.seed, pool);
    // The committed waypoints as equations on the sample, one constraint for each count m = 1 ..
    // commit of them (waypoints 0 .. m - 1 of a plan): exact where the robot is and, committing the
    // path, at the plan's first waypoint (its observation); the others soft.
    std::vector<dse::PrefixEquations> prefixes;
    std::vector<dse::LinearConstraint<float>> constraints;
    for (int m = 1; m <= commit; ++m) {
      prefixes.emplace_back(basis, normalizer, m);
      const std::vector<dse::Index> exact = from_path ? std::vector<dse::Index>{0, m - 1} : std::vector<dse::Index>{0};
      constraints.emplace_back(prefixes.back().matrix(), 1, prefixes.back().softness(commit_tolerance, exact));
    }
    Eigen::VectorXd q(dof);
    dse::Batch<double> obs(1, dof);
    dse::Batch<float> obs_f(1, obs_dim);
    dse::Batch<float> sample(1, action_dim);
    dse::Batch<double> coefficients(1, action_dim), joints(1, horizon * dof);
    const dse::Index executed_waypoints = static_cast<dse::Index>(ticks) * execute + 1;
    dse::Batch<double> executed(episodes, executed_waypoints * dof);
    // Every plan when they are written, and each episode's first (the flange comparison's).
    dse::Batch<double> plans(plans_path.empty() ? 0 : static_cast<dse::Index>(episodes) * ticks, horizon * dof);
    dse::Batch<double> first_plans(episodes, horizon * dof);
    const auto total_ticks = static_cast<std::size_t>(episodes) * static_cast<std::size_t>(ticks);
    std::vector<double> latency_ms(total_ticks), start_gap(total_ticks);

    // One replan of tick `tick` of episode e into `joints`: the tick's noise, the committed
    // waypoints, the observation, the sample, decoded. Returns the plan's waypoint that is q: the
    // robot executes the plan's next `execute` waypoints after it.
    const auto replan = [&](std::uint64_t tick_seed, dse::Index e, int tick) -> dse::Index {
      tape.redraw(tick_seed, pool);
      const dse::Index now = static_cast<dse::Index>(tick) * execute;  // q is executed waypoint `now`
      // Committing the path, the plan starts at executed waypoint `anchor`: as far back as `commit`
      // waypoints allow, and late enough that its horizon holds the waypoints to execute.
      const dse::Index anchor =
          from_path ? std::max<dse::Index>({0, now - (commit - 1), now + execute - (horizon - 1)}) : now;
      const dse::Index m = from_path ? now - anchor + 1 : (tick == 0 ? 1 : commit);
      if (obs_dim > 0) {
        obs.row(0) = executed.row(e).segment(anchor * dof, dof);  // q itself unless committing the path
        normalizer.normalize<double>(obs);
        obs_f = obs.cast<float>();
      }
      if (commit == 0) {
        sampler.sample(composition, tape, obs_f, sample);
      } else {
        const auto i = static_cast<std::size_t>(m - 1);
        if (from_path)
          prefixes[i].targets<float>(executed.row(e).segment(anchor * dof, m * dof), constraints[i].targets());
        else if (tick == 0)
          prefixes[i].targets<float>(executed.row(e).head(dof), constraints[i].targets());
        else  // `joints` still holds the previous plan
          prefixes[i].targets<float>(joints.middleCols(execute * dof, m * dof), constraints[i].targets());
        sampler.sample(composition, tape, obs_f, constraints[i], sample);
      }
      coefficients = sample.cast<double>();
      basis.decode<double>(coefficients, joints);
      normalizer.denormalize<double>(joints);
      return now - anchor;
    };
    const auto tickSeed = [&](std::size_t tick) { return dse::Rng(options.seed, tick)(); };

    // Warm-up, untimed: the Sampler sizes its chunk buffers and the members' workspaces on the
    // first call, and its constraint scratch for the largest constraint. Its plans are discarded.
    const Clock::time_point warm_start = Clock::now();
    q = starts.row(0).transpose();
    executed.row(0).head(dof) = q.transpose();
    replan(tickSeed(0), 0, 0);
    if (commit > 0) sampler.sample(composition, tape, obs_f, constraints.back(), sample);
    const double warm_ms = std::chrono::duration<double, std::milli>(Clock::now() - warm_start).count();

    std::cout << "policy: " << policy_path.string() << " (" << composed.members.size() << " members:";
    for (std::size_t i = 0; i < composed.names.size(); ++i)
      std::cout << " " << composed.names[i] << " " << fixed(composed.weights[static_cast<dse::Index>(i)], 3);
    std::cout << "); horizon " << horizon << ", " << dof << " joints; "
              << (options.inference_steps == 0 ? "DDPM " + std::to_string(plan.numSteps())
                                               : "DDIM " + std::to_string(options.inference_steps))
              << " steps, clip " << options.clip << "; " << threads << " thread" << (threads == 1 ? "" : "s")
              << "; network " << network << "\n";
    std::cout << "start: " << (start_path.empty() ? "the FR3 ready pose" : start_path.string()) << "; " << episodes
              << " episode" << (episodes == 1 ? "" : "s") << " of " << ticks << " ticks executing " << execute
              << " waypoints each; "
              << (commit == 0 ? std::string("plans conditioned on q alone")
                              : "plans start on up to " + std::to_string(commit) + " committed waypoints of the " +
                                    (from_path ? "executed path" : "previous plan") + " (exact at q" +
                                    (from_path ? " and the plan's start" : "") + ", the others within " +
                                    dse::formatMessage(commit_tolerance) + ")")
              << "\n";

    // ---- The control loop: no allocation from here to its end ---------------------------------------
    const long allocations_before = dse::testing::heapAllocations();
    for (int e = 0; e < episodes; ++e) {
      q = starts.row(e).transpose();
      executed.row(e).head(dof) = q.transpose();
      for (int tick = 0; tick < ticks; ++tick) {
        const std::size_t global =
            static_cast<std::size_t>(e) * static_cast<std::size_t>(ticks) + static_cast<std::size_t>(tick);
        const std::uint64_t seed = tickSeed(global);
        const Clock::time_point t0 = Clock::now();
        const dse::Index at_q = replan(seed, e, tick);
        const Clock::time_point t1 = Clock::now();
        latency_ms[global] = std::chrono::duration<double, std::milli>(t1 - t0).count();
        if (plans.rows() > 0) plans.row(static_cast<dse::Index>(global)) = joints.row(0);
        if (tick == 0) first_plans.row(e) = joints.row(0);
        start_gap[global] = (joints.row(0).segment(at_q * dof, dof) - q.transpose()).cwiseAbs().maxCoeff();
        // Execute: the plan's next K waypoints go to the robot, which ends the tick at the last.
        const dse::Index at = (static_cast<dse::Index>(tick) * execute + 1) * dof;
        executed.row(e).segment(at, execute * dof) = joints.row(0).segment((at_q + 1) * dof, execute * dof);
        q = joints.row(0).segment((at_q + execute) * dof, dof).transpose();
      }
    }
    const long loop_allocations = dse::testing::heapAllocations() - allocations_before;

    // ---- Report -------------------------------------------------------------------------------------
    const std::vector<double> latency = sorted(latency_ms), gap = sorted(start_gap);
    double mean_ms = 0.0;
    for (const double ms : latency) mean_ms += ms / static_cast<double>(latency.size());
    std::cout << "replan latency (batch 1, sample + decode) over " << latency.size() << " ticks: p50 "
              << fixed(percentile(latency, 50), 3) << " ms, p90 " << fixed(percentile(latency, 90), 3) << " ms, p99 "
              << fixed(percentile(latency, 99), 3) << " ms, p99.9 " << fixed(percentile(latency, 99.9), 3)
              << " ms, max " << fixed(latency.back(), 3) << " ms; " << fixed(1e3 / mean_ms, 0)
              << " plans/s (the untimed warm-up: " << fixed(warm_ms, 3) << " ms)\n";
    if (dse::testing::kCountsHeapAllocations)
      std::cout << "heap allocations in the loop: " << loop_allocations << "\n";
    else
      std::cout << "heap allocations in the loop: not counted (a sanitizer build, or not glibc)\n";
    // Joint steps [rad, the largest over the joints] between consecutive executed waypoints: within a
    // plan, and across a replan (the robot's q to the new plan's waypoint 1). Squared second
    // differences, over the paths and centred on the hand-overs.
    double within = 0.0, across = 0.0, limit_excess = 0.0, rough_handover = 0.0, travelled = 0.0;
    dse::Index handover_terms = 0;
    for (dse::Index e = 0; e < episodes; ++e) {
      const auto waypoint = [&](dse::Index i) { return executed.row(e).segment(i * dof, dof); };
      for (dse::Index i = 0; i + 1 < executed_waypoints; ++i) {
        const double step = (waypoint(i + 1) - waypoint(i)).cwiseAbs().maxCoeff();
        double& largest = i % execute == 0 ? across : within;
        largest = std::max(largest, step);
        travelled += (waypoint(i + 1) - waypoint(i)).norm();
      }
      for (dse::Index i = execute; i + 1 < executed_waypoints; i += execute)
        for (const dse::Index c : {i, i + 1})
          if (c + 1 < executed_waypoints) {
            rough_handover += (waypoint(c + 1) - 2.0 * waypoint(c) + waypoint(c - 1)).squaredNorm();
            handover_terms += dof;
          }
      for (dse::Index i = 0; i < executed_waypoints; ++i)
        for (dse::Index j = 0; j < dof; ++j) {
          const double x = executed(e, i * dof + j);
          limit_excess = std::max({limit_excess, chain.lowerLimits()[j] - x, x - chain.upperLimits()[j]});
        }
    }
    const double roughness = dse::trajectoryRoughness(executed, dof);
    const double mean_step = travelled / static_cast<double>(episodes * (executed_waypoints - 1));
    rough_handover = handover_terms > 0 ? rough_handover / static_cast<double>(handover_terms) : 0.0;
    std::cout << "executed paths: " << episodes << " x " << executed_waypoints << " waypoints, "
              << (limit_excess > 0.0 ? "outside the joint limits by up to " + fixed(limit_excess, 4) + " rad"
                                     : std::string("within the joint limits"))
              << "; largest joint step " << fixed(std::max(within, across), 4) << " rad (within a plan "
              << fixed(within, 4) << ", across a replan " << fixed(across, 4) << ")\n";
    std::cout << "roughness (mean squared second difference, rad^2): " << dse::formatMessage(roughness)
              << ", at the hand-overs " << dse::formatMessage(rough_handover)
              << "; mean waypoint step (joint-space norm) " << fixed(mean_step, 4) << " rad\n";
    if (demos) {
      const double demo_roughness = dse::trajectoryRoughness(demos->trajectories(), dof);
      const auto [demo_step, demo_mean_step] = stepsOf(*demos);
      std::cout << "the demos (" << demos_path.string() << ", " << demos->count() << "): largest joint step "
                << fixed(demo_step, 4) << " rad, roughness " << dse::formatMessage(demo_roughness)
                << ", mean waypoint step " << fixed(demo_mean_step, 4) << " rad"
                << "; executed / demos: largest step across a replan " << fixed(across / demo_step, 2)
                << "x, roughness " << fixed(roughness / demo_roughness, 2) << "x, at the hand-overs "
                << fixed(rough_handover / demo_roughness, 2) << "x, mean waypoint step "
                << fixed(mean_step / demo_mean_step, 2) << "x\n";
      // Where the demos are the episodes' own starts' trajectories (--start and --demos one set),
      // how far the flange strays from them: the executed paths, and each episode's first plan
      // (one sample, no replanning) over as many waypoints.
      const dse::Index n_compare = executed_waypoints * dof;
      if (demos->count() >= episodes && demos->horizon() >= executed_waypoints &&
          (demos->trajectories().topLeftCorner(episodes, dof) - starts).cwiseAbs().maxCoeff() == 0.0) {
        const dse::Batch<double> own =
            dse::startRelativeTipPaths(chain, demos->trajectories().topLeftCorner(episodes, n_compare));
        const auto error = [&](dse::ConstBatchRef<double> trajectories) {
          const dse::Batch<double> paths = dse::startRelativeTipPaths(chain, trajectories);
          double total = 0.0;
          for (dse::Index e = 0; e < episodes; ++e)
            total += std::sqrt((paths.row(e) - own.row(e)).squaredNorm() / static_cast<double>(executed_waypoints));
          return 1e3 * total / static_cast<double>(episodes);
        };
        std::cout << "flange path from each start vs the demo from that start (RMS over " << executed_waypoints
                  << " waypoints, mean over episodes): executed " << fixed(error(executed), 1)
                  << " mm, the first plan alone " << fixed(error(first_plans.leftCols(n_compare)), 1) << " mm\n";
      }
    }
    std::cout << "the plan's waypoint at q vs q, largest joint difference: median " << fixed(percentile(gap, 50), 4)
              << " rad, max " << fixed(gap.back(), 4) << " rad\n";
    if (!out_path.empty()) {
      dse::saveTrajectoryDataset(
          dse::TrajectoryDataset(executed, executed_waypoints, {.skill = "replan", .joint_names = chain.jointNames()}),
          out_path);
      std::cout << "wrote " << out_path.string() << " (the executed paths)\n";
    }
    if (!plans_path.empty()) {
      dse::saveTrajectoryDataset(
          dse::TrajectoryDataset(plans, horizon, {.skill = "replan plans", .joint_names = chain.jointNames()}),
          plans_path);
      std::cout << "wrote " << plans_path.string() << " (" << plans.rows() << " plans)\n";
    }
    return 0;
  };
  if (network == "members") return replanningLoop(members);
  if (network == "fused") return replanningLoop(composed.fusedComposition());
  if (network == "bf16") return replanningLoop(composed.fusedComposition<Eigen::bfloat16>());
  return replanningLoop(composed.fusedComposition<Eigen::half>());
} catch (const dse::Error& e) {
  std::cerr << "dse-replan: " << e.what() << "\n";
  return 1;
}
