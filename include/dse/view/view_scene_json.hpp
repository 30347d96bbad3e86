#pragma once
// A ViewScene (dse/view/view_scene.hpp) as the JSON the viewer page reads (data/viewer/viewer.js):
//
//   {"format": "dse-view", "version": 1, "title": "...", "robot": "<base> -> <tip>",
//    "points": [<base link>, <frame links>...],
//    "groups": [{"name": "...", "trajectories": [
//        {"label": "...", "steps": H, "xyz": [x, y, z, ...], "figures": [["name", value], ...]}]}]}
//
// xyz holds H * points.size() points, waypoint-major, in metres rounded to 0.1 mm (a page of 300
// trajectories stays a few MB). The text goes inside a <script> element, so '<', '>' and '&' in
// strings are written as \u escapes and no string can end the element.
//
// A scene with meshes (dse/view/view_scene.hpp) adds, after "points",
//   "posed": [p, ...],   the points whose orientations the trajectories keep, ascending
//   "meshes": [{"link": "...", "point": p, "file": "<file name>", "origin": [x, y, z, qx, qy, qz, qw],
//               "scale": [sx, sy, sz], "vertexCount": V, "triangleCount": T, "index": "uint16" | "uint32",
//               "vertices": "<base64>", "triangles": "<base64>"}]
// and every trajectory "quat": [qx, qy, qz, qw, ...], H * posed.size() unit quaternions (5
// decimals), waypoint-major. A mesh is drawn at point p's pose * origin * Scale(scale); vertices
// are V * 3 little-endian float32, triangles T * 3 little-endian indices (uint16 when V <= 65536).
// A scene with notes adds "notes": [["<link>", "<text>"], ...] (links not drawn as meshes, and
// why). A scene of neither has none of these fields.

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <initializer_list>
#include <string>
#include <string_view>

#include <Eigen/Geometry>

#include "dse/error.hpp"
#include "dse/io/little_endian.hpp"
#include "dse/view/view_scene.hpp"

