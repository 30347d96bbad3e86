#pragma once
// Shared by the data tests: the committed NumPy fixtures, and a scratch directory per test.

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "dse/rng.hpp"
#include "scratch_directory.hpp"

namespace dse::test {

// Written by tests/data/fixtures/make_fixtures.py; numeric element i (C order) is (i - 5) / 8.
inline std::filesystem::path fixture(const std::string& name) {
  return std::filesystem::path(__FILE__).parent_path() / "fixtures" / name;
}

inline double ramp(long i) { return (static_cast<double>(i) - 5.0) / 8.0; }

}  // namespace dse::test
