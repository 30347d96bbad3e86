#pragma once
// NumPy .npz archives: a zip file whose members are .npy files, one per named array. np.savez(path,
// a=x, b=y) writes the members "a.npy" and "b.npy"; the keys are the member names without ".npy".
//
// Read: the stored (uncompressed) entries np.savez writes, including the zip64 extra fields NumPy
// always adds and zip64 end records. Everything is validated before use: the end-of-central-
// directory record, each central directory entry against its local header (name, method, sizes,
// CRC-32), that the central directory ends where the end record begins, and the CRC-32 of every
// member's bytes; no read goes past the buffer. Deflate-compressed members (np.savez_compressed)
// are rejected with a ParseError that says to write the archive with np.savez instead.
// Also rejected: encryption, multi-disk archives, members not ending in ".npy", duplicate keys.
//
// Write: stored entries in the order added, fixed timestamps (1980-01-01 00:00) so the same arrays
// always give the same bytes; archives of up to 65535 members and 4 GiB (no zip64 on write).
//
// Functions are reentrant; an NpzArchive is a value type.

#include <cstdint>
#include <filesystem>
#include <limits>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "dse/error.hpp"
#include "dse/io/atomic_file.hpp"
#include "dse/io/crc32.hpp"
#include "dse/io/little_endian.hpp"
#include "dse/io/npy.hpp"
#include "dse/io/read_file.hpp"

namespace dse {

// Named arrays in insertion order.
class NpzArchive {
 public:
  using Member = std::pair<std::string, NpyArray>;

  // Adds `array` as the member "<key>.npy". Throws InvalidArgument for an empty key, a key with a
  // NUL character, or a key already present.
  void add(std::string key, NpyArray array) {
    if (key.empty() || key.find('\0') != std::string::npos)
      throw InvalidArgument(formatMessage("NpzArchive::add: invalid key \"", key, "\""));
    if (contains(key)) throw InvalidArgument(formatMessage("NpzArchive::add: key \"", key, "\" is already present"));
    members_.emplace_back(std::move(key), std::move(array));
  }

  [[nodiscard]] bool contains(std::string_view key) const { return find(key) != nullptr; }

  // The array under `key`, or nullptr.
  [[nodiscard]] const NpyArray* find(std::string_view key) const {
    for (const auto& [name, array] : members_)
      if (name == key) return &array;
    return nullptr;
  }

  // The array under `key`; InvalidArgument naming the keys present if there is none.
  [[nodiscard]] const NpyArray& at(std::string_view key) const {
    if (const NpyArray* array = find(key)) return *array;
    throw InvalidArgument(formatMessage("NpzArchive: no key \"", key, "\" (keys: ", keyList(), ")"));
  }

  [[nodiscard]] std::vector<std::string> keys() const {
    std::vector<std::string> out;
    out.reserve(members_.size());
    for (const auto& member : members_) out.push_back(member.first);
    return out;
  }

  // "a, b, c", for messages.
  [[nodiscard]] std::string keyList() const {
    std::string out;
    for (const auto& member : members_) out += (out.empty() ? "" : ", ") + member.first;
    return out.empty() ? "none" : out;
  }

  [[nodiscard]] const std::vector<Member>& members() const { return members_; }
  [[nodiscard]] std::size_t size() const { return members_.size(); }

