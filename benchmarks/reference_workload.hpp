#pragma once
// The pinned benchmark workload, ../shared/bench/reference.json, read by every benchmark that
// quotes a figure on it (the path comes from CMake as DSE_REFERENCE_WORKLOAD).

#include <string>
#include <string_view>

#include "dse/error.hpp"
#include "dse/io/read_file.hpp"

// The number after "key": inside the object that follows "section": (or at the top level when
// section is empty). Enough for the flat, pinned reference.json.
inline long long workloadValue(std::string_view section, std::string_view key) {
  static const std::string text = dse::readFile(DSE_REFERENCE_WORKLOAD);
  std::size_t from = 0;
  if (!section.empty()) {
    from = text.find("\"" + std::string(section) + "\":");
    if (from == std::string::npos)
      throw dse::ParseError(dse::formatMessage(DSE_REFERENCE_WORKLOAD, ": no section '", section, "'"));
  }
  const std::size_t at = text.find("\"" + std::string(key) + "\":", from);
  if (at == std::string::npos)
    throw dse::ParseError(dse::formatMessage(DSE_REFERENCE_WORKLOAD, ": no field '", section, ".", key, "'"));
  return std::stoll(text.substr(at + key.size() + 3));
}
