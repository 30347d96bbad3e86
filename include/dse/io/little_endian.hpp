#pragma once
// Little-endian bytes of the binary formats dse reads and writes (.npy, .npz).
//
// `ByteReader` walks a borrowed buffer and throws dse::ParseError naming the source and the byte
// offset instead of ever reading past the end; `appendLittleEndian` is its writing counterpart.
// Multi-byte values are assembled byte by byte, so the code is correct on any host byte order.

#include <bit>
#include <cstdint>
#include <cstring>
#include <string>
#include <string_view>
#include <type_traits>

#include "dse/error.hpp"

namespace dse {

namespace detail {
template <class T>
using UnsignedOfSize =
    std::conditional_t<sizeof(T) == 1, std::uint8_t,
                       std::conditional_t<sizeof(T) == 2, std::uint16_t,
                                          std::conditional_t<sizeof(T) == 4, std::uint32_t, std::uint64_t>>>;
}  // namespace detail

// The value of type T (an integer or float of 1, 2, 4 or 8 bytes) stored little-endian at `bytes`.
template <class T>
[[nodiscard]] T loadLittleEndian(const char* bytes) {
  using U = detail::UnsignedOfSize<T>;
  U bits = 0;
  for (std::size_t i = 0; i < sizeof(T); ++i)
    bits |= static_cast<U>(static_cast<U>(static_cast<unsigned char>(bytes[i])) << (8 * i));
  return std::bit_cast<T>(bits);
}

// Appends `value` to `out` as sizeof(T) little-endian bytes.
template <class T>
void appendLittleEndian(std::string& out, T value) {
  using U = detail::UnsignedOfSize<T>;
  const U bits = std::bit_cast<U>(value);
  for (std::size_t i = 0; i < sizeof(T); ++i) out.push_back(static_cast<char>((bits >> (8 * i)) & 0xFFu));
}

// Bounds-checked sequential reads from a buffer the caller keeps alive. `source` names the buffer
// in error messages ("trajectories.npz"); the messages give the offset of the failed read.
class ByteReader {
 public:
  ByteReader(std::string_view bytes, std::string_view source, std::size_t offset = 0)
      : bytes_(bytes), source_(source), offset_(offset) {
    if (offset > bytes.size())
      throw ParseError(formatMessage(source_, ": offset ", offset, " is past the end (", bytes.size(), " bytes)"));
  }

  [[nodiscard]] std::size_t offset() const { return offset_; }
  [[nodiscard]] std::size_t remaining() const { return bytes_.size() - offset_; }

  template <class T>
  T read(std::string_view what) {
    return loadLittleEndian<T>(take(sizeof(T), what).data());
  }

  // The next `n` bytes; `what` names them in the error ("the header", "member data").
  std::string_view take(std::size_t n, std::string_view what) {
    if (n > remaining())
      throw ParseError(formatMessage(source_, ": truncated at byte ", offset_, ": ", what, " needs ", n,
                                     " bytes, only ", remaining(), " remain"));
    const std::string_view out = bytes_.substr(offset_, n);
    offset_ += n;
    return out;
  }

 private:
  std::string_view bytes_;
  std::string_view source_;
  std::size_t offset_;
};

}  // namespace dse
