// dse-replan: a composed policy replanning in real time, the way a deployed policy runs. At every
// control tick it samples ONE trajectory (batch 1) conditioned on the current joint configuration
// q, executes the plan's first K waypoints (q becomes waypoint K) and replans; it reports the
// latency distribution of the replanning calls and how smooth the executed path is.
//
//   dse-replan --policy out/dse-fewshot/dse.composed [--start starts.npy] [--ticks 50] [--execute 4]
//              [--inference-steps 10] [--clip 4] [--seed 1] [--threads 1] [--network fused]
//              [--out path.npy] [--plans plans.npy]
//
// --network chooses how the composition is evaluated: `members`, one MLP after another as the
// weight search sampled it (a plan then has the search's bits); `fused` (the default), the members
// as one network (dse/models/fused_mlp_composition.hpp: the same function to float rounding,
// fewer bytes per call); `half`, fused with the weights stored in half precision (half the bytes
// again, the weights rounded to 11 significant bits: a different, nearby policy).
//
// The policy is a composed-policy manifest (dse-fewshot's dse.composed or vanilla.composed; see
// dse/persistence/composed_policy_file.hpp). The start is the first waypoint of the first trajectory
// of --start (.npy/.npz/.csv, radians), else the FR3 ready pose. A replan is sampled as the
// pipeline samples (dse/pipeline/few_shot_experiment.hpp): the observation q normalised in double
// and rounded to float, DDIM with trailing spacing (0 steps: DDPM), x0 clipped to +-clip, the
// model-space sample decoded by the basis and denormalised in double.
//
// Real-time discipline: the Sampler, its workspaces, the noise tape and every buffer are made
// before the loop and warmed up by one untimed call, so a tick allocates nothing. New noise per
// tick comes from NoiseTape::redraw, which refills the one tape's buffers in place: tick t draws
// the tape of seed dse::Rng(seed, t)() (constructing a NoiseTape per tick would allocate, and a
// tape per tick made up front would cost memory in the number of ticks, which a controller that
// runs until stopped does not know; the redraw is a few dozen normals, inside the timed call).
// On glibc the program counts the heap allocations made inside the loop and prints the count.
//
// Outputs: --out, the executed path, shape (1, ticks * K + 1, dof): the start, then waypoints
// 1..K of every tick's plan; --plans, every tick's whole plan, shape (ticks, horizon, dof).
// Latency is the wall time (steady_clock) of one replan: drawing the tick's noise, normalising q,
// sampling, decoding and denormalising; percentiles are nearest-rank.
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
#include <string>
#include <type_traits>
#include <vector>

#include "dse/dse.hpp"
#include "dse/persistence/composed_policy_file.hpp"
// Counts the program's heap allocations (glibc, no sanitizer); this is its only translation unit.
#include "dse/testing/heap_allocation_counter.hpp"

