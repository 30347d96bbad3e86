#pragma once
// NumPy .npy arrays (https://numpy.org/doc/stable/reference/generated/numpy.lib.format.html).
//
// A file is the magic "\x93NUMPY", a version byte pair, the header length (uint16 for 1.0, uint32
// for 2.0 and 3.0, little-endian), a header that is a Python dict literal
//   {'descr': '<f8', 'fortran_order': False, 'shape': (count, horizon, dof), }
// padded with spaces and ended by '\n', then the raw elements.
//
// Read: versions 1.0, 2.0 and 3.0; dtypes little-endian float32 '<f4', float64 '<f8' and unicode
// '<U<n>' (UTF-32, the dtype np.save gives a Python str; used for dataset metadata); the byte-order
// marks '=' and '|' are taken to mean little-endian. Big-endian and every other dtype are rejected.
// Fortran-order arrays are transposed into C order on read, so NpyArray always holds C order (last
// index fastest). The header is parsed strictly: the three keys exactly once each, in any order,
// Python whitespace and an optional trailing comma; anything else is a dse::ParseError that names
// the source and the byte offset. The declared shape is checked against the bytes actually present
// before anything is allocated, so a hostile header cannot trigger a huge allocation.
//
// Write: version 1.0, C order, '<f4', '<f8' or '<U<n>', the header padded so the data starts on a
// 64-byte boundary, as np.save does. (Version 2.0 exists for headers over 65535 bytes; with at most
// 64 dimensions, NumPy's own limit, a header never comes close, so 1.0 always suffices.)
//
// All functions are reentrant; an NpyArray is a value type with no shared state.

#include <algorithm>
#include <bit>
#include <charconv>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <limits>
#include <string>
#include <string_view>
#include <type_traits>
#include <utility>
#include <variant>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/io/atomic_file.hpp"
#include "dse/io/little_endian.hpp"
#include "dse/io/npy_array.hpp"
#include "dse/io/npy_header.hpp"
#include "dse/io/read_file.hpp"
#include "dse/io/utf32.hpp"

