// Crash safety, proven by fault injection in child processes (tests/fault_writer): a save killed
// at any stage of the atomic write, or at a random moment, or stopped by a full disk, leaves the
// old file intact and readable; a reader never sees a half-written file; two processes training
// one configuration into one model cache leave one valid entry and neither crashes.

#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include "dse/persistence/policy_file.hpp"
#include "dse/pipeline/model_cache.hpp"
#include "dse/rng.hpp"
#include "fault_writer/crash_safety_policy.hpp"

extern char** environ;

namespace {

namespace fs = std::filesystem;
using dse::test::CrashSafetyModel;
using dse::test::crashSafetyPolicy;

fs::path freshDirectory(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("dse_crash_safety_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

pid_t spawnWriter(const std::vector<std::string>& args) {
  std::vector<std::string> all{DSE_FAULT_WRITER};
  all.insert(all.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& a : all) argv.push_back(a.data());
  argv.push_back(nullptr);
  pid_t pid = 0;
  const int rc = ::posix_spawn(&pid, argv[0], nullptr, nullptr, argv.data(), environ);
  EXPECT_EQ(rc, 0) << "posix_spawn " << argv[0];
  return rc == 0 ? pid : -1;
}

int waitFor(pid_t pid) {
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  return status;
}

int runWriter(const std::vector<std::string>& args) { return waitFor(spawnWriter(args)); }

// Stray temporaries ("<name>.tmp.<n>") in a directory.
int strayTemporaries(const fs::path& dir) {
  int n = 0;
  for (const auto& entry : fs::directory_iterator(dir))
    if (entry.path().filename().string().find(".tmp.") != std::string::npos) ++n;
  return n;
}

dse::Vector<float> parametersOf(const fs::path& path) {
  return dse::loadPolicy<CrashSafetyModel>(path).model().parameters();
}

TEST(CrashSafety, ASaveKilledAtEveryStageLeavesTheOldFileOrTheWholeNewOne) {
  const fs::path dir = freshDirectory("stages"), path = dir / "policy.dsepol";
  const dse::Vector<float> old_params = crashSafetyPolicy(1, 64).model().parameters();
  const dse::Vector<float> new_params = crashSafetyPolicy(2, 64).model().parameters();
  ASSERT_NE(old_params, new_params);
  for (const std::string stage : {"created", "written", "synced", "renamed"}) {
    dse::savePolicy(crashSafetyPolicy(1, 64), path);
    for (const auto& entry : fs::directory_iterator(dir))
      if (entry.path() != path) fs::remove(entry.path());
    const int status = runWriter({"save", path.string(), "2", "64", "--kill-at", stage});
    ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL) << stage << ": status " << status;
    EXPECT_EQ(parametersOf(path), stage == "renamed" ? new_params : old_params) << "killed when " << stage;
    // The killed writer leaves its temporary beside the file (until the rename), never in its place.
    EXPECT_EQ(strayTemporaries(dir), stage == "renamed" ? 0 : 1) << stage;
  }
  // Without a kill the same command replaces the file: the kills above are what kept it.
  ASSERT_EQ(runWriter({"save", path.string(), "2", "64"}), 0);
  EXPECT_EQ(parametersOf(path), new_params);
  fs::remove_all(dir);
}

TEST(CrashSafety, ASaveKilledAtRandomMomentsNeverLeavesAPartialFile) {
  // About 1.3 MB per save, killed 0-30 ms after it starts: most kills land inside a write.
  const fs::path dir = freshDirectory("random"), path = dir / "policy.dsepol";
  const dse::Vector<float> a = crashSafetyPolicy(1, 512).model().parameters();
  const dse::Vector<float> b = crashSafetyPolicy(2, 512).model().parameters();
  dse::savePolicy(crashSafetyPolicy(1, 512), path);
  dse::Rng rng(77);
  int killed = 0;
  for (int trial = 0; trial < 12; ++trial) {
    const pid_t pid = spawnWriter({"loop", path.string(), "512", "1000"});
    ASSERT_GT(pid, 0);
    std::this_thread::sleep_for(std::chrono::microseconds(static_cast<long>(30000 * rng.uniform())));
    ::kill(pid, SIGKILL);
    const int status = waitFor(pid);
    killed += WIFSIGNALED(status) ? 1 : 0;
    const dse::Vector<float> now = parametersOf(path);  // throws on a partial file
    EXPECT_TRUE(now == a || now == b) << "trial " << trial;
  }
  EXPECT_EQ(killed, 12);
  fs::remove_all(dir);
}

TEST(CrashSafety, AFullDiskFailsTheSaveWithAnIoErrorAndKeepsTheOldFile) {
  // RLIMIT_FSIZE makes write() fail with EFBIG past the limit, as ENOSPC does on a full disk.
  const fs::path dir = freshDirectory("full"), path = dir / "policy.dsepol";
  dse::savePolicy(crashSafetyPolicy(1, 16), path);
  const dse::Vector<float> old_params = parametersOf(path);
  const int status = runWriter({"save", path.string(), "2", "512", "--file-size-limit", "65536"});
  ASSERT_TRUE(WIFEXITED(status)) << status;
  EXPECT_EQ(WEXITSTATUS(status), 3) << "the writer did not report a dse::Error";
  // Sizes first: Eigen's == on vectors of different sizes is undefined (an assertion in debug).
  const auto same = [](const dse::Vector<float>& a, const dse::Vector<float>& b) {
    return a.size() == b.size() && a == b;
  };
  EXPECT_TRUE(same(parametersOf(path), old_params));
  EXPECT_EQ(strayTemporaries(dir), 0) << "a failed save removes its temporary";
  // The same save without the limit succeeds: the limit is what failed it.
  ASSERT_EQ(runWriter({"save", path.string(), "2", "512"}), 0);
  EXPECT_FALSE(same(parametersOf(path), old_params));
  fs::remove_all(dir);
}

TEST(CrashSafety, AReaderNeverSeesAHalfWrittenFile) {
  const fs::path dir = freshDirectory("reader"), path = dir / "policy.dsepol";
  const dse::Vector<float> a = crashSafetyPolicy(1, 256).model().parameters();
  const dse::Vector<float> b = crashSafetyPolicy(2, 256).model().parameters();
  dse::savePolicy(crashSafetyPolicy(1, 256), path);
  const pid_t pid = spawnWriter({"loop", path.string(), "256", "300"});
  ASSERT_GT(pid, 0);
  int reads = 0, seen_b = 0;
  for (;;) {
    int status = 0;
    const bool done = ::waitpid(pid, &status, WNOHANG) == pid;
    const dse::Vector<float> now = parametersOf(path);
    ASSERT_TRUE(now == a || now == b) << "read " << reads;
    ++reads;
    seen_b += now == b ? 1 : 0;
    if (done) {
      ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << status;
      break;
    }
  }
  EXPECT_GT(reads, 10);
  EXPECT_GT(seen_b, 0) << "the reader never saw the writer's second policy";
  fs::remove_all(dir);
}

TEST(CrashSafety, TwoProcessesTrainingOneEntryLeaveOneValidEntry) {
  const fs::path dir = freshDirectory("cache");
  const pid_t first = spawnWriter({"cache", dir.string(), "5"}), second = spawnWriter({"cache", dir.string(), "5"});
  ASSERT_GT(first, 0);
  ASSERT_GT(second, 0);
  for (const pid_t pid : {first, second}) {
    const int status = waitFor(pid);
    EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << status;
  }
  int policies = 0, configs = 0;
  for (const auto& entry : fs::directory_iterator(dir)) {
    policies += entry.path().extension() == ".dsepol";
    configs += entry.path().extension() == ".config";
  }
  EXPECT_EQ(policies, 1);
  EXPECT_EQ(configs, 1);
  EXPECT_EQ(strayTemporaries(dir), 0);
  dse::ModelCache cache(dir);
  dse::ConfigText config;
  config.add("seed", 5);
  const auto policy =
      cache.getOrTrain<CrashSafetyModel>("entry", config, [&]() -> dse::DiffusionPolicy<CrashSafetyModel> {
        ADD_FAILURE() << "the entry did not load: retraining";
        return crashSafetyPolicy(5, 64);
      });
  EXPECT_EQ(cache.hits(), 1);
  EXPECT_EQ(policy.model().parameters(), crashSafetyPolicy(5, 64).model().parameters());
  fs::remove_all(dir);
}

TEST(CrashSafety, ATrainingThatFailsStoresNothingInTheCache) {
  const fs::path dir = freshDirectory("failed");
  dse::ModelCache cache(dir);
  dse::ConfigText config;
  config.add("seed", 1);
  EXPECT_THROW(
      (void)cache.getOrTrain<CrashSafetyModel>("entry", config,
                                               []() -> dse::DiffusionPolicy<CrashSafetyModel> {
                                                 throw dse::NumericalError("DdpmTrainer: the loss of step 3 is nan");
                                               }),
      dse::NumericalError);
  EXPECT_TRUE(fs::is_empty(dir));
  fs::remove_all(dir);
}

}  // namespace
