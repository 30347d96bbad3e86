#pragma once
// What a field of dse's CSV files may hold: the rule the CSV reader and writer apply to joint
// names, and that TrajectoryDataset applies to its joint names so that every dataset can be saved.

#include <string_view>

namespace dse::detail {

// Why `name` cannot be a CSV joint-name column, or nullptr if it can.
[[nodiscard]] inline const char* csvNameProblem(std::string_view name) {
  if (name.empty()) return "is empty";
  for (const char c : name)
    if (c == ',' || c == '"' || static_cast<unsigned char>(c) < 0x20 || c == 0x7F)
      return "holds a comma, a quote or a control character";
  return nullptr;
}

}  // namespace dse::detail
