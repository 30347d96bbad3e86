#pragma once
// The single source of dse's version: CMake parses these three lines.

#define DSE_VERSION_MAJOR 0
#define DSE_VERSION_MINOR 1
#define DSE_VERSION_PATCH 1

// One integer for comparisons: MAJOR * 10000 + MINOR * 100 + PATCH.
#define DSE_VERSION (DSE_VERSION_MAJOR * 10000 + DSE_VERSION_MINOR * 100 + DSE_VERSION_PATCH)

namespace dse {
inline constexpr int kVersionMajor = DSE_VERSION_MAJOR;
inline constexpr int kVersionMinor = DSE_VERSION_MINOR;
inline constexpr int kVersionPatch = DSE_VERSION_PATCH;
inline constexpr const char* kVersionString = "0.1.1";
}  // namespace dse
