// Paper Fig. 2, analytically: the scores of two unit-variance Gaussians at (5, 5) and (-5, -5),
// composed with weights w, sample between them, at w1 (5, 5) + w2 (-5, -5).
//
//   two_gaussians [output directory]        (default ./out/two_gaussians)
//
// Exact GaussianScoreModels, cosine schedule T = 100, DDPM with all 100 steps (fixed-small),
// 100 samples per series. Panel 1 samples each Gaussian on its own; panels 2-4 compose them with
// weights 1:1, 2:1 and 1:2 (normalised to the simplex). Panels 2-4 share one noise tape (common
// random numbers), so their clouds differ only through the weights.
//
// Writes, atomically:
//   two_gaussians.csv  columns: panel (1-4), series (individual-1, individual-2, composed),
//                      w1, w2 (the weights of the series), x, y (one sample)
//   two_gaussians.gp   the gnuplot script
//   two_gaussians.png  the 2 x 2 figure, if gnuplot is installed (pngcairo)
// and prints the sample mean of every series.

#include <CLI/CLI.hpp>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <sstream>
#include <string>
#include <vector>

#include "dse/diffusion/composition.hpp"
#include "dse/diffusion/gaussian_score_model.hpp"
#include "dse/diffusion/noise_tape.hpp"
#include "dse/diffusion/sampler.hpp"
#include "dse/diffusion/sampling_plan.hpp"
#include "dse/error.hpp"
#include "dse/io/atomic_file.hpp"

namespace {

namespace fs = std::filesystem;
using dse::Batch;
using Gaussian = dse::GaussianScoreModel<double>;

constexpr int kSamples = 100;

struct Series {
  int panel;
  std::string name;
  Eigen::Vector2d weights;
  Batch<double> samples;
};

template <class Model>
Batch<double> sampleFrom(const Model& model, const dse::SamplingPlan& plan, std::uint64_t seed) {
  const dse::NoiseTape<double> tape(plan, kSamples, 2, seed);
  Batch<double> out(kSamples, 2);
  dse::sample(model, plan, tape, Batch<double>(), out);
  return out;
}

std::string csv(const std::vector<Series>& series) {
  std::ostringstream out;
  out.precision(10);
  out << "panel,series,w1,w2,x,y\n";
  for (const Series& s : series)
    for (dse::Index i = 0; i < s.samples.rows(); ++i)
      out << s.panel << ',' << s.name << ',' << s.weights[0] << ',' << s.weights[1] << ',' << s.samples(i, 0) << ','
          << s.samples(i, 1) << '\n';
  return out.str();
}

// Reads the CSV by file name: gnuplot runs in the output directory.
std::string gnuplotScript(const std::string& png) {
  return R"gp(set terminal pngcairo size 1000,1000 font 'Sans,11'
set output ')gp" +
         png + R"gp('
set datafile separator ','
set key autotitle columnhead
title = "Composing the scores of N((5,5), I) and N((-5,-5), I): DDPM, cosine T = 100, 100 samples"
set multiplot layout 2,2 title title."\n(x: w_1 (5,5) + w_2 (-5,-5))" noenhanced
set size ratio -1
set xrange [-9:9]
set yrange [-9:9]
set grid
unset key
in(p, s) = ($1 == p && strcol(2) eq s)
set title 'Individual distributions'
plot 'two_gaussians.csv' using (in(1, 'individual-1') ? $5 : 1/0):6 with points pt 7 ps 0.6 lc rgb '#1f77b4', \
     '' using (in(1, 'individual-2') ? $5 : 1/0):6 with points pt 7 ps 0.6 lc rgb '#d62728'
# The black cross marks w1 (5, 5) + w2 (-5, -5).
set title 'Weights 1:1'
set label 1 at 0, 0 point pt 2 ps 2.5 lw 2 lc rgb 'black' front
plot 'two_gaussians.csv' using (in(2, 'composed') ? $5 : 1/0):6 with points pt 7 ps 0.6 lc rgb '#7f3f98'
set title 'Weights 2:1'
set label 1 at 5.0/3, 5.0/3 point pt 2 ps 2.5 lw 2 lc rgb 'black' front
plot 'two_gaussians.csv' using (in(3, 'composed') ? $5 : 1/0):6 with points pt 7 ps 0.6 lc rgb '#4f5fb0'
set title 'Weights 1:2'
set label 1 at -5.0/3, -5.0/3 point pt 2 ps 2.5 lw 2 lc rgb 'black' front
plot 'two_gaussians.csv' using (in(4, 'composed') ? $5 : 1/0):6 with points pt 7 ps 0.6 lc rgb '#b04f6f'
unset multiplot
)gp";
}