namespace dse {

namespace detail {

// `text` as a JSON string literal; InvalidArgument naming `what` unless it is valid UTF-8.
inline void appendJsonString(std::string& out, std::string_view text, std::string_view what) {
  out += '"';
  for (std::size_t i = 0; i < text.size();) {
    const auto c = static_cast<unsigned char>(text[i]);
    if (c >= 0x80) {  // a multi-byte sequence, copied once checked
      const std::size_t len = (c >> 5) == 0x6 ? 2 : (c >> 4) == 0xE ? 3 : (c >> 3) == 0x1E ? 4 : 0;
      bool valid = len != 0 && i + len <= text.size();
      for (std::size_t k = 1; valid && k < len; ++k) valid = (static_cast<unsigned char>(text[i + k]) & 0xC0) == 0x80;
      if (!valid) throw InvalidArgument(formatMessage(what, " \"", text, "\" is not valid UTF-8"));
      out.append(text.substr(i, len));
      i += len;
      continue;
    }
    switch (c) {
      case '"':
        out += "\\\"";
        break;
      case '\\':
        out += "\\\\";
        break;
      case '\n':
        out += "\\n";
        break;
      case '\t':
        out += "\\t";
        break;
      default:
        if (c < 0x20 || c == '<' || c == '>' || c == '&' || c == 0x7F) {
          char escaped[8];
          std::snprintf(escaped, sizeof escaped, "\\u%04x", c);
          out += escaped;
        } else {
          out += static_cast<char>(c);
        }
    }
    ++i;
  }
  out += '"';
}

// A finite number in at most `decimals` decimals, trailing zeros dropped, never "-0".
inline void appendJsonFixed(std::string& out, double x, int decimals) {
  char text[48];
  std::snprintf(text, sizeof text, "%.*f", decimals, x);
  std::string_view s(text);
  if (s.find('.') != std::string_view::npos) {
    while (s.back() == '0') s.remove_suffix(1);
    if (s.back() == '.') s.remove_suffix(1);
  }
  out += s == "-0" ? std::string_view("0") : s;
}

// `bytes` as a JSON string of their base64 (RFC 4648, padded).
inline void appendJsonBase64(std::string& out, std::string_view bytes) {
  static constexpr char kDigits[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  out += '"';
  std::size_t i = 0;
  const auto byte = [&](std::size_t k) { return static_cast<std::uint32_t>(static_cast<unsigned char>(bytes[k])); };
  for (; i + 3 <= bytes.size(); i += 3) {
    const std::uint32_t v = byte(i) << 16 | byte(i + 1) << 8 | byte(i + 2);
    for (int s = 18; s >= 0; s -= 6) out += kDigits[(v >> s) & 63];
  }
  if (i + 1 == bytes.size()) {
    const std::uint32_t v = byte(i) << 16;
    out += kDigits[(v >> 18) & 63];
    out += kDigits[(v >> 12) & 63];
    out += "==";
  } else if (i + 2 == bytes.size()) {
    const std::uint32_t v = byte(i) << 16 | byte(i + 1) << 8;
    out += kDigits[(v >> 18) & 63];
    out += kDigits[(v >> 12) & 63];
    out += kDigits[(v >> 6) & 63];
    out += '=';
  }
  out += '"';
}

inline void appendJsonNumbers(std::string& out, std::initializer_list<double> values, int decimals) {
  out += '[';
  bool first = true;
  for (const double x : values) {
    if (!first) out += ',';
    first = false;
    appendJsonFixed(out, x, decimals);
  }
  out += ']';
}

inline void appendJsonMesh(std::string& out, const LinkMesh& m, Index point) {
  out += "{\"link\":";
  appendJsonString(out, m.link, "a link name");
  out += formatMessage(",\"point\":", point, ",\"file\":");
  appendJsonString(out, std::filesystem::path(m.file).filename().string(), "a mesh file name");
  const Eigen::Vector3d t = m.frame_from_mesh.translation();
  Eigen::Quaterniond q(m.frame_from_mesh.rotation());
  q.normalize();
  out += ",\"origin\":";
  appendJsonNumbers(out, {t.x(), t.y(), t.z(), q.x(), q.y(), q.z(), q.w()}, 7);
  char scale[96];
  std::snprintf(scale, sizeof scale, ",\"scale\":[%.9g,%.9g,%.9g]", m.scale.x(), m.scale.y(), m.scale.z());
  out += scale;
  const Index vertices = m.mesh.vertexCount(), triangles = m.mesh.triangleCount();
  const bool small = vertices <= 65536;
  out += formatMessage(",\"vertexCount\":", vertices, ",\"triangleCount\":", triangles, ",\"index\":\"",
                       small ? "uint16" : "uint32", "\",\"vertices\":");
  std::string bytes;
  bytes.reserve(static_cast<std::size_t>(12 * vertices));
  for (Index k = 0; k < 3 * vertices; ++k) appendLittleEndian(bytes, m.mesh.vertices.data()[k]);
  appendJsonBase64(out, bytes);
  bytes.clear();
  for (Index k = 0; k < 3 * triangles; ++k) {
    const std::uint32_t index = m.mesh.triangles.data()[k];
    if (small)
      appendLittleEndian(bytes, static_cast<std::uint16_t>(index));
    else
      appendLittleEndian(bytes, index);
  }
  out += ",\"triangles\":";
  appendJsonBase64(out, bytes);
  out += '}';
}

}  // namespace detail

[[nodiscard]] inline std::string viewSceneJson(const ViewScene& scene) {
  std::string out = "{\"format\":\"dse-view\",\"version\":1,\"title\":";
  detail::appendJsonString(out, scene.title(), "the title");
  out += ",\"robot\":";
  detail::appendJsonString(out, scene.robot(), "the robot's links");
  out += ",\"points\":[";
  for (std::size_t i = 0; i < scene.pointNames().size(); ++i) {
    if (i) out += ',';
    detail::appendJsonString(out, scene.pointNames()[i], "a link name");
  }
  out += ']';
  if (!scene.meshes().empty()) {
    out += ",\"posed\":[";
    for (std::size_t i = 0; i < scene.posedPoints().size(); ++i)
      out += formatMessage(i ? "," : "", scene.posedPoints()[i]);
    out += "],\"meshes\":[";
    for (std::size_t i = 0; i < scene.meshes().size(); ++i) {
      if (i) out += ',';
      detail::appendJsonMesh(out, scene.meshes()[i], scene.meshes()[i].frame + 1);
    }
    out += ']';
  }
  if (!scene.notes().empty()) {
    out += ",\"notes\":[";
    for (std::size_t i = 0; i < scene.notes().size(); ++i) {
      out += i ? ",[" : "[";
      detail::appendJsonString(out, scene.notes()[i].link, "a link name");
      out += ',';
      detail::appendJsonString(out, scene.notes()[i].text, "a mesh note");
      out += ']';
    }
    out += ']';
  }
  out += ",\"groups\":[";
  for (std::size_t g = 0; g < scene.groups().size(); ++g) {
    const ViewGroup& group = scene.groups()[g];
    out += g ? ",{\"name\":" : "{\"name\":";
    detail::appendJsonString(out, group.name, "the group name");
    out += ",\"trajectories\":[";
    for (std::size_t t = 0; t < group.trajectories.size(); ++t) {
      const ViewTrajectory& traj = group.trajectories[t];
      out += t ? ",{\"label\":" : "{\"label\":";
      detail::appendJsonString(out, traj.label, "a trajectory label");
      out += formatMessage(",\"steps\":", traj.steps, ",\"xyz\":[");
      for (Index k = 0; k < traj.points.size(); ++k) {
        if (k) out += ',';
        const double x = traj.points.data()[k];
        if (!std::isfinite(x))
          throw NumericalError(formatMessage("viewSceneJson: group '", group.name, "', ", traj.label, ": point ", k / 3,
                                             " is not finite"));
        detail::appendJsonFixed(out, x, 4);
      }
      if (!scene.posedPoints().empty()) {
        out += "],\"quat\":[";
        for (Index k = 0; k < traj.orientations.size(); ++k) {
          if (k) out += ',';
          detail::appendJsonFixed(out, traj.orientations.data()[k], 5);
        }
      }
      out += "],\"figures\":[";
      for (std::size_t f = 0; f < traj.figures.size(); ++f) {
        out += f ? ",[" : "[";
        detail::appendJsonString(out, traj.figures[f].first, "a figure name");
        char value[32];
        std::snprintf(value, sizeof value, ",%.6g]", traj.figures[f].second);
        out += value;
      }
      out += "]}";
    }
    out += "]}";
  }
  out += "]}";
  return out;
}

}  // namespace dse
