// The paper's skills on the FR3 (Fig. 3): the tool-point paths of generated demonstrations of the
// nine base skills as a 3 x 3 panel, and of the novel skills in a second panel, drawn by gnuplot.
//
// Usage: motions [DIR] [COUNT]   (default out/motions, 8 demonstrations per skill; --help)
// Writes DIR/base_skills.{dat,gp,png} and DIR/novel_skills.{dat,gp,png}; the .dat files hold the
// paths as "x y z" rows, each path its own gnuplot data set (two blank lines), COUNT per skill.
#include <CLI/CLI.hpp>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include "dse/core.hpp"

namespace {

// Paths are drawn for a point 10 cm beyond the flange along its z axis, where a tool would be, so
// that the Osc skills (fixed flange position, oscillating orientation) show their motion too.
constexpr double kToolLength = 0.10;

std::string flangePaths(const dse::SerialChain<double>& chain, const dse::TrajectoryDataset& demos) {
  auto data = chain.makeData();
  std::string out;
  const dse::Index n = demos.dof();
  for (dse::Index i = 0; i < demos.count(); ++i) {
    for (dse::Index k = 0; k < demos.horizon(); ++k) {
      const Eigen::VectorXd q = demos.trajectories().row(i).segment(k * n, n).transpose();
      const Eigen::Isometry3d flange = chain.tipPose(data, q);
      const Eigen::Vector3d p = flange * Eigen::Vector3d(0, 0, kToolLength);
      out += dse::formatMessage(p.x(), " ", p.y(), " ", p.z(), "\n");
    }
    out += "\n\n";  // two blank lines: every path is its own gnuplot data set, drawn as its own curve
  }
  return out;
}

void drawPanel(const std::filesystem::path& dir, const std::string& name, const std::vector<dse::SkillMixture>& skills,
               const dse::SerialChain<double>& chain, dse::Index count, int rows, int cols) {
  std::string paths;
  dse::DemonstrationOptions options;
  for (std::size_t s = 0; s < skills.size(); ++s) {
    options.seed = 1000 + s;
    dse::DemonstrationReport report;
    const auto demos = dse::generateDemonstrations(chain, dse::fr3ReadyPose(), skills[s], count, options, &report);
    std::cout << skills[s].name << ": " << report.summary() << "\n";
    paths += flangePaths(chain, demos);
  }
  const std::filesystem::path dat = dir / (name + ".dat"), png = dir / (name + ".png"), gp = dir / (name + ".gp");
  dse::writeFileAtomically(dat, paths);
  std::string script = dse::formatMessage("set terminal pngcairo size ", 420 * cols, ",", 380 * rows, "\nset output '",
                                          png.string(), "'\nset multiplot layout ", rows, ",", cols,
                                          "\nset view 65,35\nset ticslevel 0\nset format '%.2f'\n");
  for (std::size_t s = 0; s < skills.size(); ++s)
    script += dse::formatMessage("set title '", skills[s].name, "'\nsplot '", dat.string(), "' index ", s * count, ":",
                                 (s + 1) * count - 1, " u 1:2:3 w l lw 1.2 notitle\n");
  script += "unset multiplot\n";
  dse::writeFileAtomically(gp, script);
  if (std::system(("gnuplot '" + gp.string() + "' 2>/dev/null").c_str()) == 0)
    std::cout << "wrote " << png.string() << "\n";
  else
    std::cout << "gnuplot not found: wrote " << dat.string() << " and " << gp.string() << " only\n";
}

}  // namespace

int main(int argc, char** argv) try {
  CLI::App app{"motions: the paper's Fig. 3, the tool paths of generated demonstrations of the base and novel skills"};
  std::filesystem::path dir = "out/motions";
  dse::Index count = 8;
  app.add_option("dir", dir, "output directory")->capture_default_str();
  app.add_option("count", count, "demonstrations per skill")->capture_default_str()->check(CLI::Range(1, 1000));
  CLI11_PARSE(app, argc, argv);
  std::filesystem::create_directories(dir);
  const auto chain = dse::fr3Chain<double>();
  std::vector<dse::SkillMixture> base, novel;
  for (auto& skill : dse::baseSkills()) base.push_back(dse::SkillMixture::of(skill));
  for (auto make : {dse::spiralXSkill, dse::stepSkill, dse::oscXLineXZSkill, dse::sMotionSkill, dse::springSkill})
    novel.push_back(dse::SkillMixture::of(make()));
  novel.push_back(dse::linePlusXOrPlusY());
  drawPanel(dir, "base_skills", base, chain, count, 3, 3);
  drawPanel(dir, "novel_skills", novel, chain, count, 2, 3);
  return 0;
} catch (const dse::Error& e) {
  std::cerr << "motions: " << e.what() << "\n";
  return 1;
}
