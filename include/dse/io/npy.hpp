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
#include "dse/io/read_file.hpp"

namespace dse {

enum class NpyDtype : int { kFloat32 = 0, kFloat64 = 1, kUnicode = 2 };

// The most dimensions an array may have (NumPy 2's limit; NumPy 1 allows 32).
inline constexpr std::size_t kNpyMaxRank = 64;

[[nodiscard]] inline const char* toString(NpyDtype dtype) {
  static constexpr const char* kNames[] = {"float32", "float64", "unicode"};
  return kNames[static_cast<int>(dtype)];
}

// An n-dimensional array in C order: element (i0, ..., ik) is values()[((i0 * d1 + i1) * d2 + ...)].
// Holds float32, float64 or strings (UTF-8 in memory, one per element).
class NpyArray {
 public:
  using Shape = std::vector<Index>;

  // An empty float64 array of shape (0,).
  NpyArray() : shape_{0}, values_(std::vector<double>{}) {}

  // Throws InvalidArgument for a negative dimension or more than kNpyMaxRank of them, and
  // DimensionMismatch unless the product of `shape` equals values.size() (the empty shape () is a
  // scalar: one value).
  NpyArray(Shape shape, std::vector<double> values) : shape_(std::move(shape)), values_(std::move(values)) { check(); }
  NpyArray(Shape shape, std::vector<float> values) : shape_(std::move(shape)), values_(std::move(values)) { check(); }
  // Strings must be valid UTF-8 without NUL characters (NumPy strips trailing NULs), else the
  // array cannot be written and serializeNpy throws InvalidArgument.
  NpyArray(Shape shape, std::vector<std::string> values) : shape_(std::move(shape)), values_(std::move(values)) {
    check();
  }

  // 0-d arrays, what np.save writes for a Python float or str.
  [[nodiscard]] static NpyArray scalar(double value) { return {Shape{}, std::vector<double>{value}}; }
  [[nodiscard]] static NpyArray string(std::string value) { return {Shape{}, std::vector<std::string>{std::move(value)}}; }

  // The entries of `matrix` in row-major order, as float32 or float64 after its scalar type. The
  // shape defaults to (rows, cols); any other shape must have rows * cols elements
  // (DimensionMismatch), e.g. (count, horizon, dof) for a trajectory batch.
  template <class Derived>
  [[nodiscard]] static NpyArray fromMatrix(const Eigen::MatrixBase<Derived>& matrix, Shape shape = {}) {
    using Scalar = typename Derived::Scalar;
    static_assert(std::is_same_v<Scalar, float> || std::is_same_v<Scalar, double>,
                  "NpyArray::fromMatrix: the scalar type must be float or double");
    if (shape.empty()) shape = {matrix.rows(), matrix.cols()};
    std::vector<Scalar> values(static_cast<std::size_t>(matrix.size()));
    for (Index r = 0, i = 0; r < matrix.rows(); ++r)
      for (Index c = 0; c < matrix.cols(); ++c) values[static_cast<std::size_t>(i++)] = matrix(r, c);
    return {std::move(shape), std::move(values)};
  }

  [[nodiscard]] const Shape& shape() const { return shape_; }
  [[nodiscard]] Index rank() const { return static_cast<Index>(shape_.size()); }
  [[nodiscard]] Index size() const {
    return std::visit([](const auto& v) { return static_cast<Index>(v.size()); }, values_);
  }
  [[nodiscard]] NpyDtype dtype() const { return static_cast<NpyDtype>(values_.index()); }

  // The values as stored; T must match dtype() (float, double or std::string), else InvalidArgument.
  template <class T>
  [[nodiscard]] const std::vector<T>& values() const {
    if (const auto* v = std::get_if<std::vector<T>>(&values_)) return *v;
    throw InvalidArgument(detail::message("NpyArray::values: the array holds ", toString(dtype()),
                                          ", not the requested type"));
  }

  // The numbers as a row-major matrix: shape[0] rows and the product of the other dimensions as
  // columns ((n,) gives n x 1, () gives 1 x 1). float32 widens to double exactly; double narrows to
  // float by rounding to nearest. A string array throws InvalidArgument.
  template <class Scalar>
  [[nodiscard]] Batch<Scalar> toBatch() const {
    const Index rows = rank() == 0 ? 1 : shape_[0];
    Index cols = 1;
    for (std::size_t d = 1; d < shape_.size(); ++d)
      if (__builtin_mul_overflow(cols, shape_[d], &cols))
        throw InvalidArgument(detail::message("NpyArray::toBatch: shape ", shapeString(), " overflows"));
    Batch<Scalar> out(rows, cols);
    const auto copy = [&](const auto& v) {
      for (Index i = 0; i < out.size(); ++i) out.data()[i] = static_cast<Scalar>(v[static_cast<std::size_t>(i)]);
    };
    if (dtype() == NpyDtype::kFloat64) copy(values<double>());
    else if (dtype() == NpyDtype::kFloat32) copy(values<float>());
    else throw InvalidArgument("NpyArray::toBatch: the array holds strings, not numbers");
    return out;
  }

