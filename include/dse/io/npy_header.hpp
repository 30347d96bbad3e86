#pragma once
// The header of a .npy file: the Python dict literal
//   {'descr': '<f8', 'fortran_order': False, 'shape': (count, horizon, dof), }
// read strictly (dse/io/npy.hpp describes what is accepted).

#include <charconv>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <string>
#include <string_view>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/io/npy_array.hpp"

namespace dse::detail {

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
        if (seen) fail(key_at, formatMessage("key '", key, "' appears twice"));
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
        fail(key_at, formatMessage("unexpected key '", key,
                                   "' (a .npy header has exactly 'descr', "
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
    for (const auto& [seen, name] :
         {std::pair{seen_descr, "descr"}, std::pair{seen_order, "fortran_order"}, std::pair{seen_shape, "shape"}})
      if (!seen) fail(pos_, formatMessage("the header dict has no '", name, "' key"));
    skipSpace();
    if (pos_ != text_.size()) fail(pos_, "unexpected text after the header dict");
    if (text_.back() != '\n') fail(text_.size() - 1, "the header does not end with a newline");
    return header;
  }

 private:
  [[noreturn]] void fail(std::size_t at, const std::string& what) const {
    throw ParseError(formatMessage(source_, ": malformed .npy header at byte ", base_ + at, ": ", what));
  }
  [[nodiscard]] char peek() const { return pos_ < text_.size() ? text_[pos_] : '\0'; }
  void skipSpace() {
    while (pos_ < text_.size() &&
           (text_[pos_] == ' ' || text_[pos_] == '\t' || text_[pos_] == '\n' || text_[pos_] == '\r'))
      ++pos_;
  }
  void expect(char c, std::string_view what) {
    if (peek() != c) fail(pos_, formatMessage("expected ", what));
    ++pos_;
  }

  std::string_view parseString(std::string_view what) {
    const char quote = peek();
    if (quote != '\'' && quote != '"') fail(pos_, formatMessage("expected ", what, " as a quoted string"));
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
    for (const auto& [word, value] :
         {std::pair{std::string_view("True"), true}, std::pair{std::string_view("False"), false}})
      if (text_.substr(pos_, word.size()) == word && !isIdentifierChar(pos_ + word.size())) {
        pos_ += word.size();
        return value;
      }
    fail(pos_, formatMessage("'", key, "' must be True or False"));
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
      fail(at + 1, formatMessage("unsupported dtype '", descr,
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
      fail(at + 1, formatMessage("dtype '", descr,
                                 "' is big-endian; dse reads little-endian data only "
                                 "(convert with array.astype('<",
                                 type, "'))"));
  }

  NpyArray::Shape parseShape() {
    NpyArray::Shape shape;
    const std::size_t at = pos_;
    expect('(', "'shape' as a tuple of ints");
    for (;;) {
      skipSpace();
      if (peek() == ')') break;
      if (shape.size() == kNpyMaxRank) fail(pos_, formatMessage("'shape' has more than ", kNpyMaxRank, " dimensions"));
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

}  // namespace dse::detail
