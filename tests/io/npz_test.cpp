#include "dse/io/npz.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <bit>
#include <cstring>
#include <set>
#include <string>

#include "data/test_files.hpp"
#include "dse/io/little_endian.hpp"
#include "dse/rng.hpp"

namespace dse {
namespace {

using test::fixture;
using test::ramp;
using ::testing::ElementsAre;
using ::testing::HasSubstr;

std::string parseError(const std::string& bytes) {
  try {
    (void)parseNpz(bytes, "test.npz");
  } catch (const ParseError& e) {
    return e.what();
  }
  ADD_FAILURE() << "no ParseError";
  return {};
}

void replaceAll(std::string& bytes, const std::string& from, const std::string& to) {
  ASSERT_EQ(from.size(), to.size());
  for (std::size_t at = bytes.find(from); at != std::string::npos; at = bytes.find(from, at + 1))
    bytes.replace(at, from.size(), to);
}

void store32(std::string& bytes, std::size_t at, std::uint32_t value) {
  for (int i = 0; i < 4; ++i) bytes[at + static_cast<std::size_t>(i)] = static_cast<char>((value >> (8 * i)) & 0xFF);
}

NpzArchive sampleArchive() {
  Rng rng(3);
  std::vector<double> doubles(2 * 3 * 4);
  for (auto& v : doubles) v = std::bit_cast<double>(rng());
  std::vector<float> floats(5);
  for (auto& v : floats) v = std::bit_cast<float>(static_cast<std::uint32_t>(rng()));
  NpzArchive archive;
  archive.add("trajectories", NpyArray({2, 3, 4}, doubles));
  archive.add("weights", NpyArray({5}, floats));
  archive.add("robot", NpyArray::string("fr3"));
  archive.add("dt", NpyArray::scalar(0.05));
  return archive;
}

TEST(Npz, ReadsNumPySavez) {
  const NpzArchive archive = readNpz(fixture("dataset.npz"));
  EXPECT_THAT(archive.keys(), ElementsAre("trajectories", "robot", "skill", "dt", "joint_names", "note"));
  const NpyArray& t = archive.at("trajectories");
  EXPECT_EQ(t.shape(), (NpyArray::Shape{2, 3, 4}));
  for (std::size_t i = 0; i < 24; ++i) EXPECT_EQ(t.values<double>()[i], ramp(static_cast<long>(i)));
  EXPECT_EQ(archive.at("robot").values<std::string>(), std::vector<std::string>{"fr3"});
  EXPECT_EQ(archive.at("robot").rank(), 0);
  EXPECT_EQ(archive.at("dt").values<double>(), std::vector<double>{0.05});
  EXPECT_THAT(archive.at("joint_names").values<std::string>(), ElementsAre("joint_a", "joint_b", "joint_c", "joint_d"));
  EXPECT_EQ(archive.at("note").values<std::string>()[0], "Größe ✓");
  EXPECT_EQ(archive.find("missing"), nullptr);
  try {
    (void)archive.at("missing");
    FAIL() << "no InvalidArgument";
  } catch (const InvalidArgument& e) {
    EXPECT_THAT(e.what(), HasSubstr("no key \"missing\" (keys: trajectories, robot, skill, dt, joint_names, note)"));
  }
}

TEST(Npz, CompressedMemberSaysToUseSavez) {
  try {
    (void)readNpz(fixture("dataset_compressed.npz"));
    FAIL() << "no ParseError";
  } catch (const ParseError& e) {
    EXPECT_THAT(e.what(), HasSubstr("dataset_compressed.npz"));
    EXPECT_THAT(e.what(), HasSubstr("member 'trajectories.npy' is deflate-compressed (np.savez_compressed)"));
    EXPECT_THAT(e.what(), HasSubstr("write it with np.savez"));
  }
}

TEST(Npz, RoundTripIsBitExactAndKeepsOrder) {
  const NpzArchive a = sampleArchive();
  test::ScratchDirectory dir;
  writeNpz(dir / "a.npz", a);
  const NpzArchive b = readNpz(dir / "a.npz");
  EXPECT_EQ(b.keys(), a.keys());
  for (const auto& [key, array] : a.members()) {
    const NpyArray& other = b.at(key);
    EXPECT_EQ(other.shape(), array.shape()) << key;
    ASSERT_EQ(other.dtype(), array.dtype()) << key;
    EXPECT_EQ(serializeNpy(other), serializeNpy(array)) << key;  // the same bytes: bit-exact values
  }
  const auto& doubles = b.at("trajectories").values<double>();
  EXPECT_EQ(std::memcmp(doubles.data(), a.at("trajectories").values<double>().data(), 24 * sizeof(double)), 0);
  // Fixed timestamps: writing is deterministic.
  EXPECT_EQ(serializeNpz(a), serializeNpz(b));
  EXPECT_EQ(parseNpz(serializeNpz(NpzArchive{})).size(), 0u);
}

TEST(Npz, AddRejectsBadKeys) {
  NpzArchive archive;
  archive.add("a", NpyArray::scalar(1.0));
  EXPECT_THROW(archive.add("a", NpyArray::scalar(2.0)), InvalidArgument);
  EXPECT_THROW(archive.add("", NpyArray::scalar(2.0)), InvalidArgument);
  EXPECT_THROW(archive.add(std::string("b\0", 2), NpyArray::scalar(2.0)), InvalidArgument);
  EXPECT_EQ(archive.size(), 1u);
}

TEST(Npz, TruncatedArchiveIsAParseError) {
  const std::string bytes = readFile(fixture("dataset.npz"));
  for (std::size_t n = 0; n < bytes.size(); ++n) EXPECT_THROW((void)parseNpz(bytes.substr(0, n)), ParseError) << n;
  EXPECT_THAT(parseError(bytes.substr(0, bytes.size() - 1)), HasSubstr("no end-of-central-directory record"));
  EXPECT_THAT(parseError(bytes.substr(0, 10)), HasSubstr("too short"));
  // Cut in the middle of the data, with the end records kept: the directory now overlaps nothing.
  const std::string tail = bytes.substr(bytes.size() - 22);
  EXPECT_THAT(parseError(bytes.substr(0, 500) + tail), HasSubstr("does not end where the end record begins"));
}

TEST(Npz, CrcMismatchIsAParseError) {
  std::string bytes = readFile(fixture("dataset.npz"));
  const std::size_t data = bytes.find("\x93NUMPY");  // the first member's data
  ASSERT_NE(data, std::string::npos);
  bytes[data + 200] = static_cast<char>(bytes[data + 200] ^ 1);
  EXPECT_THAT(parseError(bytes), HasSubstr("member 'trajectories.npy' fails its CRC-32 check (stored 0xf579c756"));
}

TEST(Npz, EveryOneByteCorruptionIsCaughtUnlessInAFieldDseIgnores) {
  const std::string bytes = serializeNpz(sampleArchive());
  const NpzArchive original = parseNpz(bytes);
  // The fields dse does not interpret: versions, flag bits other than 0 (encryption) and 3 (data
  // descriptor; flipping 0x10 never touches those), time and date, file attributes.
  std::set<std::size_t> ignored;
  const auto ignore = [&](std::size_t from, std::size_t to) {
    for (std::size_t i = from; i < to; ++i) ignored.insert(i);
  };
  for (std::size_t at = bytes.find("PK\x03\x04"); at != std::string::npos; at = bytes.find("PK\x03\x04", at + 1))
    ignore(at + 4, at + 8), ignore(at + 10, at + 14);
  for (std::size_t at = bytes.find("PK\x01\x02"); at != std::string::npos; at = bytes.find("PK\x01\x02", at + 1))
    ignore(at + 4, at + 10), ignore(at + 12, at + 16), ignore(at + 36, at + 42);
  ASSERT_EQ(ignored.size(), 4u * 24u);
  for (std::size_t i = 0; i < bytes.size(); ++i) {
    std::string changed = bytes;
    changed[i] = static_cast<char>(changed[i] ^ 0x10);
    if (!ignored.count(i)) {
      EXPECT_THROW((void)parseNpz(changed), ParseError) << "byte " << i;
      continue;
    }
    const NpzArchive a = parseNpz(changed);
    ASSERT_EQ(a.keys(), original.keys()) << "byte " << i;
    for (const auto& key : a.keys()) EXPECT_EQ(serializeNpy(a.at(key)), serializeNpy(original.at(key))) << i;
  }
}

TEST(Npz, ValidatesMembersAgainstTheCentralDirectory) {
  const std::string good = serializeNpz(sampleArchive());
  std::string bytes = good;
  replaceAll(bytes, "weights.npy", "weights.txt");
  EXPECT_THAT(parseError(bytes), HasSubstr("member 'weights.txt' is not a .npy array"));

  bytes = good;
  replaceAll(bytes, "robot", "rebot");
  EXPECT_NO_THROW((void)parseNpz(bytes));
  bytes = good;
  bytes.replace(bytes.find("robot.npy"), 5, "rebot");  // only the local header's name
  EXPECT_THAT(parseError(bytes), HasSubstr("member 'robot.npy' has a different name in its local header"));

  // Duplicate keys: two members named "a.npy".
  NpzArchive two;
  two.add("a", NpyArray::scalar(1.0));
  two.add("b", NpyArray::scalar(2.0));
  bytes = serializeNpz(two);
  replaceAll(bytes, "b.npy", "a.npy");
  EXPECT_THAT(parseError(bytes), HasSubstr("member 'a.npy' appears twice"));

  // The encryption flag, and an unknown method, in the central directory.
  const std::size_t central = good.find("PK\x01\x02");
  bytes = good;
  bytes[central + 8] = 1;
  EXPECT_THAT(parseError(bytes), HasSubstr("is encrypted"));
  bytes = good;
  bytes[central + 10] = 12;  // bzip2
  EXPECT_THAT(parseError(bytes), HasSubstr("uses compression method 12"));
  // A local header that disagrees about the CRC.
  bytes = good;
  bytes[14] = static_cast<char>(bytes[14] ^ 1);
  EXPECT_THAT(parseError(bytes), HasSubstr("local header whose CRC-32 or sizes differ"));
  // A central entry pointing past the data.
  bytes = good;
  store32(bytes, central + 42, static_cast<std::uint32_t>(central));
  EXPECT_THAT(parseError(bytes), HasSubstr("past the member data"));
  // A member whose declared size runs into the central directory.
  bytes = good;
  store32(bytes, central + 20, 100000);
  store32(bytes, central + 24, 100000);
  EXPECT_THROW((void)parseNpz(bytes), ParseError);
}

TEST(Npz, ReadsDataDescriptorsAndZip64EndRecords) {
  const NpzArchive archive = sampleArchive();
  const std::string good = serializeNpz(archive);

  // Streamed zips (flag bit 3) leave CRC and sizes in the local header zero.
  std::string streamed = good;
  streamed[6] = 0x08;
  store32(streamed, 14, 0), store32(streamed, 18, 0), store32(streamed, 22, 0);
  EXPECT_EQ(serializeNpy(parseNpz(streamed).at("trajectories")), serializeNpy(archive.at("trajectories")));

  // The same archive with a zip64 end record and locator, the 32-bit end record saturated.
  const std::size_t end = good.size() - 22;
  const auto directory_size = loadLittleEndian<std::uint32_t>(good.data() + end + 12);
  const auto directory_at = loadLittleEndian<std::uint32_t>(good.data() + end + 16);
  std::string zip64 = good.substr(0, end);
  const std::size_t record_at = zip64.size();
  appendLittleEndian(zip64, std::uint32_t{0x06064b50});
  appendLittleEndian(zip64, std::uint64_t{44});
  appendLittleEndian(zip64, std::uint16_t{45});
  appendLittleEndian(zip64, std::uint16_t{45});
  appendLittleEndian(zip64, std::uint32_t{0});
  appendLittleEndian(zip64, std::uint32_t{0});
  appendLittleEndian(zip64, std::uint64_t{archive.size()});
  appendLittleEndian(zip64, std::uint64_t{archive.size()});
  appendLittleEndian(zip64, std::uint64_t{directory_size});
  appendLittleEndian(zip64, std::uint64_t{directory_at});
  appendLittleEndian(zip64, std::uint32_t{0x07064b50});
  appendLittleEndian(zip64, std::uint32_t{0});
  appendLittleEndian(zip64, std::uint64_t{record_at});
  appendLittleEndian(zip64, std::uint32_t{1});
  appendLittleEndian(zip64, std::uint32_t{0x06054b50});
  appendLittleEndian(zip64, std::uint32_t{0});
  appendLittleEndian(zip64, std::uint16_t{0xFFFF});
  appendLittleEndian(zip64, std::uint16_t{0xFFFF});
  appendLittleEndian(zip64, std::uint32_t{0xFFFFFFFF});
  appendLittleEndian(zip64, std::uint32_t{0xFFFFFFFF});
  appendLittleEndian(zip64, std::uint16_t{0});
  const NpzArchive read = parseNpz(zip64);
  EXPECT_EQ(read.keys(), archive.keys());
  EXPECT_EQ(serializeNpy(read.at("weights")), serializeNpy(archive.at("weights")));
  // Without the locator the saturated end record cannot be resolved.
  std::string no_locator = zip64;
  no_locator.erase(record_at + 56, 20);
  EXPECT_THROW((void)parseNpz(no_locator), ParseError);
}

TEST(Npz, MemberErrorsNameTheArchiveAndMember) {
  std::string bytes = serializeNpz(sampleArchive());
  // Make the weights member's header claim a big-endian dtype, and fix its CRC so only that fails.
  const std::size_t descr = bytes.find("'<f4'");
  ASSERT_NE(descr, std::string::npos);
  bytes[descr + 1] = '>';
  const std::size_t data = bytes.rfind("\x93NUMPY", descr);
  const std::size_t size = 128 + 5 * 4;
  const std::uint32_t crc = crc32(std::string_view(bytes).substr(data, size));
  store32(bytes, data - 11 - 30 + 14, crc);  // local header of "weights.npy" (11 characters)
  store32(bytes, bytes.find("PK\x01\x02", bytes.find("PK\x01\x02") + 1) + 16, crc);
  EXPECT_THAT(parseError(bytes), HasSubstr("test.npz:weights.npy: malformed .npy header"));
}

TEST(Npz, FileErrors) {
  test::ScratchDirectory dir;
  EXPECT_THROW((void)readNpz(dir / "missing.npz"), IoError);
  EXPECT_THROW(writeNpz(dir / "no_dir" / "a.npz", sampleArchive()), IoError);
  EXPECT_FALSE(std::filesystem::exists(dir / "no_dir"));
  EXPECT_TRUE(dir.entries().empty());
}

}  // namespace
}  // namespace dse
