// The paper's Table I (§IV-C): two multimodal priors composed with weights 1/2, 1/2 land on their
// shared mode (Line+X/+Y ∘ Line+X/-Y on +X), and a line composed with a circle (LineX ∘ CircleX) is
// neither. Each composition's 50 rollouts, from the starts of 50 fresh trajectories, are scored by
// MMD^2_u-FK against 50 held-out trajectories of each set; gamma is the median heuristic on the
// pooled held-out sets. Priors come from the model cache the few-shot runs share. Writes
// composition.md to --out.
#include <CLI/CLI.hpp>
#include <cmath>
#include <iomanip>
#include <sstream>

#include <filesystem>
#include <iostream>
#include <map>
#include <string>
#include <vector>

#include "common/corrector_cli.hpp"
#include "common/sampling_cli.hpp"
#include "dse/dse.hpp"

namespace {
// x with `digits` decimals (formatMessage prints a double's shortest exact form).
std::string fixed(double x, int digits) {
  std::ostringstream s;
  s << std::fixed << std::setprecision(digits) << (std::abs(x) < 0.5 * std::pow(10.0, -digits) ? 0.0 : x);
  return s.str();
}
}  // namespace

int main(int argc, char** argv) try {
  CLI::App app{"The paper's Table I: compositions of two FR3 priors, scored against each set"};
  std::filesystem::path out = "out/few_shot", cache = "out/cache";
  int prior_steps = 6000;
  dse::Index family = 400;
  app.add_option("--out", out, "output directory")->capture_default_str();
  dse_tools::addCacheOption(app, cache);
  app.add_option("--prior-steps", prior_steps, "training steps per prior")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--standardization-family", family, "as few_shot's")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  dse::FewShotOptions options;
  const dse_tools::CorrectorCli corrector_cli(app, options.corrector);
  CLI11_PARSE(app, argc, argv);
  corrector_cli.apply();
  std::filesystem::create_directories(out);
  const dse::SerialChain<double> chain = dse::fr3Chain<double>();
  dse::PriorLibraryOptions o;
  o.training.steps = prior_steps;
  o.cache_directory = cache;
  o.standardization_family = family;
  o.log = &std::cout;
  dse::PriorLibrary library(chain, dse::fr3ReadyPose(), o);
  const dse::FewShotExperiment experiment(chain, library.normalizer(), library.schedule(), options);

  // Held-out sets of each prior (the quality gate's), and one fresh set whose starts condition
  // every rollout: all the sets start from the same distribution of poses.
  const auto heldOut = [&](const std::string& name, bool fresh) {
    const auto& names = dse::PriorLibrary::names();
    const auto i = static_cast<std::uint64_t>(std::find(names.begin(), names.end(), name) - names.begin());
    dse::DemonstrationOptions demo = library.options().demonstrations;
    demo.seed = fresh ? dse::FewShotSeedPlan::priorFresh(i) : dse::FewShotSeedPlan::priorReference(i);
    return dse::generateDemonstrations(chain, dse::fr3ReadyPose(), dse::mixtureByName(name), 50, demo);
  };
  dse::DemonstrationOptions spiral_options = library.options().demonstrations;
  spiral_options.seed = dse::FewShotSeedPlan::reference(0);  // SpiralX is skill 0 of few_shot
  std::map<std::string, dse::TrajectoryDataset> target;
  for (const char* name : {"Line+X/+Y", "Line+X/-Y", "LineX", "CircleX"}) target.emplace(name, heldOut(name, false));
  target.emplace("SpiralX", dse::generateDemonstrations(chain, dse::fr3ReadyPose(), dse::mixtureByName("SpiralX"), 50,
                                                        spiral_options));
  const dse::TrajectoryDataset starts = heldOut("LineX", true);
  dse::Batch<double> pooled(0, starts.trajectories().cols());
  for (const auto& [name, set] : target) {
    pooled.conservativeResize(pooled.rows() + set.count(), Eigen::NoChange);
    pooled.bottomRows(set.count()) = set.trajectories();
  }
  const double gamma = experiment.medianGamma(dse::TrajectoryDataset(pooled, starts.horizon()));
  const auto mmd = [&](std::vector<dse::AnyScoreModel<float>> members, const std::string& against) {
    const Eigen::VectorXd w =
        Eigen::VectorXd::Constant(static_cast<dse::Index>(members.size()), 1.0 / static_cast<double>(members.size()));
    const double value = experiment.composedMmd(members, w, target.at(against), gamma, 50,
                                                dse::fewShotTapeSeed(1, dse::FewShotTape::kScore), nullptr, &starts);
    return fixed(value, 3);
  };
  const auto A = library.policy("Line+X/+Y"), B = library.policy("Line+X/-Y");
  const auto L = library.policy("LineX"), C = library.policy("CircleX");
  const std::string md = dse::formatMessage(
      "| composed (w = 1/2, 1/2) | vs +X/+Y data | vs +X/-Y data | vs LineX (+X) data | vs CircleX data | vs SpiralX "
      "|\n|---|---|---|---|---|---|\n| Line+X/+Y ∘ Line+X/-Y | ",
      mmd({A, B}, "Line+X/+Y"), " | ", mmd({A, B}, "Line+X/-Y"), " | ", mmd({A, B}, "LineX"), " | | |\n",
      "| LineX ∘ CircleX (spiral) | | | ", mmd({L, C}, "LineX"), " | ", mmd({L, C}, "CircleX"), " | ",
      mmd({L, C}, "SpiralX"), " |\n", "| self-comparison | ", mmd({A}, "Line+X/+Y"), " | ", mmd({B}, "Line+X/-Y"),
      " | ", mmd({L}, "LineX"), " | ", mmd({C}, "CircleX"), " | |\n",
      "\nMMD^2_u-FK of 50 rollouts, from the starts of 50 fresh trajectories, against 50 held-out trajectories of "
      "each set (self-comparison: a prior against its own held-out set); gamma = ",
      fixed(gamma, 1),
      " 1/m^2, the median heuristic on the pooled held-out sets; corrector: ", corrector_cli.describe(), "\n");
  dse::writeFileAtomically(out / "composition.md", md);
  std::cout << "\n" << md;
  return 0;
} catch (const dse::Error& e) {
  std::cerr << "composition_table: " << e.what() << "\n";
  return 1;
}
