#include "dse/data/trajectory_dataset.hpp"
#include "dse/persistence/trajectory_dataset_file.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <string>

#include "dse/rng.hpp"
#include "test_files.hpp"

namespace dse {
namespace {

using test::fixture;
using test::ramp;
using ::testing::ElementsAre;
using ::testing::HasSubstr;

template <class Fn>
std::string parseError(Fn&& fn) {
  try {
    fn();
  } catch (const ParseError& e) {
    return e.what();
  }
  ADD_FAILURE() << "no ParseError";
  return {};
}

TrajectoryDataset randomDataset(Index count, Index horizon, Index dof, std::uint64_t seed,
                                TrajectoryMetadata meta = {}) {
  Rng rng(seed);
  Batch<double> t(count, horizon * dof);
  for (Index i = 0; i < t.size(); ++i) t.data()[i] = rng.uniform(-2.8, 2.8);
  return {std::move(t), horizon, std::move(meta)};
}

bool sameBits(const Batch<double>& a, const Batch<double>& b) {
  return a.rows() == b.rows() && a.cols() == b.cols() &&
         std::memcmp(a.data(), b.data(), sizeof(double) * static_cast<std::size_t>(a.size())) == 0;
}

TEST(TrajectoryDataset, LoadsNumPyNpyOfFloat64AndFloat32) {
  for (const char* name : {"trajectories_f64.npy", "trajectories_f32.npy", "fortran_3d.npy"}) {
    DatasetLoadOptions options;
    options.defaults.robot = "fr3";
    const TrajectoryDataset d = loadTrajectoryDataset(fixture(name), options);
    EXPECT_EQ(d.count(), 2) << name;
    EXPECT_EQ(d.horizon(), 3);
    EXPECT_EQ(d.dof(), 4);
    for (Index i = 0; i < 24; ++i) EXPECT_EQ(d.trajectories().data()[i], ramp(i)) << name;
    // Trajectory 1, waypoint 2, joint 3 is element 12 + 8 + 3.
    EXPECT_EQ(d.trajectory(1)(2, 3), ramp(23));
    const Batch<double> obs = d.observations();
    ASSERT_EQ(obs.rows(), 2);
    ASSERT_EQ(obs.cols(), 4);
    for (Index j = 0; j < 4; ++j) {
      EXPECT_EQ(obs(0, j), ramp(j));
      EXPECT_EQ(obs(1, j), ramp(12 + j));
    }
    EXPECT_EQ(d.robot(), "fr3");  // .npy carries no metadata: the defaults
    EXPECT_EQ(d.dt(), 0.0);
    EXPECT_TRUE(d.jointNames().empty());
  }
}

TEST(TrajectoryDataset, LoadsNumPyNpzWithMetadata) {
  DatasetLoadOptions options;
  options.defaults.robot = "ignored: the file says";
  options.defaults.skill = "ignored too";
  options.expected_dof = 4;
  const TrajectoryDataset d = loadTrajectoryDataset(fixture("dataset.npz"), options);
  EXPECT_EQ(d.count(), 2);
  EXPECT_EQ(d.horizon(), 3);
  EXPECT_EQ(d.trajectories()(1, 11), ramp(23));
  EXPECT_EQ(d.robot(), "fr3");
  EXPECT_EQ(d.skill(), "circle");
  EXPECT_EQ(d.dt(), 0.05);
  EXPECT_THAT(d.jointNames(), ElementsAre("joint_a", "joint_b", "joint_c", "joint_d"));
}

TEST(TrajectoryDataset, CompressedNpzIsAParseError) {
  EXPECT_THAT(parseError([] { (void)loadTrajectoryDataset(fixture("dataset_compressed.npz")); }),
              HasSubstr("write it with np.savez"));
}

TEST(TrajectoryDataset, RoundTripsThroughEveryFormatBitExact) {
  TrajectoryMetadata meta{"fr3", "circle", 0.02, {"j1", "j2", "j3"}};
  TrajectoryDataset d = randomDataset(5, 4, 3, 21, meta);
  Batch<double> t = d.trajectories();
  t(0, 0) = -0.0, t(0, 1) = std::numeric_limits<double>::denorm_min(), t(0, 2) = 1.0 / 3.0;
  d = TrajectoryDataset(t, 4, meta);
  test::ScratchDirectory dir;
  for (const char* name : {"d.npy", "d.npz", "d.csv"}) {
    saveTrajectoryDataset(d, dir / name);
    const TrajectoryDataset back = loadTrajectoryDataset(dir / name);
    EXPECT_TRUE(sameBits(back.trajectories(), d.trajectories())) << name;
    EXPECT_EQ(back.horizon(), 4) << name;
  }
  EXPECT_EQ(loadTrajectoryDataset(dir / "d.npz").metadata(), meta);
  EXPECT_THAT(loadTrajectoryDataset(dir / "d.csv").jointNames(), ElementsAre("j1", "j2", "j3"));
  EXPECT_EQ(loadTrajectoryDataset(dir / "d.npy").metadata(), TrajectoryMetadata{});
  // Unnamed joints and unknown metadata survive .npz as well.
  const TrajectoryDataset plain = randomDataset(1, 1, 1, 22);
  saveTrajectoryDataset(plain, dir / "p.npz");
  EXPECT_EQ(loadTrajectoryDataset(dir / "p.npz").metadata(), TrajectoryMetadata{});
  EXPECT_THAT(dir.entries(), ElementsAre("d.csv", "d.npy", "d.npz", "p.npz"));  // no temporaries left
}

TEST(TrajectoryDataset, FloatCastForTraining) {
  const TrajectoryDataset d = randomDataset(3, 2, 2, 5);
  const Batch<float> f = d.trajectoriesAs<float>();
  ASSERT_EQ(f.rows(), 3);
  ASSERT_EQ(f.cols(), 4);
  for (Index i = 0; i < f.size(); ++i) EXPECT_EQ(f.data()[i], static_cast<float>(d.trajectories().data()[i]));
}

TEST(TrajectoryDataset, NanInDataIsAParseErrorNamingTheEntry) {
  test::ScratchDirectory dir;
  std::vector<double> values(2 * 3 * 4, 0.5);
  values[12 + 2 * 4 + 3] = std::numeric_limits<double>::quiet_NaN();
  writeNpy(dir / "nan.npy", NpyArray({2, 3, 4}, values));
  const std::string what = parseError([&] { (void)loadTrajectoryDataset(dir / "nan.npy"); });
  EXPECT_THAT(what, HasSubstr("nan.npy: trajectory 1, waypoint 2, joint 3 is nan, not finite"));

  values[12 + 2 * 4 + 3] = -std::numeric_limits<double>::infinity();
  NpzArchive archive;
  archive.add("trajectories", NpyArray({2, 3, 4}, values));
  writeNpz(dir / "inf.npz", archive);
  EXPECT_THAT(parseError([&] { (void)loadTrajectoryDataset(dir / "inf.npz"); }),
              HasSubstr("inf.npz: trajectory 1, waypoint 2, joint 3 is -inf"));

  std::ofstream(dir / "nan.csv") << "trajectory,waypoint,q1\n0,0,1\n0,1,nan\n";
  EXPECT_THAT(parseError([&] { (void)loadTrajectoryDataset(dir / "nan.csv"); }),
              HasSubstr("nan.csv: line 3: column 3 (q1): 'nan' is not finite"));
}

TEST(TrajectoryDataset, WrongDofIsAParseErrorNamingIt) {
  DatasetLoadOptions options;
  options.expected_dof = 7;
  for (const char* name : {"trajectories_f64.npy", "dataset.npz"}) {
    const std::string what = parseError([&] { (void)loadTrajectoryDataset(fixture(name), options); });
    EXPECT_THAT(what, HasSubstr(name));
    EXPECT_THAT(what, HasSubstr("4 joints per waypoint, expected 7 (DatasetLoadOptions::expected_dof)"));
  }
}

TEST(TrajectoryDataset, ChecksJointLimits) {
  DatasetLoadOptions options;
  options.lower_limits = Eigen::VectorXd::Constant(4, -0.625);  // ramp(0) = -5/8 is the minimum
  options.upper_limits = Eigen::VectorXd::Constant(4, 2.25);    // ramp(23) = 18/8 the maximum
  EXPECT_NO_THROW((void)loadTrajectoryDataset(fixture("dataset.npz"), options));
  options.upper_limits[3] = 2.0;
  EXPECT_THAT(parseError([&] { (void)loadTrajectoryDataset(fixture("dataset.npz"), options); }),
              HasSubstr("trajectory 1, waypoint 2, joint 3 (joint_d) = 2.25 rad is outside its limits [-0.625, 2]"));
  options.upper_limits[3] = std::numeric_limits<double>::infinity();
  options.lower_limits[0] = -0.5;
  EXPECT_THAT(parseError([&] { (void)loadTrajectoryDataset(fixture("trajectories_f64.npy"), options); }),
              HasSubstr("trajectory 0, waypoint 0, joint 0 = -0.625 rad is outside"));
  options.lower_limits = Eigen::VectorXd::Constant(7, -1.0);
  options.upper_limits = Eigen::VectorXd::Constant(7, 1.0);
  EXPECT_THAT(parseError([&] { (void)loadTrajectoryDataset(fixture("dataset.npz"), options); }),
              HasSubstr("4 joints per waypoint, the joint limits have 7"));
  options.upper_limits.resize(6);
  EXPECT_THROW((void)loadTrajectoryDataset(fixture("dataset.npz"), options), InvalidArgument);
  options.upper_limits = Eigen::VectorXd::Constant(7, -2.0);
  EXPECT_THROW((void)loadTrajectoryDataset(fixture("dataset.npz"), options), InvalidArgument);
}

TEST(TrajectoryDataset, RejectsArraysThatAreNotTrajectories) {
  test::ScratchDirectory dir;
  const auto load = [&](const NpyArray& array) {
    writeNpy(dir / "a.npy", array);
    return parseError([&] { (void)loadTrajectoryDataset(dir / "a.npy"); });
  };
  EXPECT_THAT(load(NpyArray({3, 4}, std::vector<double>(12))), HasSubstr("shape (3, 4) is not (count, horizon, dof)"));
  EXPECT_THAT(load(NpyArray({0, 3, 4}, std::vector<double>{})), HasSubstr("shape (0, 3, 4) has no trajectories"));
  EXPECT_THAT(load(NpyArray({2, 0, 4}, std::vector<double>{})), HasSubstr("has no waypoints"));
  EXPECT_THAT(load(NpyArray({2, 3, 0}, std::vector<double>{})), HasSubstr("has no joints"));
  EXPECT_THAT(load(NpyArray({1, 1, 1}, std::vector<std::string>{"x"})), HasSubstr("holds strings"));
  EXPECT_THAT(parseError([] { (void)loadTrajectoryDataset(fixture("big_endian.npy")); }), HasSubstr("big-endian"));
}

TEST(TrajectoryDataset, ValidatesNpzMembers) {
  test::ScratchDirectory dir;
  const NpyArray t({1, 2, 2}, std::vector<double>{1, 2, 3, 4});
  const auto load = [&](NpzArchive archive) {
    writeNpz(dir / "a.npz", archive);
    return parseError([&] { (void)loadTrajectoryDataset(dir / "a.npz"); });
  };
  NpzArchive none;
  none.add("trajectory", t);
  EXPECT_THAT(load(none), HasSubstr("a.npz: no 'trajectories' member (members: trajectory)"));
  NpzArchive dt;
  dt.add("trajectories", t);
  dt.add("dt", NpyArray::string("0.1"));
  EXPECT_THAT(load(dt), HasSubstr("member 'dt' must be a 0-d float array, got shape () of unicode"));
  NpzArchive negative;
  negative.add("trajectories", t);
  negative.add("dt", NpyArray::scalar(-0.5));
  EXPECT_THAT(load(negative), HasSubstr("a.npz: dt = -0.5 s must be finite and >= 0"));
  NpzArchive robot;
  robot.add("trajectories", t);
  robot.add("robot", NpyArray({1}, std::vector<std::string>{"fr3"}));
  EXPECT_THAT(load(robot), HasSubstr("member 'robot' must be a 0-d str array, got shape (1,)"));
  NpzArchive names;
  names.add("trajectories", t);
  names.add("joint_names", NpyArray({3}, std::vector<std::string>{"a", "b", "c"}));
  EXPECT_THAT(load(names), HasSubstr("a.npz: 3 joint names for 2 joints"));
  NpzArchive twice;
  twice.add("trajectories", t);
  twice.add("joint_names", NpyArray({2}, std::vector<std::string>{"a", "a"}));
  EXPECT_THAT(load(twice), HasSubstr("joint name 'a' appears twice"));
}

TEST(TrajectoryDataset, FileErrors) {
  test::ScratchDirectory dir;
  EXPECT_THROW((void)loadTrajectoryDataset(dir / "missing.npy"), IoError);
  EXPECT_THROW((void)loadTrajectoryDataset(dir / "missing.csv"), IoError);
  EXPECT_THROW((void)loadTrajectoryDataset(fixture("make_fixtures.py")), InvalidArgument);
  const TrajectoryDataset d = randomDataset(2, 2, 2, 1);
  EXPECT_THROW(saveTrajectoryDataset(d, dir / "d.txt"), InvalidArgument);
  std::ofstream(dir / "bad.npy") << "not numpy";
  EXPECT_THAT(parseError([&] { (void)loadTrajectoryDataset(dir / "bad.npy"); }), HasSubstr("not a .npy file"));
}

TEST(TrajectoryDataset, AtomicSaves) {
  test::ScratchDirectory dir;
  const TrajectoryDataset big = randomDataset(50, 8, 7, 2);
  const TrajectoryDataset small = randomDataset(1, 2, 7, 3);
  for (const char* name : {"d.npy", "d.npz", "d.csv"}) {
    // Into a missing directory: IoError, and nothing is created.
    EXPECT_THROW(saveTrajectoryDataset(big, dir / "missing" / name), IoError) << name;
    EXPECT_FALSE(std::filesystem::exists(dir / "missing"));
    // An existing, larger file is replaced whole by the smaller one.
    saveTrajectoryDataset(big, dir / name);
    const auto big_size = std::filesystem::file_size(dir / name);
    saveTrajectoryDataset(small, dir / name);
    EXPECT_LT(std::filesystem::file_size(dir / name), big_size / 10) << name;
    EXPECT_TRUE(sameBits(loadTrajectoryDataset(dir / name).trajectories(), small.trajectories())) << name;
  }
  // No temporary file is left behind.
  EXPECT_THAT(dir.entries(), ElementsAre("d.csv", "d.npy", "d.npz"));
}

TEST(TrajectoryDataset, ConstructorValidates) {
  EXPECT_THROW(TrajectoryDataset(Batch<double>(0, 6), 3), DimensionMismatch);
  EXPECT_THROW(TrajectoryDataset(Batch<double>::Zero(2, 6), 4), DimensionMismatch);
  EXPECT_THROW(TrajectoryDataset(Batch<double>::Zero(2, 6), 0), DimensionMismatch);
  EXPECT_THROW(TrajectoryDataset(Batch<double>::Zero(2, 2), 3), DimensionMismatch);
  EXPECT_THROW(TrajectoryDataset(Batch<double>::Zero(2, 6), 3, {"", "", 0.1, {"a"}}), DimensionMismatch);
  EXPECT_THROW(TrajectoryDataset(Batch<double>::Zero(2, 6), 3, {"", "", 0.1, {"a", "a"}}), InvalidArgument);
  EXPECT_THROW(TrajectoryDataset(Batch<double>::Zero(2, 6), 3, {"", "", 0.1, {"a", "b,"}}), InvalidArgument);
  EXPECT_THROW(TrajectoryDataset(Batch<double>::Zero(2, 6), 3, {"", "", std::nan(""), {}}), InvalidArgument);
  Batch<double> t = Batch<double>::Zero(2, 6);
  t(1, 5) = INFINITY;
  try {
    TrajectoryDataset(t, 3);
    FAIL() << "no InvalidArgument";
  } catch (const InvalidArgument& e) {
    EXPECT_THAT(e.what(), HasSubstr("TrajectoryDataset: trajectory 1, waypoint 2, joint 1 is inf"));
  }
  TrajectoryDataset d = randomDataset(2, 3, 2, 4);
  EXPECT_THROW(d.setMetadata({"", "", 0.1, {"a"}}), DimensionMismatch);
  EXPECT_EQ(d.metadata(), TrajectoryMetadata{});  // unchanged after the failed call
  d.setMetadata({"fr3", "", 0.1, {"a", "b"}});
  EXPECT_EQ(d.robot(), "fr3");
  EXPECT_THROW((void)d.trajectory(2), InvalidArgument);
}

TEST(TrajectoryDataset, AppendAndConcatenate) {
  TrajectoryDataset a = randomDataset(2, 3, 2, 1, {"fr3", "", 0.1, {}});
  const TrajectoryDataset b = randomDataset(3, 3, 2, 2, {"", "line", 0.1, {"x", "y"}});
  const Batch<double> a_rows = a.trajectories();
  a.append(b);
  EXPECT_EQ(a.count(), 5);
  EXPECT_EQ(a.trajectories().topRows(2), a_rows);
  EXPECT_EQ(a.trajectories().bottomRows(3), b.trajectories());
  EXPECT_EQ(a.metadata(), (TrajectoryMetadata{"fr3", "line", 0.1, {"x", "y"}}));

  const std::vector<TrajectoryDataset> parts = {b, b, randomDataset(1, 3, 2, 3)};
  const TrajectoryDataset c = TrajectoryDataset::concatenate(parts);
  EXPECT_EQ(c.count(), 7);
  EXPECT_EQ(c.trajectories().row(6), parts[2].trajectories().row(0));
  EXPECT_EQ(c.skill(), "line");

  const Batch<double> before = a.trajectories();
  EXPECT_THROW(a.append(randomDataset(1, 4, 2, 5)), DimensionMismatch);
  EXPECT_THROW(a.append(randomDataset(1, 3, 3, 5)), DimensionMismatch);
  EXPECT_THROW(a.append(randomDataset(1, 3, 2, 5, {"panda", "", 0, {}})), InvalidArgument);
  EXPECT_THROW(a.append(randomDataset(1, 3, 2, 5, {"", "", 0.2, {}})), InvalidArgument);
  EXPECT_THROW(a.append(randomDataset(1, 3, 2, 5, {"", "", 0, {"y", "x"}})), InvalidArgument);
  EXPECT_EQ(a.trajectories(), before);  // unchanged by the failed appends
  EXPECT_THROW((void)TrajectoryDataset::concatenate({}), InvalidArgument);
}

TEST(TrajectoryDataset, SelectSubset) {
  const TrajectoryDataset d = randomDataset(5, 2, 3, 9, {"fr3", "", 0, {}});
  const std::vector<Index> indices = {4, 0, 4};
  const TrajectoryDataset s = d.select(indices);
  EXPECT_EQ(s.count(), 3);
  EXPECT_EQ(s.trajectories().row(0), d.trajectories().row(4));
  EXPECT_EQ(s.trajectories().row(1), d.trajectories().row(0));
  EXPECT_EQ(s.trajectories().row(2), d.trajectories().row(4));
  EXPECT_EQ(s.robot(), "fr3");
  EXPECT_THROW((void)d.select(std::vector<Index>{5}), InvalidArgument);
  EXPECT_THROW((void)d.select(std::vector<Index>{-1}), InvalidArgument);
  EXPECT_THROW((void)d.select(std::vector<Index>{}), InvalidArgument);
}

TEST(TrajectoryDataset, SplitIsSeededPartitionAndUniform) {
  const TrajectoryDataset d = randomDataset(10, 2, 2, 7);
  const DatasetSplit a = d.split(3, 42);
  EXPECT_EQ(a.held_out.count(), 3);
  EXPECT_EQ(a.train.count(), 7);
  ASSERT_EQ(a.held_out_indices.size(), 3u);
  // A partition of 0..9, each part ascending, each row the dataset's row.
  std::vector<Index> all = a.train_indices;
  all.insert(all.end(), a.held_out_indices.begin(), a.held_out_indices.end());
  std::sort(all.begin(), all.end());
  for (Index i = 0; i < 10; ++i) EXPECT_EQ(all[static_cast<std::size_t>(i)], i);
  EXPECT_TRUE(std::is_sorted(a.train_indices.begin(), a.train_indices.end()));
  EXPECT_TRUE(std::is_sorted(a.held_out_indices.begin(), a.held_out_indices.end()));
  for (std::size_t r = 0; r < 3; ++r)
    EXPECT_EQ(a.held_out.trajectories().row(static_cast<Index>(r)), d.trajectories().row(a.held_out_indices[r]));
  // Same seed, same split; the split is a function of the seed.
  EXPECT_EQ(d.split(3, 42).held_out_indices, a.held_out_indices);
  int differ = 0;
  for (std::uint64_t seed = 0; seed < 20; ++seed) differ += d.split(3, seed).held_out_indices != a.held_out_indices;
  EXPECT_GE(differ, 15);
  // Uniform: each trajectory is held out with probability 3/10. Over 20000 seeds the counts are
  // binomial with mean 6000 and standard deviation 64.8; allow 5 of them.
  std::vector<int> held(10, 0);
  for (std::uint64_t seed = 0; seed < 20000; ++seed)
    for (const Index i : d.split(3, seed).held_out_indices) ++held[static_cast<std::size_t>(i)];
  for (int i = 0; i < 10; ++i) EXPECT_NEAR(held[static_cast<std::size_t>(i)], 6000, 324) << i;
  EXPECT_THROW((void)d.split(0, 1), InvalidArgument);
  EXPECT_THROW((void)d.split(10, 1), InvalidArgument);
}

}  // namespace
}  // namespace dse
