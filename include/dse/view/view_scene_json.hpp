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

#include <cmath>
#include <cstdio>
#include <string>
#include <string_view>

#include "dse/error.hpp"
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
  out += "],\"groups\":[";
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