  // NumPy's spelling of the shape: "()", "(3,)", "(2, 3)".
  [[nodiscard]] std::string shapeString() const { return shapeString(shape_); }
  [[nodiscard]] static std::string shapeString(const Shape& shape) {
    std::string out = "(";
    for (std::size_t i = 0; i < shape.size(); ++i) out += (i ? ", " : "") + std::to_string(shape[i]);
    return out + (shape.size() == 1 ? ",)" : ")");
  }

 private:
  void check() const {
    if (shape_.size() > kNpyMaxRank)
      throw InvalidArgument(detail::message("NpyArray: ", shape_.size(), " dimensions, at most ", kNpyMaxRank));
    Index product = 1;
    for (const Index d : shape_) {
      if (d < 0) throw InvalidArgument(detail::message("NpyArray: shape ", shapeString(), " has a negative dimension"));
      // Saturates instead of overflowing: any product above size() is a mismatch anyway.
      product = (d != 0 && product > size() / d) ? size() + 1 : product * d;
    }
    if (product != size())
      throw DimensionMismatch(detail::message("NpyArray: shape ", shapeString(), " needs ", product,
                                              " values, got ", size()));
  }

  Shape shape_;
  std::variant<std::vector<float>, std::vector<double>, std::vector<std::string>> values_;
};

namespace detail {

inline constexpr std::string_view kNpyMagic{"\x93NUMPY", 6};

struct NpyHeader {
  NpyDtype dtype = NpyDtype::kFloat64;
  std::size_t item_size = 8;  // bytes per element (4 * characters for unicode)
  bool fortran_order = false;
  NpyArray::Shape shape;
};

// A strict reader of the Python literal subset a .npy header uses: one dict of str keys whose
// values are str, True/False or a tuple of non-negative ints.
class NpyHeaderParser {
 public:
  NpyHeaderParser(std::string_view text, std::size_t base_offset, std::string_view source)
      : text_(text), base_(base_offset), source_(source) {}

  NpyHeader parse() {
    NpyHeader header;
    bool seen_descr = false, seen_order = false, seen_shape = false;
    skipSpace();
    expect('{', "the header dict");
    for (;;) {
      skipSpace();
      if (peek() == '}') break;
      const std::size_t key_at = pos_;
      const std::string_view key = parseString("a dict key");
      skipSpace();
      expect(':', "':' after the key");
      skipSpace();
      const auto once = [&](bool& seen) {
        if (seen) fail(key_at, detail::message("key '", key, "' appears twice"));
        seen = true;
      };
      if (key == "descr") {
        once(seen_descr);
        parseDescr(header);
      } else if (key == "fortran_order") {
        once(seen_order);
        header.fortran_order = parseBool("fortran_order");
      } else if (key == "shape") {
        once(seen_shape);
        header.shape = parseShape();
      } else {
        fail(key_at, detail::message("unexpected key '", key, "' (a .npy header has exactly 'descr', "
                                     "'fortran_order' and 'shape')"));
      }
      skipSpace();
      if (peek() == ',') {
        ++pos_;
        continue;
      }
      if (peek() != '}') fail(pos_, "expected ',' or '}' after the value of '" + std::string(key) + "'");
    }
    ++pos_;
    for (const auto& [seen, name] : {std::pair{seen_descr, "descr"}, std::pair{seen_order, "fortran_order"},
                                     std::pair{seen_shape, "shape"}})
      if (!seen) fail(pos_, detail::message("the header dict has no '", name, "' key"));
    skipSpace();
    if (pos_ != text_.size()) fail(pos_, "unexpected text after the header dict");
    if (text_.back() != '\n') fail(text_.size() - 1, "the header does not end with a newline");
    return header;
  }

 private:
  [[noreturn]] void fail(std::size_t at, const std::string& what) const {
    throw ParseError(detail::message(source_, ": malformed .npy header at byte ", base_ + at, ": ", what));
  }
  [[nodiscard]] char peek() const { return pos_ < text_.size() ? text_[pos_] : '\0'; }
  void skipSpace() {
    while (pos_ < text_.size() && (text_[pos_] == ' ' || text_[pos_] == '\t' || text_[pos_] == '\n' || text_[pos_] == '\r'))
      ++pos_;
  }
  void expect(char c, std::string_view what) {
    if (peek() != c) fail(pos_, detail::message("expected ", what));
    ++pos_;
  }

