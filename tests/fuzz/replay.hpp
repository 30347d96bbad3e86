#pragma once
// The replay half of the fuzzers, as a gtest: every file under tests/fuzz/corpus/<reader>/ and
// tests/fuzz/regressions/<reader>/ through the same reader the fuzzer runs (data_readers.hpp,
// model_readers.hpp). The reader must return: it swallows dse::Error, so any exception is a failure.

#include <gtest/gtest.h>

#include <algorithm>
#include <exception>
#include <filesystem>
#include <string>
#include <vector>

#include "dse/error.hpp"
#include "dse/io/read_file.hpp"

namespace dse::fuzz {

// tests/fuzz in the source tree.
inline std::filesystem::path fuzzDirectory() { return std::filesystem::path(__FILE__).parent_path(); }

// The seeds and the regression inputs of `reader`, sorted.
inline std::vector<std::filesystem::path> replayFiles(const std::string& reader) {
  const std::filesystem::path root = fuzzDirectory();
  std::vector<std::filesystem::path> files;
  for (const char* kind : {"corpus", "regressions"})
    if (const auto dir = root / kind / reader; std::filesystem::is_directory(dir))
      for (const auto& entry : std::filesystem::directory_iterator(dir))
        if (entry.is_regular_file()) files.push_back(entry.path());
  std::sort(files.begin(), files.end());
  return files;
}

template <class Read>
void replay(const std::string& reader, Read&& read) {
  const std::vector<std::filesystem::path> files = replayFiles(reader);
  EXPECT_FALSE(files.empty()) << "no seeds under tests/fuzz/corpus/" << reader;
  for (const auto& file : files) {
    try {
      read(readFile(file));
    } catch (const std::exception& e) {
      ADD_FAILURE() << file.string() << ": " << e.what();
    } catch (...) {
      ADD_FAILURE() << file.string() << ": an exception that is not a std::exception";
    }
  }
}

// The message of the dse::ParseError that f() throws; a test failure if it throws nothing or another type.
template <class F>
std::string parseErrorOf(F&& f) {
  try {
    f();
  } catch (const ParseError& e) {
    return e.what();
  } catch (const std::exception& e) {
    ADD_FAILURE() << "expected a dse::ParseError, got: " << e.what();
    return {};
  }
  ADD_FAILURE() << "expected a dse::ParseError, nothing was thrown";
  return {};
}

// The bytes of tests/fuzz/regressions/<name>.
inline std::string regression(const std::string& name) { return readFile(fuzzDirectory() / "regressions" / name); }

}  // namespace dse::fuzz
