#pragma once
// UTF-8 <-> UTF-32: NumPy stores a Python str as '<U<n>', n little-endian UTF-32 code units, and
// dse holds strings as UTF-8 (dse/io/npy.hpp).

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <ios>
#include <string>
#include <string_view>

#include "dse/error.hpp"
#include "dse/io/little_endian.hpp"

namespace dse::detail {

// UTF-8 -> code points for writing; invalid input throws InvalidArgument.
inline void appendUtf32(std::string& out, std::string_view utf8, std::size_t chars) {
  std::size_t written = 0;
  for (std::size_t i = 0; i < utf8.size();) {
    const auto byte = [&](std::size_t k) { return static_cast<unsigned char>(utf8[k]); };
    const unsigned char lead = byte(i);
    const std::size_t len = lead < 0x80           ? 1
                            : (lead >> 5) == 0x6  ? 2
                            : (lead >> 4) == 0xE  ? 3
                            : (lead >> 3) == 0x1E ? 4
                                                  : 0;
    if (len == 0 || i + len > utf8.size())
      throw InvalidArgument(formatMessage("NpyArray: string \"", utf8, "\" is not valid UTF-8"));
    std::uint32_t cp = len == 1 ? lead : lead & (0x7Fu >> len);
    for (std::size_t k = 1; k < len; ++k) {
      if ((byte(i + k) & 0xC0) != 0x80)
        throw InvalidArgument(formatMessage("NpyArray: string \"", utf8, "\" is not valid UTF-8"));
      cp = (cp << 6) | (byte(i + k) & 0x3Fu);
    }
    static constexpr std::uint32_t kMinForLength[] = {0, 0, 0x80, 0x800, 0x10000};
    if (cp < kMinForLength[len] || cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF))
      throw InvalidArgument(formatMessage("NpyArray: string \"", utf8, "\" is not valid UTF-8"));
    if (cp == 0) throw InvalidArgument("NpyArray: strings cannot hold NUL characters (NumPy strips them)");
    appendLittleEndian(out, cp);
    ++written;
    i += len;
  }
  for (; written < chars; ++written) appendLittleEndian(out, std::uint32_t{0});
}

inline std::size_t utf8Length(std::string_view utf8) {
  return static_cast<std::size_t>(
      std::count_if(utf8.begin(), utf8.end(), [](char c) { return (static_cast<unsigned char>(c) & 0xC0) != 0x80; }));
}

// One element of a '<U<n>' array: n little-endian UTF-32 code units, trailing NULs dropped.
inline std::string decodeUtf32(std::string_view element, std::string_view source, std::size_t offset) {
  std::size_t units = element.size() / 4;
  while (units > 0 && loadLittleEndian<std::uint32_t>(element.data() + 4 * (units - 1)) == 0) --units;
  std::string out;
  for (std::size_t u = 0; u < units; ++u) {
    const auto cp = loadLittleEndian<std::uint32_t>(element.data() + 4 * u);
    if (cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF))
      throw ParseError(
          formatMessage(source, ": byte ", offset + 4 * u, ": 0x", std::hex, cp, " is not a Unicode code point"));
    if (cp < 0x80) {
      out.push_back(static_cast<char>(cp));
    } else if (cp < 0x800) {
      out.push_back(static_cast<char>(0xC0 | (cp >> 6)));
      out.push_back(static_cast<char>(0x80 | (cp & 0x3F)));
    } else if (cp < 0x10000) {
      out.push_back(static_cast<char>(0xE0 | (cp >> 12)));
      out.push_back(static_cast<char>(0x80 | ((cp >> 6) & 0x3F)));
      out.push_back(static_cast<char>(0x80 | (cp & 0x3F)));
    } else {
      out.push_back(static_cast<char>(0xF0 | (cp >> 18)));
      out.push_back(static_cast<char>(0x80 | ((cp >> 12) & 0x3F)));
      out.push_back(static_cast<char>(0x80 | ((cp >> 6) & 0x3F)));
      out.push_back(static_cast<char>(0x80 | (cp & 0x3F)));
    }
  }
  return out;
}

}  // namespace dse::detail
