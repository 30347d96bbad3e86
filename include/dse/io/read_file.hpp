#pragma once
// Reads a whole file into memory: the counterpart of writeFileAtomically (dse/io/atomic_file.hpp).

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <string>

#include "dse/error.hpp"

namespace dse {

// The bytes of the regular file at `path`. Throws dse::IoError naming the path and the system's
// reason when it is missing, unreadable or not a regular file. Thread-safe.
[[nodiscard]] inline std::string readFile(const std::filesystem::path& path) {
  const auto fail = [&](const char* what, int err) {
    throw IoError(formatMessage(path.string(), ": ", what, ": ", std::strerror(err)));
  };
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) fail("cannot open", errno);
  struct ::stat info {};
  if (::fstat(fd, &info) != 0) {
    const int err = errno;
    ::close(fd);
    fail("cannot stat", err);
  }
  if (!S_ISREG(info.st_mode)) {
    ::close(fd);
    throw IoError(formatMessage(path.string(), ": cannot read, not a regular file"));
  }
  // The size the file system reports bounds the allocation; a file that grows meanwhile is read whole.
  std::string bytes(static_cast<std::size_t>(info.st_size), '\0');
  std::size_t size = 0;
  char chunk[4096];
  for (;;) {
    const bool spare = size < bytes.size();
    const ssize_t n = spare ? ::read(fd, bytes.data() + size, bytes.size() - size) : ::read(fd, chunk, sizeof chunk);
    if (n < 0) {
      if (errno == EINTR) continue;
      const int err = errno;
      ::close(fd);
      fail("reading failed", err);
    }
    if (n == 0) break;
    if (!spare) bytes.append(chunk, static_cast<std::size_t>(n));
    size += static_cast<std::size_t>(n);
  }
  ::close(fd);
  bytes.resize(size);
  return bytes;
}

}  // namespace dse
