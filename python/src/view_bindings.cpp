// dse._dse's viewer part: dse.write_view, the 3-D viewer page of named groups of trajectories, one
// self-contained HTML file that opens from the file system (dse/view/view_page.hpp).
#include <pybind11/stl.h>
#include <pybind11/stl/filesystem.h>

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "bindings.hpp"
#include "dse/urdf/urdf_meshes.hpp"
#include "dse/view/view_page.hpp"
#include "numpy_batch.hpp"

namespace dse_python {

namespace {

// The template the package ships beside _dse (python/CMakeLists.txt copies and installs it), else
// wherever the C++ library finds one (dse::viewTemplatePath).
std::filesystem::path packageTemplate() {
  const auto module_file = py::module_::import("dse._dse").attr("__file__").cast<std::string>();
  const std::filesystem::path beside = std::filesystem::path(module_file).parent_path() / "view_template.html";
  std::error_code error;
  return std::filesystem::is_regular_file(beside, error) ? beside : dse::viewTemplatePath();
}

}  // namespace

void bindView(py::module_& m) {
  m.def(
      "write_view",
      [](const std::filesystem::path& path, const Chain& chain, const py::dict& groups, const py::dict& figures,
         const std::string& title, const std::optional<std::filesystem::path>& page_template,
         const std::optional<std::filesystem::path>& urdf, const std::vector<std::filesystem::path>& mesh_path) {
        dse::LinkMeshes meshes;
        if (urdf) meshes = dse::loadUrdfMeshes(*urdf, chain, dse::UrdfMeshOptions{mesh_path});
        dse::ViewScene scene(chain, title, std::move(meshes));
        for (const auto& [key, value] : groups) {
          const auto name = py::cast<std::string>(key);
          const std::string what = "write_view: group '" + name + "'";
          const Array<double> array = py::isinstance<dse::TrajectoryDataset>(value)
                                          ? py::cast<Array<double>>(value.attr("trajectories"))
                                          : py::cast<Array<double>>(value);
          std::vector<dse::ViewFigure> group_figures;
          if (figures.contains(key))
            for (const auto& [figure, values] : py::cast<py::dict>(figures[key])) {
              const auto figure_name = py::cast<std::string>(figure);
              group_figures.push_back({figure_name, toVector(py::cast<Array<double>>(values),
                                                             (what + ", figure '" + figure_name + "'").c_str())});
            }
          scene.addGroup(name, viewTrajectories(array, what.c_str(), chain.dof()), group_figures);
        }
        for (const auto& [key, value] : figures)
          if (!groups.contains(key))
            throw dse::InvalidArgument("write_view: figures of '" + py::cast<std::string>(key) +
                                       "', which is no group");
        dse::writeViewPage(path, scene, page_template ? *page_template : packageTemplate());
      },
      py::arg("path"), py::arg("chain"), py::arg("groups"), py::kw_only(), py::arg("figures") = py::dict(),
      py::arg("title") = "", py::arg("page_template") = py::none(), py::arg("urdf") = py::none(),
      py::arg("mesh_path") = std::vector<std::filesystem::path>{},
      "Writes the 3-D viewer page of `groups` (name -> trajectories shaped (count, horizon, dof) or a "
      "TrajectoryDataset, drawn in the dict's order) to `path`: one self-contained HTML file that opens from the "
      "file system. figures: group name -> {figure name -> one value per trajectory}, shown on hovering a path. "
      "urdf: the chain's URDF file, whose links' STL meshes are drawn (package:// found from the URDF's folder and "
      "its parents, then the folders of mesh_path); the other links are capsules, the page noting why. "
      "Written atomically; dse.InvalidArgument / dse.DimensionMismatch name the group, trajectory and figure.");
}

}  // namespace dse_python
