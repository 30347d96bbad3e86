#pragma once
// Atomic file writes: the bytes go to a temporary file beside the target, are flushed to disk, and
// the temporary is renamed over the target. A reader sees the old file or the whole new one, never
// a part; a failure leaves the old file untouched and removes the temporary.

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

inline void writeFileAtomically(const std::filesystem::path& path, std::string_view bytes) {
  namespace fs = std::filesystem;
  const fs::path dir = path.has_parent_path() ? path.parent_path() : fs::path(".");
  std::error_code ec;
  if (!fs::is_directory(dir, ec))
    throw IoError(detail::message(path.string(), ": cannot write, directory ", dir.string(),
                                  " does not exist"));
  // A unique name per call: concurrent writers of one target never share a temporary.
  static thread_local Rng names(static_cast<std::uint64_t>(::getpid()) ^
                                reinterpret_cast<std::uintptr_t>(&ec));
  const fs::path tmp = dir / (path.filename().string() + ".tmp." + std::to_string(names() >> 16));
  const auto fail = [&](const char* what) {
    const int err = errno;
    fs::remove(tmp, ec);
    throw IoError(detail::message(path.string(), ": ", what, " failed: ", std::strerror(err)));
  };
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) fail("creating the temporary file");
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
  if (::fsync(fd) != 0) {
    ::close(fd);
    fail("flushing");
  }
  if (::close(fd) != 0) fail("closing");
  if (std::rename(tmp.c_str(), path.c_str()) != 0) fail("renaming the temporary file");
}

}  // namespace dse
