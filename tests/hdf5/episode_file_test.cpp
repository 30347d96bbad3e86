// robomimic HDF5 files written by h5py (tests/hdf5/write_episode_files.py, the ctest fixture
// hdf5.write_episode_files), read by dse::readHdf5Episodes: the resampled trajectories against the
// analytic trajectory the episodes sample and against python/dse/episodes.py's read_episodes on
// the same file, and every bad file's typed error.
#include "dse/hdf5/episode_file.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <string>
#include <vector>

#include "dse/io/npy.hpp"
#include "dse/io/read_file.hpp"
#include "dse/kinematics/fr3.hpp"
#include "dse/persistence/trajectory_dataset_file.hpp"
#include "scratch_directory.hpp"

namespace dse {
namespace {

using ::testing::AllOf;
using ::testing::HasSubstr;

const std::string kKey = "robot0_joint_pos";

// The fixture's directory, written by the Python script when ctest has not run the fixture.
const std::filesystem::path& files() {
  static const std::filesystem::path dir = [] {
    const std::filesystem::path d = DSE_HDF5_TEST_FILES;
    if (!std::filesystem::exists(d / "complete")) {
      const std::string command =
          std::string("'") + DSE_HDF5_PYTHON + "' '" + DSE_HDF5_WRITER + "' '" + d.string() + "'";
      if (std::system(command.c_str()) != 0) ADD_FAILURE() << "failed: " << command;
    }
    return d;
  }();
  return dir;
}

Batch<double> npy(const std::string& name) { return readNpy(files() / name).toBatch<double>(); }

// "time 20 23 ..." written beside each reference: the resampling read_episodes chose and the lengths.
std::string referenceText(const std::string& stem) {
  std::string text = readFile(files() / (stem + ".txt"));
  while (!text.empty() && text.back() == '\n') text.pop_back();
  return text;
}

std::string summary(const Hdf5Episodes& e) {
  std::string out = episodeTimingName(e.resampled_by);
  for (const Index n : e.lengths) out += " " + std::to_string(n);
  return out;
}

// The C++ reader against python/dse/episodes.py on the same file: the same trajectories.
void expectSameAsPython(const std::string& name, Index horizon, EpisodeTiming timing = EpisodeTiming::kAutomatic) {
  const std::string stem = name + ".h" + std::to_string(horizon) + (timing == EpisodeTiming::kPhase ? ".phase" : "");
  const Hdf5Episodes got =
      readHdf5Episodes(files() / (name + ".hdf5"), kKey, horizon, {.timing = timing, .dataset = {}});
  const Batch<double> expected = npy(stem + ".npy");
  EXPECT_EQ(summary(got), referenceText(stem)) << stem;
  ASSERT_EQ(got.dataset.trajectories().rows(), expected.rows()) << stem;
  ASSERT_EQ(got.dataset.trajectories().cols(), expected.cols()) << stem;
  const double difference = (got.dataset.trajectories() - expected).cwiseAbs().maxCoeff();
  EXPECT_LE(difference, 1e-12) << stem;
  std::cout << stem << ": largest difference to python/dse/episodes.py " << difference << "\n";
}

// Every trajectory against q(t) = ready + a sin(w t + phase) on its time grid, within the bound of
// linear interpolation, h^2/8 max|q''|.
void expectAnalytic(const std::string& name, const Hdf5Episodes& got) {
  const Batch<double> analytic = npy("analytic.npy");          // rows: ready, a, w
  const Batch<double> episodes = npy(name + ".episodes.npy");  // rows: t_0, t_end, longest step, phase
  const Index horizon = got.dataset.horizon(), dof = got.dataset.dof();
  ASSERT_EQ(got.dataset.count(), episodes.rows());
  ASSERT_EQ(dof, analytic.cols());
  const double curvature = (analytic.row(1).array() * analytic.row(2).array().square()).maxCoeff();
  for (Index e = 0; e < episodes.rows(); ++e) {
    const double t0 = episodes(e, 0), t1 = episodes(e, 1), h = episodes(e, 2), phase = episodes(e, 3);
    const auto q = got.dataset.trajectory(e);
    double worst = 0.0;
    for (Index k = 0; k < horizon; ++k) {
      const double t = t0 + static_cast<double>(k) * (t1 - t0) / static_cast<double>(horizon - 1);
      for (Index j = 0; j < dof; ++j)
        worst = std::max(worst,
                         std::abs(q(k, j) - (analytic(0, j) + analytic(1, j) * std::sin(analytic(2, j) * t + phase))));
    }
    EXPECT_LE(worst, h * h / 8.0 * curvature) << name << ", episode " << e;
    EXPECT_GT(worst, 0.0) << name << ", episode " << e << ": interpolated, not copied";
  }
}

TEST(Hdf5Episodes, WithTimeStampsAreResampledInTimeToTheAnalyticTrajectory) {
  const Hdf5Episodes got = readHdf5Episodes(files() / "timed.hdf5", kKey, 32);
  EXPECT_EQ(got.resampled_by, EpisodeTiming::kTime);
  // demo_0..demo_11 in the order of k, not of their names (demo_10 after demo_9).
  ASSERT_EQ(got.episodes.size(), 12u);
  EXPECT_EQ(got.episodes[2], "data/demo_2");
  EXPECT_EQ(got.episodes[10], "data/demo_10");
  EXPECT_EQ(got.lengths[11], 20 + 3 * 11);
  EXPECT_EQ(got.dataset.horizon(), 32);
  EXPECT_EQ(got.dataset.dof(), 7);
  expectAnalytic("timed", got);
  expectSameAsPython("timed", 32);
  expectSameAsPython("timed", 7);
  expectSameAsPython("timed", 1);
}

TEST(Hdf5Episodes, WithoutTimeStampsAreResampledInPhase) {
  const Hdf5Episodes got = readHdf5Episodes(files() / "untimed.hdf5", kKey, 32);
  EXPECT_EQ(got.resampled_by, EpisodeTiming::kPhase);
  expectAnalytic("untimed", got);  // evenly sampled: the phase grid is the time grid
  expectSameAsPython("untimed", 32);
  expectSameAsPython("untimed", 16);
  // Uneven stamps resampled in phase are not the time grid: the choice matters, and is honoured.
  const Hdf5Episodes by_phase =
      readHdf5Episodes(files() / "timed.hdf5", kKey, 32, {.timing = EpisodeTiming::kPhase, .dataset = {}});
  EXPECT_EQ(by_phase.resampled_by, EpisodeTiming::kPhase);
  EXPECT_GT(
      (by_phase.dataset.trajectories() - readHdf5Episodes(files() / "timed.hdf5", kKey, 32).dataset.trajectories())
          .cwiseAbs()
          .maxCoeff(),
      1e-3);
  expectSameAsPython("timed", 32, EpisodeTiming::kPhase);
}

TEST(Hdf5Episodes, OneEpisodeWithoutTimeStampsMakesItPhaseOrAnErrorInTime) {
  EXPECT_EQ(readHdf5Episodes(files() / "mixed.hdf5", kKey, 32).resampled_by, EpisodeTiming::kPhase);
  expectSameAsPython("mixed", 32);
  expectSameAsPython("mixed", 32, EpisodeTiming::kPhase);
  try {
    (void)readHdf5Episodes(files() / "mixed.hdf5", kKey, 32, {.timing = EpisodeTiming::kTime, .dataset = {}});
    ADD_FAILURE() << "no ParseError";
  } catch (const ParseError& e) {
    EXPECT_THAT(e.what(), AllOf(HasSubstr("mixed.hdf5"), HasSubstr("data/demo_1 has no time stamps")));
  }
}

TEST(Hdf5Episodes, CarriesTheMetadataAndChecksTheRobot) {
  DatasetLoadOptions load;
  load.expected_dof = 7;
  for (const JointSpec& joint : fr3JointSpecs()) {
    if (joint.type == JointType::kFixed) continue;
    load.lower_limits.conservativeResize(load.lower_limits.size() + 1);
    load.upper_limits.conservativeResize(load.upper_limits.size() + 1);
    load.lower_limits[load.lower_limits.size() - 1] = joint.lower;
    load.upper_limits[load.upper_limits.size() - 1] = joint.upper;
  }
  load.defaults.robot = "fr3";
  load.defaults.skill = "sine";
  const Hdf5Episodes got = readHdf5Episodes(files() / "timed.hdf5", kKey, 16, {.dataset = load});
  EXPECT_EQ(got.dataset.robot(), "fr3");
  EXPECT_EQ(got.dataset.skill(), "sine");
  try {
    (void)readHdf5Episodes(files() / "bad_outside_limits.hdf5", kKey, 16, {.dataset = load});
    ADD_FAILURE() << "no ParseError";
  } catch (const ParseError& e) {
    EXPECT_THAT(e.what(), AllOf(HasSubstr("bad_outside_limits.hdf5: data/demo_0/obs/robot0_joint_pos: sample 3, "
                                          "joint 3 = 0.5 rad is outside its limits")));
  }
  try {
    (void)readHdf5Episodes(files() / "bad_dof_6.hdf5", kKey, 16, {.dataset = load});
    ADD_FAILURE() << "no ParseError";
  } catch (const ParseError& e) {
    EXPECT_THAT(e.what(), HasSubstr("bad_dof_6.hdf5: data/demo_0/obs/robot0_joint_pos: shape (20, 6): 6 joints per "
                                    "sample, expected 7"));
  }
}

// The error of reading `file`, which must be of type E.
template <class E>
std::string errorOf(const std::filesystem::path& file, const std::string& key = kKey, Index horizon = 32) {
  try {
    (void)readHdf5Episodes(file, key, horizon);
  } catch (const E& e) {
    return e.what();
  } catch (const Error& e) {
    ADD_FAILURE() << file << ": the wrong type of error: " << e.what();
    return {};
  }
  ADD_FAILURE() << file << ": no error";
  return {};
}

TEST(Hdf5Episodes, BadFilesGetTypedErrorsNamingTheFileTheDatasetAndTheValue) {
  const auto bad = [](const std::string& name) { return files() / ("bad_" + name + ".hdf5"); };
  EXPECT_THAT(errorOf<ParseError>(bad("not_hdf5")), HasSubstr("bad_not_hdf5.hdf5: not an HDF5 file"));
  EXPECT_THAT(errorOf<ParseError>(bad("no_data")), HasSubstr("bad_no_data.hdf5: no group 'data'"));
  EXPECT_THAT(errorOf<ParseError>(bad("no_demos")), HasSubstr("bad_no_demos.hdf5: data/ holds no demo_<k> group"));
  EXPECT_THAT(errorOf<ParseError>(bad("missing_key")),
              HasSubstr("bad_missing_key.hdf5: data/demo_1/obs has no 'robot0_joint_pos' (it has ['robot0_eef_pos'])"));
  EXPECT_THAT(errorOf<ParseError>(files() / "timed.hdf5", "robot0_gripper_qpos"),
              HasSubstr("timed.hdf5: data/demo_0/obs has no 'robot0_gripper_qpos' (it has ['robot0_eef_pos', "
                        "'robot0_joint_pos', 'timestamp', 'timestamps'])"));
  EXPECT_THAT(errorOf<ParseError>(bad("wrong_rank")),
              HasSubstr("bad_wrong_rank.hdf5: data/demo_2/obs/robot0_joint_pos: shape (26,) is not (samples, dof)"));
  EXPECT_THAT(errorOf<ParseError>(bad("rank_3")),
              HasSubstr("bad_rank_3.hdf5: data/demo_0/obs/robot0_joint_pos: shape (20, 1, 7) is not (samples, dof)"));
  EXPECT_THAT(errorOf<ParseError>(bad("dof_differs")),
              HasSubstr("bad_dof_differs.hdf5: data/demo_1/obs/robot0_joint_pos: shape (23, 6): 6 joints, "
                        "data/demo_0/obs/robot0_joint_pos has 7"));
  EXPECT_THAT(errorOf<ParseError>(bad("one_sample")),
              HasSubstr("bad_one_sample.hdf5: data/demo_1/obs/robot0_joint_pos: 1 sample cannot be resampled to 32 "
                        "waypoints"));
  EXPECT_THAT(errorOf<ParseError>(bad("no_samples")),
              HasSubstr("bad_no_samples.hdf5: data/demo_1/obs/robot0_joint_pos: shape (0, 7) has no samples"));
  EXPECT_THAT(errorOf<ParseError>(bad("strings")),
              HasSubstr("bad_strings.hdf5: data/demo_2/obs/robot0_joint_pos holds strings, expected floats"));
  EXPECT_THAT(errorOf<ParseError>(bad("nonfinite")),
              HasSubstr("bad_nonfinite.hdf5: data/demo_3/obs/robot0_joint_pos: sample 5, joint 2 is nan"));
  EXPECT_THAT(errorOf<ParseError>(bad("repeated_time")),
              HasSubstr("bad_repeated_time.hdf5: data/demo_1/obs/timestamp: time stamps must increase strictly, "
                        "sample 4 has "));
  EXPECT_THAT(errorOf<ParseError>(bad("time_count")),
              HasSubstr("bad_time_count.hdf5: data/demo_0/obs/timestamp: (19,) is 19 time stamps for the 20 samples "
                        "of data/demo_0/obs/robot0_joint_pos"));
  // 2^40 samples declared: refused before anything is allocated.
  EXPECT_THAT(errorOf<InvalidArgument>(bad("huge")),
              AllOf(HasSubstr("bad_huge.hdf5: data/demo_0/obs/robot0_joint_pos: samples = 1099511627776 of 56 bytes"),
                    HasSubstr("bytes of memory")));

  test::ScratchDirectory scratch;
  EXPECT_THAT(errorOf<IoError>(scratch / "absent.hdf5"), HasSubstr("absent.hdf5: no such file"));
  std::filesystem::create_directories(scratch / "replay.zarr");
  EXPECT_THAT(errorOf<ParseError>(scratch / "replay.zarr"),
              AllOf(HasSubstr("replay.zarr: a directory, not an HDF5 file"), HasSubstr("dse.convert_episodes")));
  // The first bytes of an HDF5 file, cut short.
  const std::string bytes = readFile(files() / "timed.hdf5");
  std::ofstream(scratch / "cut.hdf5", std::ios::binary) << bytes.substr(0, 2000);
  EXPECT_THAT(errorOf<ParseError>(scratch / "cut.hdf5"), HasSubstr("cut.hdf5: HDF5 cannot open it ("));

  EXPECT_THAT(errorOf<InvalidArgument>(files() / "timed.hdf5", kKey, 0), HasSubstr("horizon = 0 < 1"));
  EXPECT_THAT(errorOf<InvalidArgument>(files() / "timed.hdf5", "obs/robot0_joint_pos"),
              HasSubstr("key 'obs/robot0_joint_pos' must be one name"));
}

#ifdef DSE_FEWSHOT_TOOL
// dse-fewshot on episode files: demos without time stamps (resampled in phase), a prior with them
// (in time), at the horizon --horizon gives, with the cheapest training it offers.
TEST(DseFewshotTool, LearnsFromHdf5EpisodeFiles) {
  test::ScratchDirectory scratch;
  const auto run = [&](const std::string& args, const std::string& log) {
    const std::string command =
        "'" + std::string(DSE_FEWSHOT_TOOL) + "' " + args + " > '" + (scratch / log).string() + "' 2>&1";
    return std::system(command.c_str());
  };
  const auto file = [](const std::string& name) { return "'" + (files() / name).string() + "'"; };
  const std::string cheap =
      " --steps 100 --few-shot-steps 50 --fine-tune-steps 0 10 --rollouts 4 --inference-steps 4 --cache '' --out '" +
      (scratch / "out").string() + "'";
  ASSERT_EQ(run("--demos " + file("untimed.hdf5") + " --key robot0_joint_pos --prior " + file("timed.hdf5") +
                    " --horizon 16" + cheap,
                "log.txt"),
            0)
      << readFile(scratch / "log.txt");
  const std::string log = readFile(scratch / "log.txt");
  EXPECT_THAT(log, HasSubstr("untimed.hdf5: 5 episodes of 25-45 samples of robot0_joint_pos, resampled in phase to 16 "
                             "waypoints (not every episode has time stamps)"));
  EXPECT_THAT(log, HasSubstr("timed.hdf5: 12 episodes of 20-53 samples of robot0_joint_pos, resampled in time to 16 "
                             "waypoints (every episode has time stamps)"));
  const TrajectoryDataset rollouts = loadTrajectoryDataset(scratch / "out" / "rollouts-dse.npy");
  EXPECT_GE(rollouts.count(), 4);
  EXPECT_EQ(rollouts.horizon(), 16);
  EXPECT_EQ(rollouts.dof(), 7);

  // Nothing fixes the horizon: a clear error before anything trains.
  EXPECT_NE(run("--demos " + file("untimed.hdf5") + " --prior " + file("timed.hdf5") + cheap, "none.txt"), 0);
  EXPECT_THAT(readFile(scratch / "none.txt"), HasSubstr("none fixes the horizon: give --horizon H"));
  // A bad file's error names the file, the dataset and the value; --key reaches every episode file.
  EXPECT_NE(
      run("--demos " + file("bad_nonfinite.hdf5") + " --horizon 16 --prior " + file("timed.hdf5") + cheap, "bad.txt"),
      0);
  EXPECT_THAT(readFile(scratch / "bad.txt"),
              HasSubstr("bad_nonfinite.hdf5: data/demo_3/obs/robot0_joint_pos: sample 5, joint 2 is nan"));
  EXPECT_NE(run("--demos " + file("untimed.hdf5") + " --key robot0_eef_pos --horizon 16 --prior " + file("timed.hdf5") +
                    cheap,
                "key.txt"),
            0);
  EXPECT_THAT(readFile(scratch / "key.txt"), HasSubstr("data/demo_0/obs has no 'robot0_eef_pos' (it has "));
  EXPECT_NE(
      run("--demos " + file("mixed.hdf5") + " --resample-by time --horizon 16 --prior " + file("timed.hdf5") + cheap,
          "time.txt"),
      0);
  EXPECT_THAT(readFile(scratch / "time.txt"), HasSubstr("data/demo_1 has no time stamps"));
}
#endif

}  // namespace
}  // namespace dse
