#pragma once
// Checks that an allocation a caller asked for can exist before it is attempted: a request for
// more than the machine has (a count of 10^12 demonstrations) gets a typed InvalidArgument naming
// the request, not std::bad_alloc from deep inside, or an overcommitted allocation that the
// kernel kills the process for later.

#include <cstdint>
#include <limits>
#include <string_view>

#if defined(__unix__) || defined(__APPLE__)
#include <unistd.h>
#endif

#include "dse/batch.hpp"
#include "dse/error.hpp"

namespace dse {

// The bytes of physical memory, or 0 where the platform does not say.
[[nodiscard]] inline std::uint64_t physicalMemoryBytes() {
#if defined(_SC_PHYS_PAGES) && defined(_SC_PAGESIZE)
  const long pages = sysconf(_SC_PHYS_PAGES), page = sysconf(_SC_PAGESIZE);
  if (pages > 0 && page > 0) return static_cast<std::uint64_t>(pages) * static_cast<std::uint64_t>(page);
#endif
  return 0;
}

// InvalidArgument("<who>: <what> = <count> ... need N bytes, more than ...") when count items of
// item_bytes each overflow 64 bits or exceed physical memory (where it is known); count and
// item_bytes must be >= 0.
inline void checkMemoryBudget(std::string_view who, std::string_view what, Index count, Index item_bytes) {
  const auto n = static_cast<std::uint64_t>(count), size = static_cast<std::uint64_t>(item_bytes);
  if (size != 0 && n > std::numeric_limits<std::uint64_t>::max() / size)
    throw InvalidArgument(formatMessage(who, ": ", what, " = ", count, " of ", item_bytes,
                                        " bytes each would need more than 2^64 bytes"));
  const std::uint64_t bytes = n * size, memory = physicalMemoryBytes();
  if (memory != 0 && bytes > memory)
    throw InvalidArgument(formatMessage(who, ": ", what, " = ", count, " of ", item_bytes, " bytes each would need ",
                                        bytes, " bytes, more than this machine's ", memory, " bytes of memory"));
}

}  // namespace dse
