// A child process for the crash-safety tests (tests/pipeline/crash_safety_test.cpp): it saves
// policies the way the library does, and can be killed at a chosen stage of the atomic write, be
// held under a file-size limit (a full disk), save in a loop for a concurrent reader, or train an
// entry into a model cache that another process trains at the same time.
//
//   fault_writer save  PATH SEED WIDTH [--kill-at created|written|synced|renamed] [--file-size-limit BYTES]
//   fault_writer loop  PATH WIDTH COUNT        saves seeds 1, 2, 1, 2, ... COUNT times
//   fault_writer cache DIR SEED                ModelCache::getOrTrain of one configuration
//
// Exit status: 0 done, 2 bad usage, 3 a dse::Error (its message on stderr).

#include <signal.h>
#include <sys/resource.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <iostream>
#include <string>
#include <string_view>
#include <thread>

#include "crash_safety_policy.hpp"
#include "dse/error.hpp"
#include "dse/io/atomic_file.hpp"
#include "dse/persistence/policy_file.hpp"
#include "dse/pipeline/model_cache.hpp"

namespace {

dse::detail::AtomicWriteStage kill_stage{};

void killAtStage(dse::detail::AtomicWriteStage stage) {
  if (stage == kill_stage) ::raise(SIGKILL);
}

int usage() {
  std::cerr << "usage: fault_writer save PATH SEED WIDTH [--kill-at created|written|synced|renamed] "
               "[--file-size-limit BYTES]\n"
               "       fault_writer loop PATH WIDTH COUNT\n"
               "       fault_writer cache DIR SEED\n";
  return 2;
}

int save(int argc, char** argv) {
  if (argc < 5) return usage();
  const std::string path = argv[2];
  const auto seed = std::stoull(argv[3]);
  const auto width = std::stol(argv[4]);
  for (int i = 5; i < argc; i += 2) {
    if (i + 1 >= argc) return usage();
    const std::string_view option = argv[i], value = argv[i + 1];
    if (option == "--kill-at") {
      using Stage = dse::detail::AtomicWriteStage;
      if (value == "created")
        kill_stage = Stage::kCreated;
      else if (value == "written")
        kill_stage = Stage::kWritten;
      else if (value == "synced")
        kill_stage = Stage::kSynced;
      else if (value == "renamed")
        kill_stage = Stage::kRenamed;
      else
        return usage();
      dse::detail::atomic_write_hook = killAtStage;
    } else if (option == "--file-size-limit") {
      ::signal(SIGXFSZ, SIG_IGN);  // write() then fails with EFBIG, as on a full disk with ENOSPC
      const rlimit limit{std::stoul(argv[i + 1]), std::stoul(argv[i + 1])};
      if (::setrlimit(RLIMIT_FSIZE, &limit) != 0) return usage();
    } else {
      return usage();
    }
  }
  dse::savePolicy(dse::test::crashSafetyPolicy(seed, width), path);
  return 0;
}

int loop(int argc, char** argv) {
  if (argc != 5) return usage();
  const std::string path = argv[2];
  const auto width = std::stol(argv[3]);
  const auto a = dse::test::crashSafetyPolicy(1, width), b = dse::test::crashSafetyPolicy(2, width);
  for (long i = 0, count = std::stol(argv[4]); i < count; ++i) dse::savePolicy(i % 2 ? b : a, path);
  return 0;
}

int cache(int argc, char** argv) {
  if (argc != 4) return usage();
  const auto seed = std::stoull(argv[3]);
  dse::ModelCache cache(argv[2], &std::cout);
  dse::ConfigText config;
  config.add("seed", seed);
  (void)cache.getOrTrain<dse::test::CrashSafetyModel>("entry", config, [&] {
    // Long enough that both processes are training when the first one stores its entry.
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    return dse::test::crashSafetyPolicy(seed, 64);
  });
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) return usage();
  const std::string_view command = argv[1];
  try {
    if (command == "save") return save(argc, argv);
    if (command == "loop") return loop(argc, argv);
    if (command == "cache") return cache(argc, argv);
    return usage();
  } catch (const dse::Error& e) {
    std::cerr << e.what() << "\n";
    return 3;
  } catch (const std::exception& e) {  // std::stoul on a bad number
    std::cerr << e.what() << "\n";
    return 2;
  }
}
