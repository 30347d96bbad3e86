#pragma once
// Shared by the data tests: the committed NumPy fixtures and a scratch directory per test.

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "dse/rng.hpp"

namespace dse::test {

// Written by tests/data/fixtures/make_fixtures.py; numeric element i (C order) is (i - 5) / 8.
inline std::filesystem::path fixture(const std::string& name) {
  return std::filesystem::path(__FILE__).parent_path() / "fixtures" / name;
}

inline double ramp(long i) { return (static_cast<double>(i) - 5.0) / 8.0; }

// A fresh empty directory, removed with everything in it at the end of the test.
class ScratchDirectory {
 public:
  ScratchDirectory() {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    Rng rng(std::hash<std::string>{}(std::string(info->test_suite_name()) + info->name()) ^
            static_cast<std::uint64_t>(::getpid()));
    path_ = std::filesystem::temp_directory_path() / ("dse_data_" + std::string(info->test_suite_name()) + "_" +
                                                      info->name() + "_" + std::to_string(rng() >> 32));
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~ScratchDirectory() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  ScratchDirectory(const ScratchDirectory&) = delete;
  ScratchDirectory& operator=(const ScratchDirectory&) = delete;

  [[nodiscard]] const std::filesystem::path& path() const { return path_; }
  [[nodiscard]] std::filesystem::path operator/(const std::string& name) const { return path_ / name; }

  // The names of the files in the directory, sorted.
  [[nodiscard]] std::vector<std::string> entries() const {
    std::vector<std::string> out;
    for (const auto& entry : std::filesystem::directory_iterator(path_))
      out.push_back(entry.path().filename().string());
    std::sort(out.begin(), out.end());
    return out;
  }

 private:
  std::filesystem::path path_;
};

}  // namespace dse::test