std::string quoteForShell(const std::string& s) {
  std::string out = "'";
  for (const char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

std::string readFile(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw dse::IoError(dse::formatMessage(path.string(), ": cannot read the file gnuplot wrote"));
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// Renders the PNG through a temporary that is then written atomically; false if gnuplot is missing.
bool plot(const fs::path& dir) {
  if (std::system("command -v gnuplot > /dev/null 2>&1") != 0) return false;
  const fs::path tmp = dir / "two_gaussians.png.gnuplot";
  dse::writeFileAtomically(dir / "two_gaussians.gp", gnuplotScript(tmp.filename().string()));
  const std::string command = "cd " + quoteForShell(dir.string()) + " && gnuplot two_gaussians.gp";
  if (std::system(command.c_str()) != 0) {
    fs::remove(tmp);
    throw dse::IoError(dse::formatMessage("gnuplot failed on ", (dir / "two_gaussians.gp").string()));
  }
  const std::string png = readFile(tmp);
  fs::remove(tmp);
  dse::writeFileAtomically(dir / "two_gaussians.png", png);
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"two_gaussians: the paper's Fig. 2, composing the exact scores of two Gaussians"};
  fs::path dir = "out/two_gaussians";
  app.add_option("dir", dir, "output directory")->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  try {
    std::error_code ec;
    fs::create_directories(dir, ec);
    if (ec) throw dse::IoError(dse::formatMessage(dir.string(), ": cannot create the directory: ", ec.message()));

    const auto schedule = dse::BetaSchedule::cosine(100);
    const Gaussian first(schedule, Eigen::Vector2d(5, 5), Eigen::Vector2d(1, 1));
    const Gaussian second(schedule, Eigen::Vector2d(-5, -5), Eigen::Vector2d(1, 1));
    const auto plan = dse::makeDdpmPlan(schedule);

    std::vector<Series> series;
    series.push_back({1, "individual-1", {1, 0}, sampleFrom(first, plan, 1)});
    series.push_back({1, "individual-2", {0, 1}, sampleFrom(second, plan, 2)});
    const Eigen::Vector2d ratios[] = {{1, 1}, {2, 1}, {1, 2}};
    for (int p = 0; p < 3; ++p) {
      const Eigen::Vector2d w = ratios[p] / ratios[p].sum();
      series.push_back({p + 2, "composed", w, sampleFrom(dse::Composition(w, first, second), plan, 3)});
    }

    dse::writeFileAtomically(dir / "two_gaussians.csv", csv(series));
    std::printf("%-6s %-13s %-15s %-19s %s\n", "panel", "series", "weights", "sample mean", "w1 (5,5) + w2 (-5,-5)");
    for (const Series& s : series) {
      const Eigen::RowVector2d mean = s.samples.colwise().mean();
      const double expected = 5 * s.weights[0] - 5 * s.weights[1];
      std::printf("%-6d %-13s (%.3f, %.3f) (%6.3f, %6.3f)    (%.3f, %.3f)\n", s.panel, s.name.c_str(), s.weights[0],
                  s.weights[1], mean[0], mean[1], expected, expected);
    }
    std::printf("wrote %s\n", (dir / "two_gaussians.csv").string().c_str());
    if (plot(dir))
      std::printf("wrote %s\n", (dir / "two_gaussians.png").string().c_str());
    else
      std::printf("gnuplot not found: no PNG (install gnuplot-nox; the CSV has the samples)\n");
    return 0;
  } catch (const dse::Error& e) {
    std::fprintf(stderr, "two_gaussians: %s\n", e.what());
    return 1;
  }
}
