#pragma once
// STL files, binary and ASCII, as indexed triangle meshes (dse/kinematics/link_meshes.hpp): the
// mesh format of the URDF visuals the viewer draws (dse/urdf/urdf_meshes.hpp).
//
//   binary  an 80-byte header, a little-endian uint32 triangle count N, then N records of 50 bytes
//           (a normal and three vertices of three float32 each, a uint16 attribute); the file is
//           exactly 84 + 50 N bytes
//   ASCII   solid <name> { facet normal nx ny nz  outer loop  vertex x y z (x3)  endloop  endfacet }
//           endsolid <name>, keywords in any case, one or more solids in a file
//
// A file is binary when its size is that of its count (some binary headers start with "solid"
// too), else ASCII when it starts with "solid". Normals are ignored (the viewer computes its own)
// and vertices at exactly the same position are welded into one. Every malformed file is a
// dse::ParseError naming the source and where: the byte offset and value (binary) or the line and
// token (ASCII): a file too short for a header, a count the file's size does not hold (truncated,
// or a count beyond the file: checked before anything is allocated), a token that is not the
// keyword or number expected, a vertex coordinate that is not finite, an end inside a solid.

#include <array>
#include <bit>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include "dse/error.hpp"
#include "dse/io/little_endian.hpp"
#include "dse/io/read_file.hpp"
#include "dse/kinematics/link_meshes.hpp"

namespace dse {

inline constexpr std::size_t kStlHeaderBytes = 84;    // 80 bytes of header, then the uint32 count
inline constexpr std::size_t kStlTriangleBytes = 50;  // 12 float32 and a uint16

namespace detail {

// Collects triangles, welding vertices of bitwise equal coordinates (after -0 -> 0).
class StlMeshBuilder {
 public:
  void reserve(std::size_t triangles) {
    triangles_.reserve(3 * triangles);
    index_.reserve(triangles);
  }

  void addVertex(const std::array<float, 3>& v) {
    std::array<std::uint32_t, 3> key{};
    for (int c = 0; c < 3; ++c) key[c] = std::bit_cast<std::uint32_t>(v[c] + 0.0f);  // -0 welds with 0
    const auto [it, added] = index_.try_emplace(key, static_cast<std::uint32_t>(index_.size()));
    if (added) vertices_.insert(vertices_.end(), v.begin(), v.end());
    triangles_.push_back(it->second);
  }

  [[nodiscard]] TriangleMesh finish() const {
    TriangleMesh mesh;
    mesh.vertices = Eigen::Map<const Eigen::Matrix3Xf>(vertices_.data(), 3, static_cast<Index>(vertices_.size() / 3));
    mesh.triangles = Eigen::Map<const Eigen::Matrix<std::uint32_t, 3, Eigen::Dynamic>>(
        triangles_.data(), 3, static_cast<Index>(triangles_.size() / 3));
    return mesh;
  }

 private:
  struct KeyHash {
    std::size_t operator()(const std::array<std::uint32_t, 3>& k) const {
      std::uint64_t h = 0x9E3779B97F4A7C15ull;
      for (const std::uint32_t x : k) h = (h ^ x) * 0xBF58476D1CE4E5B9ull;
      return static_cast<std::size_t>(h ^ (h >> 31));
    }
  };
  std::unordered_map<std::array<std::uint32_t, 3>, std::uint32_t, KeyHash> index_;
  std::vector<float> vertices_;
  std::vector<std::uint32_t> triangles_;
};

inline bool startsWithSolid(std::string_view bytes) {
  std::size_t i = 0;
  while (i < bytes.size() && (bytes[i] == ' ' || bytes[i] == '\t' || bytes[i] == '\r' || bytes[i] == '\n')) ++i;
  if (bytes.size() - i < 5) return false;
  for (std::size_t k = 0; k < 5; ++k)
    if ((bytes[i + k] | 0x20) != "solid"[k]) return false;
  return bytes.size() - i == 5 || std::isspace(static_cast<unsigned char>(bytes[i + 5])) != 0;
}

inline TriangleMesh parseBinaryStl(std::string_view bytes, std::string_view source, std::uint32_t count) {
  StlMeshBuilder builder;
  builder.reserve(count);  // the caller checked that the file holds `count` records
  for (std::size_t t = 0; t < count; ++t) {
    const std::size_t record = kStlHeaderBytes + t * kStlTriangleBytes;
    for (std::size_t v = 0; v < 3; ++v) {
      std::array<float, 3> xyz{};
      for (std::size_t c = 0; c < 3; ++c) {
        const std::size_t at = record + 12 * (v + 1) + 4 * c;
        xyz[c] = loadLittleEndian<float>(bytes.data() + at);
        if (!std::isfinite(xyz[c]))
          throw ParseError(formatMessage(source, ": offset ", at, " (triangle ", t, ", vertex ", v, "): coordinate ",
                                         xyz[c], " is not finite"));
      }
      builder.addVertex(xyz);
    }
  }
  return builder.finish();
}

// The tokens of an ASCII STL with their line numbers.
class StlText {
 public:
  StlText(std::string_view text, std::string_view source) : text_(text), source_(source) {}

