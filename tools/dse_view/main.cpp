// dse-view: the 3-D viewer page of trajectory files, one self-contained HTML file that opens from
// the file system (dse/view/view_page.hpp): the arm drawn from its URDF, animated over each
// group's trajectories, every flange path a line.
//
//   dse-view --group demos=demos.npy --group dse=out/rollouts-dse.npy --out view.html
//
// Groups are trajectory files (.npy of shape (count, horizon, dof), .npz or .csv:
// dse/persistence/trajectory_dataset_file.hpp), shown in the order given. --figures NAME=FILE.csv
// gives group NAME's per-trajectory figures, shown on hover: a header of figure names, then one
// row of numbers per trajectory.
//
// Links whose URDF visuals name STL meshes are drawn as those meshes (dse/urdf/urdf_meshes.hpp:
// package:// filenames are looked for from the URDF's folder and its parents, then in each
// --mesh-path folder); the others as capsules, the page noting why (a file not found, a format
// other than STL, ...). --no-meshes draws every link as a capsule.
#include <CLI/CLI.hpp>

#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "dse/dse.hpp"
#include "dse/view/view_page.hpp"

namespace {

// "NAME=FILE" as its two parts; InvalidArgument naming the option otherwise.
std::pair<std::string, std::filesystem::path> nameAndFile(const std::string& text, const char* option) {
  const std::size_t eq = text.find('=');
  if (eq == 0 || eq == std::string::npos || eq + 1 == text.size())
    throw dse::InvalidArgument(dse::formatMessage(option, " '", text, "' is not NAME=FILE"));
  return {text.substr(0, eq), text.substr(eq + 1)};
}

// A CSV of figures: a header of names, then one row of numbers per trajectory. ParseError naming
// the file, line and column of anything else.
std::vector<dse::ViewFigure> readFigures(const std::filesystem::path& path) {
  const std::string text = dse::readFile(path);
  std::vector<std::string> lines;
  for (std::size_t at = 0; at < text.size();) {
    std::size_t end = text.find('\n', at);
    if (end == std::string::npos) end = text.size();
    std::string line = text.substr(at, end - at);
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (!line.empty()) lines.push_back(std::move(line));
    at = end + 1;
  }
  if (lines.size() < 2) throw dse::ParseError(path.string() + ": needs a header of figure names and a row of values");
  std::vector<dse::ViewFigure> figures;
  std::size_t pos = 0;
  const std::size_t columns = dse::detail::csvFieldCount(lines[0]);
  for (std::size_t c = 0; c < columns; ++c)
    figures.push_back({std::string(dse::detail::nextCsvField(lines[0], pos)),
                       Eigen::VectorXd(static_cast<dse::Index>(lines.size() - 1))});
  for (std::size_t r = 1; r < lines.size(); ++r) {
    if (dse::detail::csvFieldCount(lines[r]) != columns)
      throw dse::ParseError(dse::formatMessage(path.string(), ": line ", r + 1, " has ",
                                               dse::detail::csvFieldCount(lines[r]), " fields, the header ", columns));
    pos = 0;
    for (std::size_t c = 0; c < columns; ++c) {
      const std::string field(dse::detail::nextCsvField(lines[r], pos));
      char* end = nullptr;
      const double value = std::strtod(field.c_str(), &end);
      if (field.empty() || end != field.c_str() + field.size())
        throw dse::ParseError(dse::formatMessage(path.string(), ": line ", r + 1, ", column ", c + 1, " ('",
                                                 figures[c].name, "'): '", field, "' is not a number"));
      figures[c].values[static_cast<dse::Index>(r - 1)] = value;
    }
  }
  return figures;
}

}  // namespace

int main(int argc, char** argv) try {
  CLI::App app{"dse-view: the 3-D viewer page of trajectory files (one self-contained HTML file)"};
  std::filesystem::path urdf = dse::fr3UrdfPath(), out = "view.html";
  std::string base_link, tip_link, title;
  std::vector<std::string> groups, figure_files;
  std::vector<std::filesystem::path> mesh_path;
  bool no_meshes = false;
  app.add_option("--group", groups, "NAME=FILE: a group of trajectories (.npy/.npz/.csv); repeatable, in order")
      ->required();
  app.add_option("--figures", figure_files,
                 "NAME=FILE.csv: group NAME's figures, a header of names and one row per trajectory; repeatable");
  app.add_option("--urdf", urdf, "robot description (default: the bundled FR3)")->check(CLI::ExistingFile);
  app.add_option("--base-link", base_link, "first link of the chain (default: the URDF's root)");
  app.add_option("--tip-link", tip_link, "last link of the chain (default: the single leaf)");
  app.add_option("--mesh-path", mesh_path,
                 "DIR: where package:// meshes are looked for after the URDF's folder and its parents (a folder of "
                 "packages or a package folder); repeatable")
      ->check(CLI::ExistingDirectory);
  app.add_flag("--no-meshes", no_meshes, "draw every link as a capsule, whatever meshes the URDF names");
  app.add_option("--title", title, "the page's title (default: the robot's name)");
  app.add_option("--out", out, "the page to write")->capture_default_str();
  CLI11_PARSE(app, argc, argv);

  const dse::SerialChain<double> chain = dse::loadUrdfChain(urdf, {.base_link = base_link, .tip_link = tip_link});
  std::map<std::string, std::vector<dse::ViewFigure>> figures;
  for (const std::string& f : figure_files) {
    auto [name, path] = nameAndFile(f, "--figures");
    if (!figures.emplace(name, readFigures(path)).second)
      throw dse::InvalidArgument("--figures " + name + " is given twice");
  }
  dse::LinkMeshes meshes;
  if (!no_meshes) meshes = dse::loadUrdfMeshes(urdf, chain, dse::UrdfMeshOptions{mesh_path});
  dse::ViewScene scene(chain, title.empty() ? urdf.stem().string() : title, std::move(meshes));
  dse::DatasetLoadOptions load;
  load.expected_dof = chain.dof();
  for (const std::string& g : groups) {
    auto [name, path] = nameAndFile(g, "--group");
    const dse::TrajectoryDataset set = dse::loadTrajectoryDataset(path, load);
    const auto found = figures.find(name);
    if (found != figures.end() && found->second.front().values.size() != set.count())
      throw dse::DimensionMismatch(dse::formatMessage("--figures ", name, " has ", found->second.front().values.size(),
                                                      " rows, ", path.string(), " ", set.count(), " trajectories"));
    scene.addGroup(name, set.trajectories(), found == figures.end() ? std::vector<dse::ViewFigure>{} : found->second);
    if (found != figures.end()) figures.erase(found);
  }
  if (!figures.empty()) throw dse::InvalidArgument("--figures " + figures.begin()->first + " names no --group");
  dse::writeViewPage(out, scene);
  std::cout << "wrote " << out.string() << " (" << groups.size() << " groups";
  if (!scene.meshes().empty()) std::cout << ", " << scene.meshes().size() << " link meshes";
  std::cout << ")\n";
  for (const dse::LinkMeshNote& note : scene.notes()) std::cout << "  link " << note.link << ": " << note.text << "\n";
  return 0;
} catch (const dse::Error& e) {
  std::cerr << "dse-view: " << e.what() << "\n";
  return 1;
}