namespace dse {

namespace detail {

template <class Scalar>
std::vector<Scalar> decodeFloats(std::string_view payload, std::size_t count) {
  std::vector<Scalar> values(count);
  if constexpr (std::endian::native == std::endian::little) {
    if (count > 0) std::memcpy(values.data(), payload.data(), count * sizeof(Scalar));
  } else {
    for (std::size_t i = 0; i < count; ++i) values[i] = loadLittleEndian<Scalar>(payload.data() + i * sizeof(Scalar));
  }
  return values;
}

// Fortran order (first index fastest) -> C order (last index fastest), for any rank.
template <class T>
std::vector<T> fortranToC(std::vector<T> in, const NpyArray::Shape& shape) {
  const std::size_t rank = shape.size();
  if (rank < 2 || in.empty()) return in;
  std::vector<Index> stride(rank, 1), index(rank, 0);
  for (std::size_t d = 1; d < rank; ++d) stride[d] = stride[d - 1] * shape[d - 1];
  std::vector<T> out;
  out.reserve(in.size());
  Index source = 0;
  for (std::size_t n = 0; n < in.size(); ++n) {
    out.push_back(std::move(in[static_cast<std::size_t>(source)]));
    for (std::size_t d = rank; d-- > 0;) {
      source += stride[d];
      if (++index[d] < shape[d]) break;
      source -= stride[d] * shape[d];
      index[d] = 0;
    }
  }
  return out;
}

}  // namespace detail

// Parses the bytes of a .npy file; `source` names them in error messages (a path, or
// "archive.npz:member.npy"). Throws ParseError for anything that is not a well-formed .npy file of
// a supported dtype whose data matches the declared shape exactly.
[[nodiscard]] inline NpyArray parseNpy(std::string_view bytes, std::string_view source = "<memory>") {
  ByteReader in(bytes, source);
  if (bytes.size() < detail::kNpyMagic.size() || bytes.substr(0, detail::kNpyMagic.size()) != detail::kNpyMagic)
    throw ParseError(formatMessage(source, ": not a .npy file (the magic string \\x93NUMPY is missing)"));
  in.take(detail::kNpyMagic.size(), "the magic string");
  const auto major = in.read<std::uint8_t>("the format version");
  const auto minor = in.read<std::uint8_t>("the format version");
  if (major < 1 || major > 3 || minor != 0)
    throw ParseError(formatMessage(source, ": byte 6: unsupported .npy format version ", int{major}, ".", int{minor},
                                   " (dse reads 1.0, 2.0 and 3.0)"));
  const std::size_t header_length =
      major == 1 ? in.read<std::uint16_t>("the header length") : in.read<std::uint32_t>("the header length");
  const std::size_t header_offset = in.offset();
  if (header_length == 0) throw ParseError(formatMessage(source, ": byte ", header_offset, ": the header is empty"));
  const std::string_view header_text = in.take(header_length, "the header");
  const detail::NpyHeader header = detail::NpyHeaderParser(header_text, header_offset, source).parse();

  // The declared size is checked against the bytes present before anything is allocated.
  const std::size_t payload = in.remaining();
  const bool empty = std::find(header.shape.begin(), header.shape.end(), Index{0}) != header.shape.end();
  std::size_t count = empty ? 0 : 1, needed = 0;
  bool overflow = false;
  for (const Index d : header.shape)
    if (!empty) overflow = overflow || __builtin_mul_overflow(count, static_cast<std::size_t>(d), &count);
  overflow = overflow || __builtin_mul_overflow(count, header.item_size, &needed);
  if (overflow)
    throw ParseError(formatMessage(source, ": byte ", in.offset(), ": shape ", NpyArray::shapeString(header.shape),
                                   " of ", toString(header.dtype), " needs more than 2^64 bytes of data"));
  if (needed != payload)
    throw ParseError(formatMessage(source, ": byte ", in.offset(), ": shape ", NpyArray::shapeString(header.shape),
                                   " of ", toString(header.dtype), " needs ", needed, " bytes of data, the file has ",
                                   payload, needed > payload ? " (truncated)" : " (trailing bytes)"));
  const std::string_view data = in.take(payload, "the data");
  const std::size_t data_offset = header_offset + header_length;
  const auto order = [&](auto values) {
    return header.fortran_order ? detail::fortranToC(std::move(values), header.shape) : std::move(values);
  };
  switch (header.dtype) {
    case NpyDtype::kFloat32:
      return {header.shape, order(detail::decodeFloats<float>(data, count))};
    case NpyDtype::kFloat64:
      return {header.shape, order(detail::decodeFloats<double>(data, count))};
    case NpyDtype::kUnicode: {
      std::vector<std::string> strings;
      strings.reserve(count);
      for (std::size_t i = 0; i < count; ++i)
        strings.push_back(detail::decodeUtf32(data.substr(i * header.item_size, header.item_size), source,
                                              data_offset + i * header.item_size));
      return {header.shape, order(std::move(strings))};
    }
  }
  throw ParseError(formatMessage(source, ": unreachable dtype"));
}

// The bytes np.save would write for `array` (C order, version 1.0, 64-byte aligned data).
// Throws InvalidArgument for a string that is not valid UTF-8 or holds NUL.
[[nodiscard]] inline std::string serializeNpy(const NpyArray& array) {
  std::size_t chars = 1;  // NumPy's smallest unicode dtype is U1, also for empty strings
  std::string descr;
  switch (array.dtype()) {
    case NpyDtype::kFloat32:
      descr = "<f4";
      break;
    case NpyDtype::kFloat64:
      descr = "<f8";
      break;
    case NpyDtype::kUnicode:
      for (const auto& s : array.values<std::string>()) chars = std::max(chars, detail::utf8Length(s));
      descr = "<U" + std::to_string(chars);
      break;
  }
  std::string header = "{'descr': '" + descr + "', 'fortran_order': False, 'shape': " + array.shapeString() + ", }";
  // Spaces and a newline pad magic + version + length + header to a multiple of 64 bytes. At most
  // kNpyMaxRank dimensions of at most 19 digits always fit version 1.0's 16-bit header length.
  header.append((64 - (detail::kNpyMagic.size() + 4 + header.size() + 1) % 64) % 64, ' ');
  header.push_back('\n');
  static_assert(200 + 21 * kNpyMaxRank < 65535);

  std::string out(detail::kNpyMagic);
  out.push_back('\x01');
  out.push_back('\0');
  appendLittleEndian(out, static_cast<std::uint16_t>(header.size()));
  out += header;
  const auto appendFloats = [&](const auto& values) {
    using Scalar = typename std::decay_t<decltype(values)>::value_type;
    if constexpr (std::endian::native == std::endian::little) {
      out.append(reinterpret_cast<const char*>(values.data()), values.size() * sizeof(Scalar));
    } else {
      for (const Scalar v : values) appendLittleEndian(out, v);
    }
  };
  switch (array.dtype()) {
    case NpyDtype::kFloat32:
      appendFloats(array.values<float>());
      break;
    case NpyDtype::kFloat64:
      appendFloats(array.values<double>());
      break;
    case NpyDtype::kUnicode:
      out.reserve(out.size() + 4 * chars * static_cast<std::size_t>(array.size()));
      for (const auto& s : array.values<std::string>()) detail::appendUtf32(out, s, chars);
      break;
  }
  return out;
}

// Reads a .npy file: IoError if it cannot be read, ParseError (naming the path) if malformed.
[[nodiscard]] inline NpyArray readNpy(const std::filesystem::path& path) {
  return parseNpy(readFile(path), path.string());
}

// Writes `array` atomically (dse/io/atomic_file.hpp): IoError if the file cannot be written.
inline void writeNpy(const std::filesystem::path& path, const NpyArray& array) {
  writeFileAtomically(path, serializeNpy(array));
}

// A float or double matrix as a 2-D array (rows, cols), or under `shape` (rows * cols elements).
template <class Derived>
void writeNpy(const std::filesystem::path& path, const Eigen::MatrixBase<Derived>& matrix, NpyArray::Shape shape = {}) {
  writeNpy(path, NpyArray::fromMatrix(matrix, std::move(shape)));
}

// A numeric .npy file as a row-major matrix (NpyArray::toBatch: shape[0] rows).
template <class Scalar>
[[nodiscard]] Batch<Scalar> readNpyBatch(const std::filesystem::path& path) {
  const NpyArray array = readNpy(path);
  if (array.dtype() == NpyDtype::kUnicode)
    throw ParseError(formatMessage(path.string(), ": holds strings, not numbers"));
  return array.toBatch<Scalar>();
}

}  // namespace dse
