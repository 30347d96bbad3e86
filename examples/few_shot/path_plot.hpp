#pragma once
// End-effector paths of trajectory sets as gnuplot data and a PNG of side-by-side panels.
#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "dse/batch.hpp"
#include "dse/io/atomic_file.hpp"
#include "dse/kinematics/serial_chain.hpp"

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

}  // namespace few_shot
