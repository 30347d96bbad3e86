#pragma once
// The viewer's page: one self-contained HTML file that draws a ViewScene (dse/view/view_scene.hpp)
// in 3-D, opened from the file system with no server and no network. Its template holds three.js
// and the viewer (data/viewer/), bundled at build time by cmake/dseViewer.cmake into
// viewer/view_template.html; writing a page puts the scene's JSON (dse/view/view_scene_json.hpp)
// at the template's one data marker.
//
//   dse::ViewScene scene(chain, "SpiralX from 5 demos");
//   scene.addGroup("demos", demos.trajectories());
//   scene.addGroup("dse", rollouts, {{"path error [mm]", errors}});
//   dse::writeViewPage("out/view.html", scene);

#include <cstdlib>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include "dse/error.hpp"
#include "dse/io/atomic_file.hpp"
#include "dse/io/read_file.hpp"
#include "dse/kinematics/fr3.hpp"
#include "dse/view/view_scene.hpp"
#include "dse/view/view_scene_json.hpp"

namespace dse {

// Where the template takes the scene: a JSON value inside <script type="application/json">.
inline constexpr std::string_view kViewDataMarker = "@DSE_VIEW_DATA@";

// The bundled template, viewer/view_template.html, in the first of: $DSE_DATA_DIR, the build
// tree's data folder (DSE_BUILD_DATA_DIR, defined for the build tree's programs by
// dse_use_view_template in cmake/dseViewer.cmake) and dse's data directory (DSE_DATA_DIR: the
// installed package's share/dse). IoError naming the paths tried when none has it.
[[nodiscard]] inline std::filesystem::path viewTemplatePath() {
  std::vector<std::filesystem::path> dirs;
  if (const char* env = std::getenv("DSE_DATA_DIR"); env != nullptr && *env != '\0') dirs.emplace_back(env);
#ifdef DSE_BUILD_DATA_DIR
  dirs.emplace_back(DSE_BUILD_DATA_DIR);
#endif
#ifdef DSE_DATA_DIR
  dirs.emplace_back(DSE_DATA_DIR);
#endif
  try {
    return detail::findDataFile("viewer/view_template.html", dirs);
  } catch (const IoError& e) {
    throw IoError(formatMessage(e.what(),
                                ". The template is built with dse (target dse_view_template, which needs node and "
                                "npm at configure time) and installed with it"));
  }
}

// The page of `scene`: `page_template` with its data marker replaced by the scene's JSON.
// ParseError naming `template_name` unless the marker occurs exactly once.
[[nodiscard]] inline std::string renderViewPage(std::string_view page_template, const ViewScene& scene,
                                                std::string_view template_name = "<template>") {
  const std::size_t at = page_template.find(kViewDataMarker);
  if (at == std::string_view::npos)
    throw ParseError(formatMessage(template_name, ": not a viewer page template, it has no ", kViewDataMarker));
  if (page_template.find(kViewDataMarker, at + 1) != std::string_view::npos)
    throw ParseError(formatMessage(template_name, ": holds ", kViewDataMarker, " more than once"));
  std::string page(page_template.substr(0, at));
  page += viewSceneJson(scene);
  page += page_template.substr(at + kViewDataMarker.size());
  return page;
}

// Writes the page of `scene` to `path` atomically (dse/io/atomic_file.hpp). Throws as
// renderViewPage, InvalidArgument for a scene without groups, and IoError for a template that
// cannot be read or a page that cannot be written.
inline void writeViewPage(const std::filesystem::path& path, const ViewScene& scene,
                          const std::filesystem::path& page_template = viewTemplatePath()) {
  if (scene.groups().empty())
    throw InvalidArgument(formatMessage("writeViewPage ", path.string(), ": the scene has no group to draw"));
  writeFileAtomically(path, renderViewPage(readFile(page_template), scene, page_template.string()));
}

}  // namespace dse