namespace {

using Model = dse::MlpDenoiser<float>;
using Clock = std::chrono::steady_clock;

// The start configuration: the first waypoint of the first trajectory of `path`, or the FR3 ready
// pose when `path` is empty. InvalidArgument naming the file for the wrong number of joints or a
// start outside the chain's joint limits.
Eigen::VectorXd startConfiguration(const std::filesystem::path& path, const std::filesystem::path& policy_path,
                                   const dse::SerialChain<double>& chain) {
  const dse::Index dof = chain.dof();
  Eigen::VectorXd q;
  std::string source;
  if (path.empty()) {
    if (dof != dse::kFr3Dof)
      throw dse::InvalidArgument(dse::formatMessage("the default start is the FR3 ready pose (", dse::kFr3Dof,
                                                    " joints), the policy ", policy_path.string(), " is for ", dof,
                                                    ": give --start"));
    q = dse::fr3ReadyPose();
    source = "the FR3 ready pose";
  } else {
    const dse::TrajectoryDataset starts = dse::loadTrajectoryDataset(path);
    if (starts.dof() != dof)
      throw dse::InvalidArgument(dse::formatMessage(path.string(), ": waypoints of ", starts.dof(),
                                                    " joints, the policy ", policy_path.string(), " is for ", dof));
    q = starts.trajectories().row(0).head(dof).transpose();
    source = path.string();
  }
  for (dse::Index j = 0; j < dof; ++j)
    if (!(q[j] >= chain.lowerLimits()[j] && q[j] <= chain.upperLimits()[j]))
      throw dse::InvalidArgument(
          dse::formatMessage(source, ": the start's joint ", j, " (", chain.jointNames()[static_cast<std::size_t>(j)],
                             ") = ", q[j], " is outside [", chain.lowerLimits()[j], ", ", chain.upperLimits()[j], "]"));
  return q;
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
  std::filesystem::path policy_path, start_path, out_path, plans_path, urdf = dse::fr3UrdfPath();
  std::string base_link, tip_link;
  int ticks = 50, execute = 4, threads = 1;
  std::string network = "fused";
  dse::FewShotOptions options;  // inference_steps 10, clip 4, seed 1: the pipeline's plan
  app.add_option("--policy", policy_path, "composed-policy manifest (e.g. dse-fewshot's dse.composed)")
      ->required()
      ->check(CLI::ExistingFile);
  app.add_option("--start", start_path,
                 "trajectory file (.npy/.npz/.csv) whose first waypoint is the start (default: the FR3 ready pose)")
      ->check(CLI::ExistingFile);
  app.add_option("--urdf", urdf, "robot description, for the joint limits (default: the bundled FR3)")
      ->check(CLI::ExistingFile);
  app.add_option("--base-link", base_link, "first link of the chain (default: the URDF's root)");
  app.add_option("--tip-link", tip_link, "last link of the chain (default: the single leaf)");
  app.add_option("--ticks", ticks, "control ticks, one replan each")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--execute", execute, "waypoints of each plan executed before replanning (1 .. horizon - 1)")
      ->capture_default_str();
  app.add_option("--inference-steps", options.inference_steps, "DDIM steps (0: DDPM over every training step)")
      ->capture_default_str();
  app.add_option("--clip", options.clip,
                 "x0 clipping bound in the model's units, standardised basis coefficients (0: off)")
      ->capture_default_str();
  app.add_option("--seed", options.seed, "seed of the noise (tick t draws from (seed, t))")->capture_default_str();
  app.add_option("--threads", threads, "threads of the sampler's pool (a batch of 1 is one row chunk: 1 is fastest)")
      ->capture_default_str()
      ->check(CLI::Range(1, 256));
  app.add_option("--network", network,
                 "members: one MLP after another, as the weight search; fused: one network; half: fused, weights in "
                 "half precision")
      ->capture_default_str()
      ->check(CLI::IsMember({"members", "fused", "half"}));
  app.add_option("--out", out_path, "write the executed path, (1, ticks * execute + 1, dof)");
  app.add_option("--plans", plans_path, "write every tick's plan, (ticks, horizon, dof)");
  CLI11_PARSE(app, argc, argv);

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
  for (const auto* file : {&out_path, &plans_path})  // fail now, not after the loop
    if (!file->empty() && file->extension() != ".npy" && file->extension() != ".npz" && file->extension() != ".csv")
      throw dse::InvalidArgument(
          dse::formatMessage(file->string(), ": unknown dataset extension (expected .npy, .npz or .csv)"));
  Eigen::VectorXd q = startConfiguration(start_path, policy_path, chain);
  const dse::Normalizer& normalizer = first.normalizer();
  const dse::TemporalBasis& basis = first.basis();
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
    dse::Batch<double> obs(1, dof);
    dse::Batch<float> obs_f(1, obs_dim);
    dse::Batch<float> sample(1, action_dim);
    dse::Batch<double> coefficients(1, action_dim), joints(1, horizon * dof);
    const dse::Index executed_waypoints = static_cast<dse::Index>(ticks) * execute + 1;
    dse::Batch<double> executed(1, executed_waypoints * dof);
    dse::Batch<double> plans(ticks, horizon * dof);
    std::vector<double> latency_ms(static_cast<std::size_t>(ticks)), start_gap(static_cast<std::size_t>(ticks));
    executed.row(0).head(dof) = q.transpose();

    // One replan from q into `joints`: noise of the tick, observation, sample, decode.
    const auto replan = [&](std::uint64_t tick_seed) {
      tape.redraw(tick_seed, pool);
      if (obs_dim > 0) {
        obs.row(0) = q.transpose();
        normalizer.normalize<double>(obs);
        obs_f = obs.cast<float>();
      }
      sampler.sample(composition, tape, obs_f, sample);
      coefficients = sample.cast<double>();
      basis.decode<double>(coefficients, joints);
      normalizer.denormalize<double>(joints);
    };
    const auto tickSeed = [&](int tick) { return dse::Rng(options.seed, static_cast<std::uint64_t>(tick))(); };

    // Warm-up, untimed: the Sampler sizes its chunk buffers and the members' workspaces on the
    // first call. Its plan is discarded.
    const Clock::time_point warm_start = Clock::now();
    replan(tickSeed(0));
    const double warm_ms = std::chrono::duration<double, std::milli>(Clock::now() - warm_start).count();

    std::cout << "policy: " << policy_path.string() << " (" << composed.members.size() << " members:";
    for (std::size_t i = 0; i < composed.names.size(); ++i)
      std::cout << " " << composed.names[i] << " " << fixed(composed.weights[static_cast<dse::Index>(i)], 3);
    std::cout << "); horizon " << horizon << ", " << dof << " joints; "
              << (options.inference_steps == 0 ? "DDPM " + std::to_string(plan.numSteps())
                                               : "DDIM " + std::to_string(options.inference_steps))
              << " steps, clip " << options.clip << "; " << threads << " thread" << (threads == 1 ? "" : "s")
              << "; network " << network << "\n";
    std::cout << "start: " << (start_path.empty() ? "the FR3 ready pose" : start_path.string()) << "; " << ticks
              << " ticks executing " << execute << " waypoints each\n";

    // ---- The control loop: no allocation from here to its end ---------------------------------------
    const long allocations_before = dse::testing::heapAllocations();
    for (int tick = 0; tick < ticks; ++tick) {
      const std::uint64_t seed = tickSeed(tick);
      const Clock::time_point t0 = Clock::now();
      replan(seed);
      const Clock::time_point t1 = Clock::now();
      latency_ms[static_cast<std::size_t>(tick)] = std::chrono::duration<double, std::milli>(t1 - t0).count();
      plans.row(tick) = joints.row(0);
      start_gap[static_cast<std::size_t>(tick)] = (joints.row(0).head(dof) - q.transpose()).cwiseAbs().maxCoeff();
      // Execute: waypoints 1..K go to the robot, which ends the tick at waypoint K.
      const dse::Index at = (static_cast<dse::Index>(tick) * execute + 1) * dof;
      executed.row(0).segment(at, execute * dof) = joints.row(0).segment(dof, execute * dof);
      q = joints.row(0).segment(execute * dof, dof).transpose();
    }
    const long loop_allocations = dse::testing::heapAllocations() - allocations_before;

    // ---- Report -------------------------------------------------------------------------------------
    const std::vector<double> latency = sorted(latency_ms), gap = sorted(start_gap);
    std::cout << "replan latency (batch 1, sample + decode) over " << ticks << " ticks: p50 "
              << fixed(percentile(latency, 50), 3) << " ms, p90 " << fixed(percentile(latency, 90), 3) << " ms, p99 "
              << fixed(percentile(latency, 99), 3) << " ms, max " << fixed(latency.back(), 3)
              << " ms (the untimed warm-up call: " << fixed(warm_ms, 3) << " ms)\n";
    if (dse::testing::kCountsHeapAllocations)
      std::cout << "heap allocations in the loop: " << loop_allocations << "\n";
    else
      std::cout << "heap allocations in the loop: not counted (a sanitizer build, or not glibc)\n";
    // Joint steps [rad, the largest over the joints] between consecutive executed waypoints: within a
    // plan, and across a replan (the robot's q to the new plan's waypoint 1).
    double within = 0.0, across = 0.0, limit_excess = 0.0;
    for (dse::Index i = 0; i + 1 < executed_waypoints; ++i) {
      const double step =
          (executed.row(0).segment((i + 1) * dof, dof) - executed.row(0).segment(i * dof, dof)).cwiseAbs().maxCoeff();
      double& largest = i % execute == 0 ? across : within;
      largest = std::max(largest, step);
    }
    for (dse::Index i = 0; i < executed_waypoints; ++i)
      for (dse::Index j = 0; j < dof; ++j) {
        const double x = executed(0, i * dof + j);
        limit_excess = std::max({limit_excess, chain.lowerLimits()[j] - x, x - chain.upperLimits()[j]});
      }
    std::cout << "executed path: " << executed_waypoints << " waypoints, "
              << (limit_excess > 0.0 ? "outside the joint limits by up to " + fixed(limit_excess, 4) + " rad"
                                     : std::string("within the joint limits"))
              << "; largest joint step " << fixed(std::max(within, across), 4) << " rad (within a plan "
              << fixed(within, 4) << ", across a replan " << fixed(across, 4) << ")\n";
    std::cout << "plan waypoint 0 vs q (the plan is conditioned on q), largest joint difference: median "
              << fixed(percentile(gap, 50), 4) << " rad, max " << fixed(gap.back(), 4) << " rad\n";
    if (!out_path.empty()) {
      dse::saveTrajectoryDataset(
          dse::TrajectoryDataset(executed, executed_waypoints, {.skill = "replan", .joint_names = chain.jointNames()}),
          out_path);
      std::cout << "wrote " << out_path.string() << " (the executed path)\n";
    }
    if (!plans_path.empty()) {
      dse::saveTrajectoryDataset(
          dse::TrajectoryDataset(plans, horizon, {.skill = "replan plans", .joint_names = chain.jointNames()}),
          plans_path);
      std::cout << "wrote " << plans_path.string() << " (" << ticks << " plans)\n";
    }
    return 0;
  };
  if (network == "members") return replanningLoop(members);
  if (network == "fused") return replanningLoop(composed.fusedComposition());
  return replanningLoop(composed.fusedComposition<Eigen::half>());
} catch (const dse::Error& e) {
  std::cerr << "dse-replan: " << e.what() << "\n";
  return 1;
}
