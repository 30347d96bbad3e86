#pragma once
// The options every program that samples or caches models declares the same way, declared once:
//   --inference-steps N   DDIM steps of FewShotOptions (0: DDPM over every training step)
//   --clip B              x0 clipping bound in the model's units (0: off)
//   --cache DIR           the model cache's directory ('' disables)

#include <CLI/CLI.hpp>
#include <filesystem>

#include "dse/pipeline/few_shot_experiment.hpp"

namespace dse_tools {

inline void addSamplingOptions(CLI::App& app, dse::FewShotOptions& options) {
  app.add_option("--inference-steps", options.inference_steps, "DDIM steps (0: DDPM over every training step)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--clip", options.clip,
                 "x0 clipping bound in the model's units, standardised basis coefficients (0: off)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
}

inline void addCacheOption(CLI::App& app, std::filesystem::path& directory) {
  app.add_option("--cache", directory, "model cache directory ('' disables)")->capture_default_str();
}

}  // namespace dse_tools
