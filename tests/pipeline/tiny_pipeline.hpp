#pragma once
// The tiny configuration of the pipeline tests (seconds): small priors trained for a few steps
// and a short weight search.

#include <filesystem>

#include "dse/pipeline.hpp"

namespace dse::testing {

inline PriorLibraryOptions tinyLibrary(const std::filesystem::path& cache) {
  PriorLibraryOptions o;
  o.demos_per_prior = 12;
  o.training.width = 64;
  o.training.depth = 2;
  o.training.steps = 150;
  o.training.batch_size = 64;
  o.cache_directory = cache;
  return o;
}

inline FewShotOptions tinyExperiment() {
  FewShotOptions o;
  o.rollouts = 8;
  o.inference_steps = 5;
  o.search.starts = 2;
  o.search.restarts = 1;
  o.search.max_iterations = 5;
  return o;
}

}  // namespace dse::testing
