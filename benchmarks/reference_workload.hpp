#pragma once
// The pinned benchmark workload (shared/bench/reference.json beside the project): every benchmark
// that quotes a figure on it reads its sizes here. The file is read when it exists, at the path in
// the environment variable DSE_REFERENCE_WORKLOAD or else the one CMake compiled in; without it the
// built-in copy of its values below is used, so a benchmark runs from any build folder.

#include <cstdlib>
#include <filesystem>
#include <string>
#include <string_view>

#include "dse/error.hpp"
#include "dse/io/read_file.hpp"

namespace detail_workload {

struct Entry {
  std::string_view section, key;
  long long value;
};

// reference.json's values, as pinned on 2026-12-13 (change both together).
inline constexpr Entry kBuiltIn[] = {
    {"", "dof", 7},
    {"", "horizon", 32},
    {"", "obs_dim", 7},
    {"denoiser", "width", 256},
    {"denoiser", "depth", 3},
    {"denoiser", "time_embedding", 64},
    {"schedule", "train_steps", 100},
    {"composition", "models", 10},
    {"composition", "batch", 50},
    {"training", "batch", 256},
};

inline std::string path() {
  if (const char* env = std::getenv("DSE_REFERENCE_WORKLOAD"); env && *env) return env;
  return DSE_REFERENCE_WORKLOAD;
}

// The file's text, or empty when there is no file.
inline const std::string& text() {
  static const std::string contents = std::filesystem::exists(path()) ? dse::readFile(path()) : std::string();
  return contents;
}

}  // namespace detail_workload

// Where the workload's values come from, for a benchmark's context line.
inline std::string workloadSource() {
  return detail_workload::text().empty() ? std::string("built-in copy of reference.json") : detail_workload::path();
}

// The number after "key": inside the object that follows "section": (or at the top level when
// section is empty). Enough for the flat, pinned reference.json.
inline long long workloadValue(std::string_view section, std::string_view key) {
  const std::string& text = detail_workload::text();
  if (text.empty()) {
    for (const auto& e : detail_workload::kBuiltIn)
      if (e.section == section && e.key == key) return e.value;
    throw dse::InvalidArgument(dse::formatMessage("reference workload: no built-in value for '", section, ".", key,
                                                  "' (and no file at ", detail_workload::path(), ")"));
  }
  std::size_t from = 0;
  if (!section.empty()) {
    from = text.find("\"" + std::string(section) + "\":");
    if (from == std::string::npos)
      throw dse::ParseError(dse::formatMessage(detail_workload::path(), ": no section '", section, "'"));
  }
  const std::size_t at = text.find("\"" + std::string(key) + "\":", from);
  if (at == std::string::npos)
    throw dse::ParseError(dse::formatMessage(detail_workload::path(), ": no field '", section, ".", key, "'"));
  return std::stoll(text.substr(at + key.size() + 3));
}
