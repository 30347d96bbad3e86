#pragma once
// Atomic file writes: the bytes go to a temporary file beside the target, are flushed to disk, and
// the temporary is renamed over the target, then the directory is flushed so the rename survives a
// power cut. A reader sees the old file or the whole new one, never a part; a failure leaves the
// old file untouched and removes the temporary. A process killed mid-write leaves the old file and
// a stray "<name>.tmp.<n>" beside it (tests/pipeline/crash_safety_test.cpp kills one at every
// stage, and under a file-size limit that stands in for a full disk).

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <string>
#include <string_view>

#include "dse/error.hpp"
#include "dse/rng.hpp"

namespace dse {

namespace detail {
// The stages of writeFileAtomically, for fault injection in tests.
enum class AtomicWriteStage { kCreated, kWritten, kSynced, kRenamed };
// Called at each stage when set (tests only; a crash-safety test raises SIGKILL from it).
inline void (*atomic_write_hook)(AtomicWriteStage) = nullptr;
inline void atomicWriteReached(AtomicWriteStage stage) {
  if (atomic_write_hook) atomic_write_hook(stage);
}
}  // namespace detail

inline void writeFileAtomically(const std::filesystem::path& path, std::string_view bytes) {
  namespace fs = std::filesystem;
  const fs::path dir = path.has_parent_path() ? path.parent_path() : fs::path(".");
  std::error_code ec;
  if (!fs::is_directory(dir, ec))
    throw IoError(formatMessage(path.string(), ": cannot write, directory ", dir.string(), " does not exist"));
  // A unique name per call: concurrent writers of one target never share a temporary.
  static thread_local Rng names(static_cast<std::uint64_t>(::getpid()) ^ reinterpret_cast<std::uintptr_t>(&ec));
  const fs::path tmp = dir / (path.filename().string() + ".tmp." + std::to_string(names() >> 16));
  const auto fail = [&](const char* what) {
    const int err = errno;
    fs::remove(tmp, ec);
    throw IoError(formatMessage(path.string(), ": ", what, " failed: ", std::strerror(err)));
  };
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) fail("creating the temporary file");
  detail::atomicWriteReached(detail::AtomicWriteStage::kCreated);
  std::size_t written = 0;
  while (written < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + written, bytes.size() - written);
    if (n < 0) {
      if (errno == EINTR) continue;
      ::close(fd);
      fail("writing");
    }
    written += static_cast<std::size_t>(n);
  }
  detail::atomicWriteReached(detail::AtomicWriteStage::kWritten);
  if (::fsync(fd) != 0) {
    ::close(fd);
    fail("flushing");
  }
  if (::close(fd) != 0) fail("closing");
  detail::atomicWriteReached(detail::AtomicWriteStage::kSynced);
  if (std::rename(tmp.c_str(), path.c_str()) != 0) fail("renaming the temporary file");
  detail::atomicWriteReached(detail::AtomicWriteStage::kRenamed);
  // The rename is in the directory's data: flush it too. Some file systems cannot fsync a
  // directory (EINVAL); the file is complete either way, so that is not an error.
  const int dir_fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dir_fd >= 0) {
    const int synced = ::fsync(dir_fd);
    const int err = errno;
    ::close(dir_fd);
    if (synced != 0 && err != EINVAL && err != EROFS)
      throw IoError(
          formatMessage(path.string(), ": flushing directory ", dir.string(), " failed: ", std::strerror(err)));
  }
}

}  // namespace dse