 private:
  std::vector<Member> members_;
};

namespace detail {

inline constexpr std::uint32_t kZipLocalHeader = 0x04034b50;
inline constexpr std::uint32_t kZipCentralHeader = 0x02014b50;
inline constexpr std::uint32_t kZipEndRecord = 0x06054b50;
inline constexpr std::uint32_t kZip64EndRecord = 0x06064b50;
inline constexpr std::uint32_t kZip64EndLocator = 0x07064b50;
inline constexpr std::size_t kZipEndRecordSize = 22;
inline constexpr std::uint16_t kZip64ExtraId = 0x0001;
inline constexpr std::uint16_t kZipStored = 0;
inline constexpr std::uint16_t kZipDeflated = 8;
inline constexpr std::uint16_t kZipFlagEncrypted = 0x0001;
inline constexpr std::uint16_t kZipFlagUtf8 = 0x0800;
inline constexpr std::uint16_t kZipDos1980 = (0 << 9) | (1 << 5) | 1;  // 1980-01-01

// Sizes and offset of an entry; a 32-bit field of 0xFFFFFFFF means "in the zip64 extra field".
struct ZipSizes {
  std::uint64_t uncompressed = 0;
  std::uint64_t compressed = 0;
  std::uint64_t offset = 0;
};

// The fields a central-directory entry and a local header share, from flags to the extra-field
// length (after the version field(s), which the caller skips).
struct ZipHeaderFields {
  std::uint16_t flags = 0, method = 0;
  std::uint32_t crc = 0;
  ZipSizes sizes;
  std::uint16_t name_length = 0, extra_length = 0;
};

template <class Reader>
ZipHeaderFields readZipHeaderFields(Reader& in, const char* what) {
  ZipHeaderFields h;
  h.flags = in.template read<std::uint16_t>(what);
  h.method = in.template read<std::uint16_t>(what);
  in.take(4, what);  // time, date
  h.crc = in.template read<std::uint32_t>(what);
  h.sizes.compressed = in.template read<std::uint32_t>(what);
  h.sizes.uncompressed = in.template read<std::uint32_t>(what);
  h.name_length = in.template read<std::uint16_t>(what);
  h.extra_length = in.template read<std::uint16_t>(what);
  return h;
}

// Replaces the saturated fields of `sizes` from the zip64 extra field, in the order the zip
// specification fixes (uncompressed, compressed, offset). A local header's zip64 field holds both
// sizes even when neither is saturated (as Python's zipfile writes it), so `local` reads both.
inline void applyZip64Extra(std::string_view extra, ZipSizes& sizes, bool local, std::string_view source,
                            std::size_t extra_offset, std::string_view member) {
  ByteReader in(extra, source);
  while (in.remaining() > 0) {
    if (in.remaining() < 4)
      throw ParseError(formatMessage(source, ": byte ", extra_offset + in.offset(), ": member '", member,
                                     "' has a truncated extra field"));
    const auto id = in.read<std::uint16_t>("an extra field id");
    const auto length = in.read<std::uint16_t>("an extra field length");
    if (length > in.remaining())
      throw ParseError(formatMessage(source, ": byte ", extra_offset + in.offset(), ": member '", member,
                                     "' has an extra field longer than its extra area"));
    const std::string_view body = in.take(length, "an extra field");
    if (id != kZip64ExtraId) continue;
    ByteReader field(body, source);
    const auto next = [&](std::uint64_t& value, bool saturated) {
      if (!saturated) return;
      if (field.remaining() < 8)
        throw ParseError(formatMessage(source, ": byte ", extra_offset + in.offset() - length + field.offset(),
                                       ": member '", member, "' has a zip64 extra field too short for its sizes"));
      value = field.read<std::uint64_t>("a zip64 size");
    };
    next(sizes.uncompressed, local || sizes.uncompressed == 0xFFFFFFFFu);
    next(sizes.compressed, local || sizes.compressed == 0xFFFFFFFFu);
    next(sizes.offset, !local && sizes.offset == 0xFFFFFFFFu);
  }
}

struct ZipDirectory {
  std::uint64_t entries = 0;
  std::uint64_t size = 0;
  std::uint64_t offset = 0;
  std::uint64_t end = 0;  // where the central directory must end: the first end record
};

inline ZipDirectory findZipDirectory(std::string_view bytes, std::string_view source) {
  if (bytes.size() < kZipEndRecordSize)
    throw ParseError(formatMessage(source, ": not a zip archive (", bytes.size(), " bytes, too short; truncated?)"));
  // The end record is the last 22 bytes plus a comment of at most 65535 bytes.
  const std::size_t last = bytes.size() - kZipEndRecordSize;
  const std::size_t first = last > 65535 ? last - 65535 : 0;
  for (std::size_t at = last + 1; at-- > first;) {
    if (loadLittleEndian<std::uint32_t>(bytes.data() + at) != kZipEndRecord) continue;
    if (at + kZipEndRecordSize + loadLittleEndian<std::uint16_t>(bytes.data() + at + 20) != bytes.size()) continue;
    ByteReader in(bytes, source, at + 4);
    const auto disk = in.read<std::uint16_t>("the end record");
    const auto directory_disk = in.read<std::uint16_t>("the end record");
    const auto disk_entries = in.read<std::uint16_t>("the end record");
    ZipDirectory dir;
    dir.entries = in.read<std::uint16_t>("the end record");
    dir.size = in.read<std::uint32_t>("the end record");
    dir.offset = in.read<std::uint32_t>("the end record");
    dir.end = at;
    if (disk != 0 || directory_disk != 0 || disk_entries != dir.entries)
      throw ParseError(formatMessage(source, ": byte ", at, ": multi-disk zip archives are not supported"));
    const bool zip64 = dir.entries == 0xFFFF || dir.size == 0xFFFFFFFFu || dir.offset == 0xFFFFFFFFu;
    if (at >= 20 && loadLittleEndian<std::uint32_t>(bytes.data() + at - 20) == kZip64EndLocator) {
      ByteReader locator(bytes, source, at - 16);
      if (locator.read<std::uint32_t>("the zip64 locator") != 0)
        throw ParseError(formatMessage(source, ": byte ", at - 16, ": multi-disk zip archives are not supported"));
      const auto record_at = locator.read<std::uint64_t>("the zip64 locator");
      if (record_at > at - 20 || at - 20 - record_at < 56)
        throw ParseError(formatMessage(source, ": byte ", at - 12, ": zip64 end record offset ", record_at,
                                       " is outside the archive"));
      ByteReader record(bytes, source, record_at);
      if (record.read<std::uint32_t>("the zip64 end record") != kZip64EndRecord)
        throw ParseError(formatMessage(source, ": byte ", record_at, ": no zip64 end record where the locator points"));
      record.take(8 + 2 + 2, "the zip64 end record");  // record size, versions
      const auto disk64 = record.read<std::uint32_t>("the zip64 end record");
      const auto directory_disk64 = record.read<std::uint32_t>("the zip64 end record");
      const auto disk_entries64 = record.read<std::uint64_t>("the zip64 end record");
      dir.entries = record.read<std::uint64_t>("the zip64 end record");
      dir.size = record.read<std::uint64_t>("the zip64 end record");
      dir.offset = record.read<std::uint64_t>("the zip64 end record");
      dir.end = record_at;
      if (disk64 != 0 || directory_disk64 != 0 || disk_entries64 != dir.entries)
        throw ParseError(formatMessage(source, ": byte ", record_at, ": multi-disk zip archives are not supported"));
    } else if (zip64) {
      throw ParseError(
          formatMessage(source, ": byte ", at, ": the end record needs a zip64 locator, none precedes it"));
    }
    if (dir.offset > dir.end || dir.size != dir.end - dir.offset)
      throw ParseError(formatMessage(source, ": byte ", at, ": the central directory (offset ", dir.offset, ", ",
                                     dir.size, " bytes) does not end where the end record begins (byte ", dir.end,
                                     "); truncated or corrupt archive"));
    return dir;
  }
  throw ParseError(formatMessage(source, ": not a zip archive, or truncated: no end-of-central-directory record"));
}

}  // namespace detail

// Parses the bytes of an .npz file; `source` names them in messages. Throws ParseError for a
// malformed or truncated zip, a CRC-32 mismatch, a compressed member or a malformed .npy member
// (the message names the member: "source:key.npy").
[[nodiscard]] inline NpzArchive parseNpz(std::string_view bytes, std::string_view source = "<memory>") {
  using namespace detail;
  const ZipDirectory dir = findZipDirectory(bytes, source);
  NpzArchive archive;
  ByteReader central(bytes.substr(0, dir.end), source, dir.offset);
  for (std::uint64_t e = 0; e < dir.entries; ++e) {
    const std::size_t entry_at = central.offset();
    if (central.read<std::uint32_t>("a central directory entry") != kZipCentralHeader)
      throw ParseError(formatMessage(source, ": byte ", entry_at, ": central directory entry ", e, " of ", dir.entries,
                                     " has a wrong signature"));
    central.take(4, "a central directory entry");  // versions made by / needed
    const ZipHeaderFields entry = readZipHeaderFields(central, "a central directory entry");
    const auto flags = entry.flags, method = entry.method;
    const auto crc = entry.crc;
    ZipSizes sizes = entry.sizes;
    const auto name_length = entry.name_length, extra_length = entry.extra_length;
    const auto comment_length = central.read<std::uint16_t>("a central directory entry");
    const auto disk = central.read<std::uint16_t>("a central directory entry");
    central.take(6, "a central directory entry");  // attributes
    sizes.offset = central.read<std::uint32_t>("a central directory entry");
    const std::string_view name = central.take(name_length, "a member name");
    const std::size_t extra_at = central.offset();
    applyZip64Extra(central.take(extra_length, "an extra field"), sizes, false, source, extra_at, name);
    central.take(comment_length, "a member comment");

    const auto fail = [&](std::size_t at, const auto&... what) {
      throw ParseError(formatMessage(source, ": byte ", at, ": member '", name, "' ", what...));
    };
    if (disk != 0 && disk != 0xFFFF) fail(entry_at, "starts on disk ", disk, "; multi-disk archives are not supported");
    if (flags & kZipFlagEncrypted) fail(entry_at, "is encrypted, which is not supported");
    if (method == kZipDeflated)
      fail(entry_at,
           "is deflate-compressed (np.savez_compressed); dse reads uncompressed archives, "
           "write it with np.savez");
    if (method != kZipStored)
      fail(entry_at, "uses compression method ", method, "; only stored (np.savez) is supported");
    if (sizes.compressed != sizes.uncompressed)
      fail(entry_at, "is stored uncompressed but its sizes differ (", sizes.compressed, " vs ", sizes.uncompressed,
           ")");
    if (name.size() <= 4 || name.substr(name.size() - 4) != ".npy") fail(entry_at, "is not a .npy array");
    if (name.find('\0') != std::string_view::npos) fail(entry_at, "has a NUL character in its name");
    if (sizes.offset >= dir.offset) fail(entry_at, "has its local header at ", sizes.offset, ", past the member data");

    // The local header must agree with the central directory; its data must end before it.
    ByteReader local(bytes.substr(0, dir.offset), source, sizes.offset);
    if (local.read<std::uint32_t>("a local header") != kZipLocalHeader) fail(sizes.offset, "has no local header there");
    local.take(2, "a local header");  // version needed
    const ZipHeaderFields header = readZipHeaderFields(local, "a local header");
    const auto local_flags = header.flags, local_method = header.method;
    const auto local_crc = header.crc;
    ZipSizes local_sizes = header.sizes;
    const auto local_name_length = header.name_length, local_extra_length = header.extra_length;
    if (local.take(local_name_length, "a local member name") != name)
      fail(sizes.offset, "has a different name in its local header");
    const std::size_t local_extra_at = local.offset();
    applyZip64Extra(local.take(local_extra_length, "a local extra field"), local_sizes, true, source, local_extra_at,
                    name);
    if (local_method != method) fail(sizes.offset, "has a different method in its local header");
    // With bit 3 set the local header leaves CRC and sizes to a data descriptor after the data.
    if (!(local_flags & 0x0008) && (local_crc != crc || local_sizes.compressed != sizes.compressed ||
                                    local_sizes.uncompressed != sizes.uncompressed))
      fail(sizes.offset, "has a local header whose CRC-32 or sizes differ from the central directory");
    const std::size_t data_at = local.offset();
    if (sizes.compressed > local.remaining())
      fail(data_at, "claims ", sizes.compressed, " bytes of data, only ", local.remaining(),
           " remain before the central directory (truncated?)");
    const std::string_view data = local.take(static_cast<std::size_t>(sizes.compressed), "member data");
    if (const std::uint32_t actual = crc32(data); actual != crc)
      fail(data_at, "fails its CRC-32 check (stored 0x", std::hex, crc, ", computed 0x", actual, "): corrupt archive");

    std::string key(name.substr(0, name.size() - 4));
    if (archive.contains(key)) fail(entry_at, "appears twice");
    archive.add(std::move(key), parseNpy(data, formatMessage(source, ":", name)));
  }
  if (central.offset() != dir.end)
    throw ParseError(formatMessage(source, ": byte ", central.offset(), ": ", dir.end - central.offset(),
                                   " stray bytes after the last central directory entry"));
  return archive;
}

// The bytes of `archive` as an .npz of stored entries. Throws InvalidArgument past 65535 members
// or 4 GiB, which need zip64, or for a string that serializeNpy rejects.
[[nodiscard]] inline std::string serializeNpz(const NpzArchive& archive) {
  using namespace detail;
  const auto limit = [](std::uint64_t value, const char* what) {
    if (value >= 0xFFFFFFFFu)
      throw InvalidArgument(formatMessage("serializeNpz: ", what, " exceeds 4 GiB, which needs zip64 (not written)"));
    return static_cast<std::uint32_t>(value);
  };
  if (archive.size() >= 0xFFFF)
    throw InvalidArgument(formatMessage("serializeNpz: ", archive.size(), " members need zip64 (not written)"));
  struct Entry {
    std::string name;
    std::uint16_t flags;
    std::uint32_t crc, size, offset;
  };
  std::vector<Entry> entries;
  std::string out;
  for (const auto& [key, array] : archive.members()) {
    const std::string data = serializeNpy(array);
    Entry entry{key + ".npy", 0, crc32(data), limit(data.size(), "a member"), limit(out.size(), "the archive")};
    for (const char c : entry.name)
      if (static_cast<unsigned char>(c) >= 0x80) entry.flags = kZipFlagUtf8;
    if (entry.name.size() > 0xFFFF) throw InvalidArgument(formatMessage("serializeNpz: key \"", key, "\" is too long"));
    appendLittleEndian(out, kZipLocalHeader);
    appendLittleEndian(out, std::uint16_t{20});  // version needed: 2.0
    appendLittleEndian(out, entry.flags);
    appendLittleEndian(out, kZipStored);
    appendLittleEndian(out, std::uint16_t{0});  // time 00:00
    appendLittleEndian(out, kZipDos1980);
    appendLittleEndian(out, entry.crc);
    appendLittleEndian(out, entry.size);
    appendLittleEndian(out, entry.size);
    appendLittleEndian(out, static_cast<std::uint16_t>(entry.name.size()));
    appendLittleEndian(out, std::uint16_t{0});  // no extra field
    out += entry.name;
    out += data;
    entries.push_back(std::move(entry));
  }
  const std::uint32_t directory_at = limit(out.size(), "the archive");
  for (const Entry& entry : entries) {
    appendLittleEndian(out, kZipCentralHeader);
    appendLittleEndian(out, std::uint16_t{(3 << 8) | 20});  // made by: Unix, zip 2.0
    appendLittleEndian(out, std::uint16_t{20});
    appendLittleEndian(out, entry.flags);
    appendLittleEndian(out, kZipStored);
    appendLittleEndian(out, std::uint16_t{0});
    appendLittleEndian(out, kZipDos1980);
    appendLittleEndian(out, entry.crc);
    appendLittleEndian(out, entry.size);
    appendLittleEndian(out, entry.size);
    appendLittleEndian(out, static_cast<std::uint16_t>(entry.name.size()));
    appendLittleEndian(out, std::uint16_t{0});            // extra
    appendLittleEndian(out, std::uint16_t{0});            // comment
    appendLittleEndian(out, std::uint16_t{0});            // disk
    appendLittleEndian(out, std::uint16_t{0});            // internal attributes
    appendLittleEndian(out, std::uint32_t{0644u << 16});  // external: a regular file, rw-r--r--
    appendLittleEndian(out, entry.offset);
    out += entry.name;
  }
  const std::uint32_t directory_size = limit(out.size() - directory_at, "the central directory");
  limit(out.size(), "the archive");
  appendLittleEndian(out, kZipEndRecord);
  appendLittleEndian(out, std::uint16_t{0});
  appendLittleEndian(out, std::uint16_t{0});
  appendLittleEndian(out, static_cast<std::uint16_t>(entries.size()));
  appendLittleEndian(out, static_cast<std::uint16_t>(entries.size()));
  appendLittleEndian(out, directory_size);
  appendLittleEndian(out, directory_at);
  appendLittleEndian(out, std::uint16_t{0});  // no comment
  return out;
}

// Reads an .npz file: IoError if it cannot be read, ParseError (naming the path) if malformed.
[[nodiscard]] inline NpzArchive readNpz(const std::filesystem::path& path) {
  return parseNpz(readFile(path), path.string());
}

// Writes `archive` atomically (dse/io/atomic_file.hpp): IoError if the file cannot be written.
inline void writeNpz(const std::filesystem::path& path, const NpzArchive& archive) {
  writeFileAtomically(path, serializeNpz(archive));
}

}  // namespace dse