  std::string_view parseString(std::string_view what) {
    const char quote = peek();
    if (quote != '\'' && quote != '"') fail(pos_, detail::message("expected ", what, " as a quoted string"));
    const std::size_t start = ++pos_;
    while (pos_ < text_.size() && text_[pos_] != quote) {
      if (text_[pos_] == '\\') fail(pos_, "escape sequences are not supported in header strings");
      if (text_[pos_] == '\n') break;  // a Python string literal cannot span lines
      ++pos_;
    }
    if (peek() != quote) fail(start - 1, "unterminated string");
    return text_.substr(start, pos_++ - start);
  }

  bool parseBool(std::string_view key) {
    for (const auto& [word, value] : {std::pair{std::string_view("True"), true}, std::pair{std::string_view("False"), false}})
      if (text_.substr(pos_, word.size()) == word && !isIdentifierChar(pos_ + word.size())) {
        pos_ += word.size();
        return value;
      }
    fail(pos_, detail::message("'", key, "' must be True or False"));
  }
  [[nodiscard]] bool isIdentifierChar(std::size_t at) const {
    if (at >= text_.size()) return false;
    const char c = text_[at];
    return c == '_' || (c >= '0' && c <= '9') || (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z');
  }

  void parseDescr(NpyHeader& header) {
    const std::size_t at = pos_;
    const std::string_view descr = parseString("'descr'");
    std::string_view type = descr;
    bool big_endian = false;
    if (!type.empty() && (type[0] == '<' || type[0] == '>' || type[0] == '=' || type[0] == '|')) {
      // '=' is the writer's native order; '|' means "not applicable", which NumPy never writes for
      // floats but which can only mean the order of this file's writer, taken as little-endian.
      big_endian = type[0] == '>' || (type[0] == '=' && std::endian::native == std::endian::big);
      type.remove_prefix(1);
    }
    const auto unsupported = [&] {
      fail(at + 1, detail::message("unsupported dtype '", descr,
                                   "'; dse reads float32 '<f4', float64 '<f8' and unicode '<U' arrays"));
    };
    if (type == "f4") {
      header.dtype = NpyDtype::kFloat32, header.item_size = 4;
    } else if (type == "f8") {
      header.dtype = NpyDtype::kFloat64, header.item_size = 8;
    } else if (type.size() >= 2 && type[0] == 'U') {
      std::size_t chars = 0;
      const auto [end, ec] = std::from_chars(type.data() + 1, type.data() + type.size(), chars);
      if (ec != std::errc() || end != type.data() + type.size() || type[1] == '0' ||
          chars > std::numeric_limits<std::uint32_t>::max())
        unsupported();
      header.dtype = NpyDtype::kUnicode, header.item_size = 4 * chars;
    } else {
      unsupported();
    }
    if (big_endian)
      fail(at + 1, detail::message("dtype '", descr, "' is big-endian; dse reads little-endian data only "
                                   "(convert with array.astype('<", type, "'))"));
  }

  NpyArray::Shape parseShape() {
    NpyArray::Shape shape;
    const std::size_t at = pos_;
    expect('(', "'shape' as a tuple of ints");
    for (;;) {
      skipSpace();
      if (peek() == ')') break;
      if (shape.size() == kNpyMaxRank) fail(pos_, detail::message("'shape' has more than ", kNpyMaxRank, " dimensions"));
      const char* first = text_.data() + pos_;
      const char* last = text_.data() + text_.size();
      Index d = 0;
      const auto [end, ec] = std::from_chars(first, last, d);
      if (ec == std::errc::result_out_of_range) fail(pos_, "a dimension in 'shape' does not fit in 64 bits");
      if (ec != std::errc() || *first == '-') fail(pos_, "'shape' must hold non-negative integers");
      if (*first == '0' && end - first > 1) fail(pos_, "a dimension in 'shape' has a leading zero");
      pos_ += static_cast<std::size_t>(end - first);
      shape.push_back(d);
      skipSpace();
      if (peek() == ',') {
        ++pos_;
        continue;
      }
      if (peek() != ')') fail(pos_, "expected ',' or ')' in 'shape'");
      // Python reads "(3)" as the int 3: a one-element tuple needs its comma.
      if (shape.size() == 1) fail(at, "'shape' (n) is an int, not a tuple; write (n,)");
    }
    ++pos_;
    return shape;
  }

  std::string_view text_;
  std::size_t base_;
  std::string_view source_;
  std::size_t pos_ = 0;
};

// UTF-8 -> code points for writing; invalid input throws InvalidArgument.
inline void appendUtf32(std::string& out, std::string_view utf8, std::size_t chars) {
  std::size_t written = 0;
  for (std::size_t i = 0; i < utf8.size();) {
    const auto byte = [&](std::size_t k) { return static_cast<unsigned char>(utf8[k]); };
    const unsigned char lead = byte(i);
    const std::size_t len = lead < 0x80 ? 1 : (lead >> 5) == 0x6 ? 2 : (lead >> 4) == 0xE ? 3 : (lead >> 3) == 0x1E ? 4 : 0;
    if (len == 0 || i + len > utf8.size())
      throw InvalidArgument(detail::message("NpyArray: string \"", utf8, "\" is not valid UTF-8"));
    std::uint32_t cp = len == 1 ? lead : lead & (0x7Fu >> len);
    for (std::size_t k = 1; k < len; ++k) {
      if ((byte(i + k) & 0xC0) != 0x80)
        throw InvalidArgument(detail::message("NpyArray: string \"", utf8, "\" is not valid UTF-8"));
      cp = (cp << 6) | (byte(i + k) & 0x3Fu);
    }
    static constexpr std::uint32_t kMinForLength[] = {0, 0, 0x80, 0x800, 0x10000};
    if (cp < kMinForLength[len] || cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF))
      throw InvalidArgument(detail::message("NpyArray: string \"", utf8, "\" is not valid UTF-8"));
    if (cp == 0) throw InvalidArgument("NpyArray: strings cannot hold NUL characters (NumPy strips them)");
    appendLittleEndian(out, cp);
    ++written;
    i += len;
  }
  for (; written < chars; ++written) appendLittleEndian(out, std::uint32_t{0});
}

inline std::size_t utf8Length(std::string_view utf8) {
  return static_cast<std::size_t>(std::count_if(utf8.begin(), utf8.end(), [](char c) {
    return (static_cast<unsigned char>(c) & 0xC0) != 0x80;
  }));
}

// One element of a '<U<n>' array: n little-endian UTF-32 code units, trailing NULs dropped.
inline std::string decodeUtf32(std::string_view element, std::string_view source, std::size_t offset) {
  std::size_t units = element.size() / 4;
  while (units > 0 && loadLittleEndian<std::uint32_t>(element.data() + 4 * (units - 1)) == 0) --units;
  std::string out;
  for (std::size_t u = 0; u < units; ++u) {
    const auto cp = loadLittleEndian<std::uint32_t>(element.data() + 4 * u);
    if (cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF))
      throw ParseError(detail::message(source, ": byte ", offset + 4 * u, ": 0x", std::hex, cp,
                                       " is not a Unicode code point"));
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
    throw ParseError(detail::message(source, ": not a .npy file (the magic string \\x93NUMPY is missing)"));
  in.take(detail::kNpyMagic.size(), "the magic string");
  const auto major = in.read<std::uint8_t>("the format version");
  const auto minor = in.read<std::uint8_t>("the format version");
  if (major < 1 || major > 3 || minor != 0)
    throw ParseError(detail::message(source, ": byte 6: unsupported .npy format version ", int{major}, ".", int{minor},
                                     " (dse reads 1.0, 2.0 and 3.0)"));
  const std::size_t header_length =
      major == 1 ? in.read<std::uint16_t>("the header length") : in.read<std::uint32_t>("the header length");
  const std::size_t header_offset = in.offset();
  if (header_length == 0) throw ParseError(detail::message(source, ": byte ", header_offset, ": the header is empty"));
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
    throw ParseError(detail::message(source, ": byte ", in.offset(), ": shape ", NpyArray::shapeString(header.shape),
                                     " of ", toString(header.dtype), " needs more than 2^64 bytes of data"));
  if (needed != payload)
    throw ParseError(detail::message(source, ": byte ", in.offset(), ": shape ", NpyArray::shapeString(header.shape),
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
  throw ParseError(detail::message(source, ": unreachable dtype"));
}

// The bytes np.save would write for `array` (C order, version 1.0, 64-byte aligned data).
// Throws InvalidArgument for a string that is not valid UTF-8 or holds NUL.
[[nodiscard]] inline std::string serializeNpy(const NpyArray& array) {
  std::size_t chars = 1;  // NumPy's smallest unicode dtype is U1, also for empty strings
  std::string descr;
  switch (array.dtype()) {
    case NpyDtype::kFloat32: descr = "<f4"; break;
    case NpyDtype::kFloat64: descr = "<f8"; break;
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
    case NpyDtype::kFloat32: appendFloats(array.values<float>()); break;
    case NpyDtype::kFloat64: appendFloats(array.values<double>()); break;
    case NpyDtype::kUnicode:
      out.reserve(out.size() + 4 * chars * static_cast<std::size_t>(array.size()));
      for (const auto& s : array.values<std::string>()) detail::appendUtf32(out, s, chars);
      break;
  }
  return out;
}

// Reads a .npy file: IoError if it cannot be read, ParseError (naming the path) if malformed.
[[nodiscard]] inline NpyArray readNpy(const std::filesystem::path& path) { return parseNpy(readFile(path), path.string()); }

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
    throw ParseError(detail::message(path.string(), ": holds strings, not numbers"));
  return array.toBatch<Scalar>();
}

}  // namespace dse
