#pragma once
// The readers of outside data that need only dse::core (.npy, .npz, CSV), as the fuzzers
// (tests/fuzz/*_fuzzer.cpp) and the replay tests (tests/fuzz/replay/) both run them.
// Each reader takes arbitrary bytes and returns, whether they parse or not: a dse::Error is the
// expected answer to bad input and is swallowed; any other exception, a crash or a sanitizer report
// is a finding. Findings of a property the harness checks itself throw dse::fuzz::Finding.

#include <cstdint>
#include <stdexcept>
#include <string>
#include <string_view>

#include "dse/data/trajectory_dataset.hpp"
#include "dse/error.hpp"
#include "dse/io/crc32.hpp"
#include "dse/io/csv.hpp"
#include "dse/io/little_endian.hpp"
#include "dse/io/npy.hpp"
#include "dse/io/npz.hpp"
#include "dse/persistence/trajectory_dataset_file.hpp"

namespace dse::fuzz {

// A property of the reader's output that does not hold; deliberately not a dse::Error.
struct Finding : std::logic_error {
  using std::logic_error::logic_error;
};

// Runs f(), taking a dse::Error as the reader's answer.
template <class F>
void attempt(F&& f) {
  try {
    f();
  } catch (const Error&) {
  }
}

// What readNpyBatch and the pipeline do with a parsed array: the conversions to a batch.
inline void toBatches(const NpyArray& array) {
  if (array.dtype() == NpyDtype::kUnicode) return;
  attempt([&] {
    const Batch<double> wide = array.toBatch<double>();
    const Batch<float> narrow = array.toBatch<float>();
    if (wide.size() != array.size() || narrow.size() != array.size())
      throw Finding("toBatch: " + std::to_string(wide.size()) + " values for an array of " +
                    std::to_string(array.size()));
  });
}

// parseNpy, the batch conversions, and the same bytes as a trajectory dataset file.
inline void readNpy(std::string_view bytes) {
  attempt([&] {
    toBatches(parseNpy(bytes, "fuzz.npy"));
    (void)parseTrajectoryDataset(bytes, "fuzz.npy");
  });
}

// Writes `value` little-endian over out[at, at + 4).
inline void storeLittleEndian32(std::string& out, std::size_t at, std::uint32_t value) {
  for (std::size_t i = 0; i < 4; ++i) out[at + i] = static_cast<char>((value >> (8 * i)) & 0xFFu);
}

// `bytes` with the CRC-32 of each member that a central directory entry and its local header
// locate (32-bit sizes) written into both: without it almost every mutation of a member's bytes
// would stop at its checksum, before the .npy and dataset checks.
inline std::string withZipChecksums(std::string_view bytes) {
  std::string out(bytes);
  const auto u16 = [&](std::size_t at) -> std::size_t { return loadLittleEndian<std::uint16_t>(out.data() + at); };
  const auto u32 = [&](std::size_t at) -> std::size_t { return loadLittleEndian<std::uint32_t>(out.data() + at); };
  constexpr std::string_view kCentral("PK\x01\x02", 4), kLocal("PK\x03\x04", 4);
  for (std::size_t at = out.find(kCentral); at != std::string::npos && out.size() - at >= 46;
       at = out.find(kCentral, at + 4)) {
    const std::size_t local = u32(at + 42), size = u32(at + 20);
    if (local > out.size() || out.size() - local < 30 || std::string_view(out).substr(local, 4) != kLocal) continue;
    const std::size_t data = local + 30 + u16(local + 26) + u16(local + 28);
    if (data > out.size() || out.size() - data < size) continue;
    const std::uint32_t crc = crc32(std::string_view(out).substr(data, size));
    storeLittleEndian32(out, at + 16, crc);
    storeLittleEndian32(out, local + 14, crc);
  }
  return out;
}

// parseNpz, every member's conversions, and the archive as a trajectory dataset file; on the bytes
// as given and with the members' checksums made to match.
inline void readNpz(std::string_view bytes) {
  const auto read = [](std::string_view archive_bytes) {
    attempt([&] {
      const NpzArchive archive = parseNpz(archive_bytes, "fuzz.npz");
      for (const auto& member : archive.members()) toBatches(member.second);
      (void)parseTrajectoryDataset(archive_bytes, "fuzz.npz");
    });
  };
  read(bytes);
  if (const std::string fixed = withZipChecksums(bytes); fixed != bytes) read(fixed);
}

// parseTrajectoryCsv, and the text as a trajectory dataset file.
inline void readCsv(std::string_view text) {
  attempt([&] {
    const TrajectoryCsv table = parseTrajectoryCsv(text, "fuzz.csv");
    if (table.horizon < 1 || table.count() < 1 || table.dof() * table.horizon != table.trajectories.cols())
      throw Finding("parseTrajectoryCsv: inconsistent table");
    (void)parseTrajectoryDataset(text, "fuzz.csv");
  });
}

}  // namespace dse::fuzz
