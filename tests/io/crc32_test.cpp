#include "dse/io/crc32.hpp"

#include <gtest/gtest.h>

#include <string>

namespace {

// The check value of CRC-32/ISO-HDLC, the catalogue entry zip and PNG use.
static_assert(dse::crc32("123456789") == 0xCBF43926u);
static_assert(dse::crc32("") == 0u);

TEST(Crc32, CheckValue) {
  EXPECT_EQ(dse::crc32("123456789"), 0xCBF43926u);
  EXPECT_EQ(dse::crc32(""), 0u);
  // zlib.crc32(b"a") and zlib.crc32(b"The quick brown fox jumps over the lazy dog").
  EXPECT_EQ(dse::crc32("a"), 0xE8B7BE43u);
  EXPECT_EQ(dse::crc32("The quick brown fox jumps over the lazy dog"), 0x414FA339u);
}

TEST(Crc32, SeedContinuesOverConcatenation) {
  const std::string text = "123456789";
  for (std::size_t split = 0; split <= text.size(); ++split) {
    const std::uint32_t head = dse::crc32(std::string_view(text).substr(0, split));
    EXPECT_EQ(dse::crc32(std::string_view(text).substr(split), head), 0xCBF43926u) << "split " << split;
  }
}

TEST(Crc32, AllByteValuesAndEmbeddedZeros) {
  std::string bytes(256, '\0');
  for (int i = 0; i < 256; ++i) bytes[static_cast<std::size_t>(i)] = static_cast<char>(i);
  // zlib.crc32(bytes(range(256))).
  EXPECT_EQ(dse::crc32(bytes), 0x29058C73u);
  EXPECT_NE(dse::crc32(std::string(4, '\0')), dse::crc32(std::string(3, '\0')));
}

}  // namespace
