#include "dse/io/csv.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <string>

#include "data/test_files.hpp"
#include "dse/rng.hpp"

namespace dse {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;

std::string parseError(const std::string& text) {
  try {
    (void)parseTrajectoryCsv(text, "demo.csv");
  } catch (const ParseError& e) {
    return e.what();
  }
  ADD_FAILURE() << "no ParseError for:\n" << text;
  return {};
}

TEST(TrajectoryCsv, WritesTheDocumentedLayout) {
  Batch<double> t(2, 4);      // horizon 2, dof 2
  t << 0.5, -1.0, 0.25, 2.0,  //
      0.1, 0.0, -0.0, 3.0;
  EXPECT_EQ(formatTrajectoryCsv(t, 2),
            "trajectory,waypoint,q1,q2\n"
            "0,0,0.5,-1\n"
            "0,1,0.25,2\n"
            "1,0,0.1,0\n"
            "1,1,-0,3\n");
  EXPECT_EQ(formatTrajectoryCsv(t, 2, {"shoulder", "elbow"}).substr(0, 36), "trajectory,waypoint,shoulder,elbow\n0");
}

TEST(TrajectoryCsv, Float64RoundTripIsBitExact) {
  const Index count = 4, horizon = 5, dof = 3;
  Rng rng(11);
  Batch<double> t(count, horizon * dof);
  for (Index i = 0; i < t.size(); ++i) t.data()[i] = rng.normal() * std::pow(10.0, rng.uniform(-30.0, 30.0));
  const double specials[] = {-0.0,
                             std::numeric_limits<double>::denorm_min(),
                             std::numeric_limits<double>::max(),
                             std::numeric_limits<double>::lowest(),
                             0.1,
                             1.0 / 3.0,
                             2.2250738585072014e-308};
  for (std::size_t i = 0; i < std::size(specials); ++i) t.data()[i] = specials[i];

  const TrajectoryCsv read = parseTrajectoryCsv(formatTrajectoryCsv(t, horizon));
  EXPECT_EQ(read.horizon, horizon);
  EXPECT_EQ(read.dof(), dof);
  EXPECT_EQ(read.count(), count);
  EXPECT_TRUE(read.joint_names.empty());  // the header read q1..q3
  ASSERT_EQ(read.trajectories.size(), t.size());
  EXPECT_EQ(std::memcmp(read.trajectories.data(), t.data(), sizeof(double) * static_cast<std::size_t>(t.size())), 0);

  test::ScratchDirectory dir;
  writeTrajectoryCsv(dir / "t.csv", t, horizon, {"a", "b", "c"});
  const TrajectoryCsv file = readTrajectoryCsv(dir / "t.csv");
  EXPECT_THAT(file.joint_names, ElementsAre("a", "b", "c"));
  EXPECT_EQ(std::memcmp(file.trajectories.data(), t.data(), sizeof(double) * static_cast<std::size_t>(t.size())), 0);
}

TEST(TrajectoryCsv, AcceptsCrLfByteOrderMarkAndHorizonOne) {
  const TrajectoryCsv a = parseTrajectoryCsv("\xEF\xBB\xBFtrajectory,waypoint,q1\r\n0,0,1.5\r\n1,0,-2e-3\r\n2,0,7\r\n");
  EXPECT_EQ(a.horizon, 1);
  EXPECT_EQ(a.count(), 3);
  EXPECT_EQ(a.trajectories(1, 0), -0.002);
  EXPECT_EQ(a.trajectories(2, 0), 7.0);
}

TEST(TrajectoryCsv, WrongHeaderIsAParseError) {
  for (const char* header :
       {"traj,waypoint,q1", "waypoint,trajectory,q1", "trajectory,waypoint", "trajectory,waypoint,",
        "trajectory,waypoint,a,a", "trajectory,waypoint,q1,\"q2\"", "trajectory, waypoint,q1", ""}) {
    const std::string what = parseError(std::string(header) + "\n0,0,1\n");
    EXPECT_THAT(what, HasSubstr("demo.csv: line 1: ")) << header;
  }
  EXPECT_THAT(parseError("trajectory,waypoint,a,b,a\n0,0,1,2,3\n"),
              HasSubstr("line 1: column 5: joint name 'a' appears twice"));
  EXPECT_THAT(parseError("trajectory,waypoint\n0,0\n"), HasSubstr("must start with 'trajectory,waypoint,'"));
  EXPECT_THAT(parseError(""), HasSubstr("line 1: the file is empty"));
  EXPECT_THAT(parseError("trajectory,waypoint,q1\n"), HasSubstr("line 2: no waypoints"));
}

TEST(TrajectoryCsv, WrongFieldCountIsAParseError) {
  EXPECT_THAT(parseError("trajectory,waypoint,q1,q2\n0,0,1,2\n0,1,1\n"),
              HasSubstr("demo.csv: line 3: expected 4 fields (trajectory, waypoint and 2 joints), got 3"));
  EXPECT_THAT(parseError("trajectory,waypoint,q1,q2\n0,0,1,2,3\n"), HasSubstr("line 2: expected 4 fields"));
  EXPECT_THAT(parseError("trajectory,waypoint,q1\n0,0,1\n\n"), HasSubstr("line 3: empty line"));
}

TEST(TrajectoryCsv, NonNumbersAndNonFiniteValuesAreParseErrors) {
  const std::pair<const char*, const char*> cases[] = {
      {"abc", "'abc' is not a number"}, {"", "'' is not a number"},         {"1.0x", "'1.0x' is not a number"},
      {" 1", "' 1' is not a number"},   {"0x10", "'0x10' is not a number"}, {"nan", "is not finite"},
      {"-inf", "is not finite"},        {"inf", "is not finite"},           {"1e999", "out of the range of a double"},
  };
  for (const auto& [field, expected] : cases) {
    const std::string what =
        parseError(std::string("trajectory,waypoint,shoulder,elbow\n0,0,1,2\n0,1,3,") + field + "\n");
    EXPECT_THAT(what, HasSubstr("demo.csv: line 3: column 4 (elbow): ")) << field;
    EXPECT_THAT(what, HasSubstr(expected)) << field;
  }
  EXPECT_THAT(parseError("trajectory,waypoint,q1\n0,x,1\n"),
              HasSubstr("line 2: column 2 (waypoint): 'x' is not a non-negative integer"));
  EXPECT_THAT(parseError("trajectory,waypoint,q1\n-1,0,1\n"),
              HasSubstr("column 1 (trajectory): '-1' is not a non-negative"));
  EXPECT_THAT(parseError("trajectory,waypoint,q1\n0,0.0,1\n"), HasSubstr("'0.0' is not a non-negative integer"));
}

TEST(TrajectoryCsv, IndicesOutOfOrderAreParseErrors) {
  const std::string head = "trajectory,waypoint,q1\n";
  EXPECT_THAT(parseError(head + "1,0,1\n"),
              HasSubstr("line 2: column 1 (trajectory): the first row must be trajectory 0"));
  EXPECT_THAT(parseError(head + "0,1,1\n"),
              HasSubstr("line 2: column 2 (waypoint): trajectory 0 must start at waypoint 0"));
  EXPECT_THAT(parseError(head + "0,0,1\n0,2,1\n"),
              HasSubstr("line 3: column 2 (waypoint): waypoint 2 of trajectory 0 is out of order, expected 1"));
  EXPECT_THAT(parseError(head + "0,0,1\n0,1,1\n0,1,1\n"), HasSubstr("line 4: column 2 (waypoint): waypoint 1"));
  EXPECT_THAT(
      parseError(head + "0,0,1\n0,1,1\n2,0,1\n"),
      HasSubstr("line 4: column 1 (trajectory): trajectory 2 is out of order after trajectory 0, expected 0 or 1"));
  EXPECT_THAT(parseError(head + "0,0,1\n1,1,1\n"),
              HasSubstr("line 3: column 2 (waypoint): trajectory 1 must start at waypoint 0"));
}

TEST(TrajectoryCsv, DifferentHorizonsAreParseErrors) {
  const std::string head = "trajectory,waypoint,q1\n";
  EXPECT_THAT(parseError(head + "0,0,1\n0,1,1\n0,2,1\n1,0,1\n1,1,1\n2,0,1\n"),
              HasSubstr("line 7: trajectory 1 ended after 2 waypoints, trajectory 0 has 3"));
  EXPECT_THAT(parseError(head + "0,0,1\n0,1,1\n1,0,1\n1,1,1\n1,2,1\n"),
              HasSubstr("line 6: column 2 (waypoint): trajectory 1 has more than the 2 waypoints of trajectory 0"));
}

TEST(TrajectoryCsv, TruncatedFileIsAParseError) {
  const std::string text = "trajectory,waypoint,q1,q2\n0,0,1,2\n0,1,3,4\n1,0,5,6\n1,1,7,8\n";
  EXPECT_NO_THROW((void)parseTrajectoryCsv(text));
  // Cut anywhere but at a line end: the last line has no newline.
  for (std::size_t n = 1; n < text.size(); ++n) {
    if (text[n - 1] == '\n') continue;
    EXPECT_THAT(parseError(text.substr(0, n)), HasSubstr("truncated: the last line does not end with a newline")) << n;
  }
  // Cut at a line end inside the last trajectory.
  EXPECT_THAT(parseError(text.substr(0, text.size() - 8)),
              HasSubstr("line 4: truncated: the last trajectory (1) has 1 of 2 waypoints"));
}

TEST(TrajectoryCsv, WriterRejectsWhatCannotBeReadBack) {
  Batch<double> t = Batch<double>::Zero(1, 6);
  EXPECT_THROW((void)formatTrajectoryCsv(t, 4), DimensionMismatch);
  EXPECT_THROW((void)formatTrajectoryCsv(t, 0), DimensionMismatch);
  EXPECT_THROW((void)formatTrajectoryCsv(t, 3, {"a"}), DimensionMismatch);
  EXPECT_THROW((void)formatTrajectoryCsv(t, 3, {"a", "b,c"}), InvalidArgument);
  EXPECT_THROW((void)formatTrajectoryCsv(t, 3, {"a", "a"}), InvalidArgument);
  EXPECT_THROW((void)formatTrajectoryCsv(Batch<double>(0, 6), 3), InvalidArgument);
  t(0, 5) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW((void)formatTrajectoryCsv(t, 3), InvalidArgument);
}

TEST(TrajectoryCsv, MissingFileIsAnIoError) {
  EXPECT_THROW((void)readTrajectoryCsv(test::fixture("no_such_file.csv")), IoError);
}

}  // namespace
}  // namespace dse
