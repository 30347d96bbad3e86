#pragma once
// CRC-32 as zip, gzip and PNG use it (ISO-HDLC): reflected polynomial 0xEDB88320, initial value and
// final xor 0xFFFFFFFF. crc32("123456789") == 0xCBF43926.
//
// The seed is a previous result, so checksums chain over concatenated data:
//   crc32(a + b) == crc32(b, crc32(a)),  and crc32("") == 0 == the default seed.
// Pure function, thread-safe; the lookup table is built at compile time.

#include <array>
#include <cstdint>
#include <string_view>

namespace dse {

namespace detail {
inline constexpr std::array<std::uint32_t, 256> kCrc32Table = [] {
  std::array<std::uint32_t, 256> table{};
  for (std::uint32_t n = 0; n < 256; ++n) {
    std::uint32_t c = n;
    for (int bit = 0; bit < 8; ++bit) c = (c & 1u) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
    table[n] = c;
  }
  return table;
}();
}  // namespace detail

[[nodiscard]] constexpr std::uint32_t crc32(std::string_view bytes, std::uint32_t seed = 0) {
  // The register holds the complemented checksum; undoing the final xor of `seed` resumes it.
  std::uint32_t c = ~seed;
  for (const char ch : bytes) c = detail::kCrc32Table[(c ^ static_cast<unsigned char>(ch)) & 0xFFu] ^ (c >> 8);
  return ~c;
}

}  // namespace dse