  // The next token, empty at the end of the text.
  std::string_view next() {
    while (at_ < text_.size() && std::isspace(static_cast<unsigned char>(text_[at_])) != 0)
      if (text_[at_++] == '\n') ++line_;
    const std::size_t start = at_;
    while (at_ < text_.size() && std::isspace(static_cast<unsigned char>(text_[at_])) == 0) ++at_;
    return text_.substr(start, at_ - start);
  }

  // Skips the rest of the current line (a solid's name).
  void skipLine() {
    while (at_ < text_.size() && text_[at_] != '\n') ++at_;
  }

  static bool is(std::string_view token, std::string_view keyword) {
    if (token.size() != keyword.size()) return false;
    for (std::size_t i = 0; i < token.size(); ++i)
      if ((token[i] | 0x20) != keyword[i]) return false;
    return true;
  }

  void expect(std::string_view keyword) {
    const std::string_view token = next();
    if (!is(token, keyword)) throw unexpected(token, keyword);
  }

  // A float; `finite`: one that is finite (normals, which are ignored, may be nan).
  float number(std::string_view what, bool finite = true) {
    const std::string_view token = next();
    if (token.empty()) throw unexpected(token, what);
    const std::string_view text = token.front() == '+' ? token.substr(1) : token;
    float value = 0.0f;
    const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), value);
    const bool whole = end == text.data() + text.size() && !text.empty();
    if (whole && (error == std::errc::result_out_of_range || (error == std::errc() && !std::isfinite(value)))) {
      if (!finite) return value;
      throw fail(formatMessage(what, " '", shown(token), "' is not a finite float"));
    }
    if (error != std::errc() || !whole) throw fail(formatMessage("expected ", what, ", found '", shown(token), "'"));
    return value;
  }

  // A token as an error message shows it: at most 40 bytes, bytes that are not printable ASCII as '?'.
  static std::string shown(std::string_view token) {
    std::string out(token.substr(0, 40));
    for (char& c : out)
      if (c < 0x20 || c > 0x7E) c = '?';
    if (token.size() > 40) out += "...";
    return out;
  }

  [[nodiscard]] ParseError fail(const std::string& what) const {
    return ParseError(formatMessage(source_, ": line ", line_, ": ", what));
  }

  [[nodiscard]] ParseError unexpected(std::string_view token, std::string_view expected) const {
    if (token.empty()) return fail(formatMessage("the file ends where '", expected, "' is expected"));
    return fail(formatMessage("expected '", expected, "', found '", shown(token), "'"));
  }

 private:
  std::string_view text_, source_;
  std::size_t at_ = 0, line_ = 1;
};

inline TriangleMesh parseAsciiStl(std::string_view bytes, std::string_view source) {
  StlText text(bytes, source);
  StlMeshBuilder builder;
  text.expect("solid");
  text.skipLine();
  for (;;) {
    const std::string_view token = text.next();
    if (StlText::is(token, "endsolid")) {
      text.skipLine();
      const std::string_view after = text.next();
      if (after.empty()) break;
      if (!StlText::is(after, "solid")) throw text.unexpected(after, "solid");
      text.skipLine();
      continue;
    }
    if (!StlText::is(token, "facet")) throw text.unexpected(token, "facet' or 'endsolid");
    text.expect("normal");
    for (int c = 0; c < 3; ++c) (void)text.number("a normal component", false);
    text.expect("outer");
    text.expect("loop");
    for (int v = 0; v < 3; ++v) {
      text.expect("vertex");
      std::array<float, 3> xyz{};
      for (float& x : xyz) x = text.number("a vertex coordinate");
      builder.addVertex(xyz);
    }
    text.expect("endloop");
    text.expect("endfacet");
  }
  return builder.finish();
}

}  // namespace detail

// The mesh of the STL file content `bytes`; `source` names it in errors. Errors: see above.
[[nodiscard]] inline TriangleMesh parseStl(std::string_view bytes, std::string_view source = "<stl>") {
  const bool solid = detail::startsWithSolid(bytes);
  if (bytes.size() < kStlHeaderBytes) {
    if (solid) return detail::parseAsciiStl(bytes, source);
    throw ParseError(formatMessage(source, ": ", bytes.size(), " bytes, not an STL: a binary STL has an ",
                                   kStlHeaderBytes, "-byte header and an ASCII STL starts with \"solid\""));
  }
  const auto count = loadLittleEndian<std::uint32_t>(bytes.data() + 80);
  const std::uint64_t needed = kStlHeaderBytes + std::uint64_t{kStlTriangleBytes} * count;
  if (needed == bytes.size()) return detail::parseBinaryStl(bytes, source, count);
  const std::string binary =
      formatMessage("offset 80: the triangle count ", count, " needs ", kStlHeaderBytes, " + ", kStlTriangleBytes,
                    " * ", count, " = ", needed, " bytes, the file has ", bytes.size());
  if (!solid) throw ParseError(formatMessage(source, ": ", binary, " (truncated, or not an STL)"));
  try {
    return detail::parseAsciiStl(bytes, source);
  } catch (const ParseError& e) {
    throw ParseError(
        formatMessage(e.what(), " (it starts with \"solid\" but is no ASCII STL; as a binary STL, ", binary, ")"));
  }
}

// The mesh of the STL file at `path`. IoError when it cannot be read; ParseError as parseStl.
[[nodiscard]] inline TriangleMesh readStl(const std::filesystem::path& path) {
  return parseStl(readFile(path), path.string());
}

}  // namespace dse
