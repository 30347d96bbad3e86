// Every seed and every past finding of the .npy, .npz and CSV fuzzers (tests/fuzz/) through the
// fuzzers' own reader code: each must parse or throw a dse::Error. The URDF, policy-file,
// composed-policy and model-cache readers replay in model_readers_test.cpp.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "fuzz/data_readers.hpp"
#include "fuzz/replay.hpp"

namespace {

TEST(FuzzRegression, NpyInputsParseOrThrowDseErrors) { dse::fuzz::replay("npy", dse::fuzz::readNpy); }
TEST(FuzzRegression, NpzInputsParseOrThrowDseErrors) { dse::fuzz::replay("npz", dse::fuzz::readNpz); }
TEST(FuzzRegression, CsvInputsParseOrThrowDseErrors) { dse::fuzz::replay("csv", dse::fuzz::readCsv); }

// The in-memory entry point the fuzzers drive reads what load reads.
TEST(FuzzRegression, TrajectoryDatasetParseMatchesLoad) {
  for (const char* name : {"csv/named_crlf_bom.csv", "npz/dataset.npz", "npy/trajectories_f32.npy"}) {
    const auto path = dse::fuzz::fuzzDirectory() / "corpus" / name;
    const dse::TrajectoryDataset parsed = dse::parseTrajectoryDataset(dse::readFile(path), path);
    const dse::TrajectoryDataset loaded = dse::loadTrajectoryDataset(path);
    EXPECT_EQ(parsed.trajectories(), loaded.trajectories()) << name;
    EXPECT_EQ(parsed.metadata(), loaded.metadata()) << name;
  }
}

// What the fixed findings report now (tests/fuzz/regressions/).
TEST(FuzzRegression, AWideCsvHeaderOverEmptyLinesFailsAtTheFirstLineWithoutAHugeAllocation) {
  // 4000 joints over 20000 empty lines: rows x dof values were reserved before the first row (640 MB).
  EXPECT_THAT(dse::fuzz::parseErrorOf([] {
                (void)dse::parseTrajectoryCsv(dse::fuzz::regression("csv/quadratic_allocation.csv"), "wide.csv");
              }),
              testing::HasSubstr("wide.csv: line 2: empty line"));
}

}  // namespace
