#pragma once
// End-effector paths of trajectory sets as gnuplot data and a PNG of side-by-side panels, and the
// same panels on the 3-D viewer's page.
#include <algorithm>
#include <cctype>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "dse/batch.hpp"
#include "dse/io/atomic_file.hpp"
#include "dse/kinematics/serial_chain.hpp"
#include "dse/pipeline/rollout_figures.hpp"
#include "dse/view/view_page.hpp"

namespace few_shot {

struct PathPanel {
  std::string title;
  dse::Batch<double> trajectories;  // count x horizon * dof
};

// Writes <stem>.dat (one gnuplot index per panel, a blank line between paths), <stem>.gp, and
// runs gnuplot for <stem>.png: x-z side views, `count` paths per panel, `columns` panels a row (0: all
// in one row). Returns whether the PNG was drawn (false: gnuplot is missing; the data file is still there).
inline bool plotPaths(const dse::SerialChain<double>& chain, dse::Index horizon, const std::vector<PathPanel>& panels,
                      dse::Index count, const std::filesystem::path& stem, std::size_t columns = 0) {
  const dse::Index dof = chain.dof();
  std::string data = "# x y z of the tip per waypoint; one index per panel, a blank line between paths\n";
  auto d = chain.makeData();
  for (const PathPanel& panel : panels) {
    for (dse::Index i = 0; i < std::min(count, panel.trajectories.rows()); ++i) {
      for (dse::Index k = 0; k < horizon; ++k) {
        const Eigen::VectorXd q = panel.trajectories.row(i).segment(k * dof, dof).transpose();
        const Eigen::Vector3d p = chain.tipPose(d, q).translation();
        data += dse::formatMessage(p.x(), " ", p.y(), " ", p.z(), "\n");
      }
      data += "\n";
    }
    data += "\n";
  }
  const std::string dat = stem.string() + ".dat", png = stem.string() + ".png", gp = stem.string() + ".gp";
  dse::writeFileAtomically(dat, data);
  const std::size_t cols = columns == 0 ? panels.size() : std::min(columns, panels.size());
  const std::size_t rows = (panels.size() + cols - 1) / cols;
  std::string script =
      dse::formatMessage("set terminal pngcairo size ", 400 * cols, ",", 420 * rows, "\nset output '", png,
                         "'\nset multiplot layout ", rows, ",", cols, "\nset xlabel 'x [m]'\nset ylabel 'z [m]'\n");
  for (std::size_t i = 0; i < panels.size(); ++i)
    script += dse::formatMessage("set title '", panels[i].title, "'\nplot '", dat, "' index ", i,
                                 " u 1:3 w l lw 1.5 notitle\n");
  script += "unset multiplot\n";
  dse::writeFileAtomically(gp, script);
  return std::system(("gnuplot '" + gp + "' 2>/dev/null").c_str()) == 0;
}

// A file name's stem for a skill's name: every character but letters and digits an underscore.
inline std::string fileStem(std::string name) {
  for (char& c : name)
    if (!std::isalnum(static_cast<unsigned char>(c))) c = '_';
  return name;
}

// The panels' sets as the viewer's groups `names` (one a panel), with each trajectory's path error
// and MMD-FK share against the reference, and the reference.
inline void writePanelsPage(const dse::SerialChain<double>& chain, const std::vector<PathPanel>& panels,
                            const std::vector<std::string>& names, const dse::TrajectoryDataset& reference,
                            double gamma, const std::filesystem::path& page,
                            const std::filesystem::path& view_template) {
  dse::ViewScene scene(chain, "few_shot: " + panels.front().title);
  for (std::size_t p = 0; p < panels.size(); ++p) {
    const PathPanel& panel = panels[p];
    scene.addGroup(names[p], panel.trajectories,
                   {{"path error to the reference [mm]",
                     1e3 * dse::rolloutPathErrors(chain, panel.trajectories, reference.trajectories())},
                    {"MMD-FK share", dse::mmdShares(chain, panel.trajectories, reference.trajectories(), gamma)}});
  }
  scene.addGroup("reference", reference.trajectories());
  dse::writeViewPage(page, scene, view_template);
}

}  // namespace few_shot
