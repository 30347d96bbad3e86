#pragma once
// The corrector's command-line options, shared by the programs that sample compositions:
//   --corrector none|langevin|hmc  --corrector-steps N (default 2)  --corrector-step-size c  --leapfrog L
// The constructor declares them on the app; apply() (after parsing) sets the options or throws
// InvalidArgument when step options come without a corrector.

#include <CLI/CLI.hpp>
#include <sstream>
#include <string>

#include "dse/diffusion/corrector.hpp"
#include "dse/error.hpp"

namespace dse_tools {

class CorrectorCli {
 public:
  CorrectorCli(CLI::App& app, dse::CorrectorOptions& options) : app_(&app), options_(&options) {
    app.add_option("--corrector", kind_, "MCMC corrector of the scored rollouts: none, langevin or hmc")
        ->capture_default_str()
        ->check(CLI::IsMember({"none", "langevin", "hmc"}));
    app.add_option("--corrector-steps", options.steps, "corrector steps before each denoising step (default 2)")
        ->check(CLI::PositiveNumber);
    app.add_option("--corrector-step-size", options.step_size, "c: the step is c (1 - abar_t)")
        ->capture_default_str()
        ->check(CLI::PositiveNumber);
    app.add_option("--leapfrog", options.leapfrog, "leapfrog steps per HMC corrector step")
        ->capture_default_str()
        ->check(CLI::PositiveNumber);
  }

  void apply() const {
    options_->kind = dse::correctorByName(kind_);
    const auto given =
        app_->count("--corrector-steps") + app_->count("--corrector-step-size") + app_->count("--leapfrog");
    if (kind_ == "none" && given > 0) throw dse::InvalidArgument("corrector options without --corrector");
    if (kind_ != "none" && app_->count("--corrector-steps") == 0) options_->steps = 2;
  }

  // "none", or e.g. "hmc (2 steps of c = 0.05, 3 leapfrog, before each denoising step)".
  [[nodiscard]] std::string describe() const {
    if (!options_->enabled()) return "none";
    std::ostringstream c;  // 6 significant digits, not the shortest exact form
    c << options_->step_size;
    return dse::formatMessage(
        kind_, " (", options_->steps, " steps of c = ", c.str(),
        kind_ == "hmc" ? dse::formatMessage(", ", options_->leapfrog, " leapfrog") : std::string(),
        ", before each denoising step)");
  }

 private:
  CLI::App* app_;
  dse::CorrectorOptions* options_;
  std::string kind_ = "none";
};

}  // namespace dse_tools
