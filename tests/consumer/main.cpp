// A downstream program: includes dse's umbrella header and uses each component once, checking the
// numbers it gets so that a broken install fails the test rather than merely compiling.
#include <dse/dse.hpp>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>

#include "core_checks.hpp"

int main() {
  std::printf("dse %s\n", dse::kVersionString);

  // dse::urdf: the bundled FR3, found without a path; the flange at the ready pose.
  const dse::SerialChain<double> chain = dse::loadUrdfChain(dse::fr3UrdfPath());
  // dse::core on it (core_checks.hpp).
  if (checkCore(chain) != 0) return 1;

  // dse::ceres: a step on the simplex stays on it.
  const dse::SimplexManifold simplex(3);
  const double w[3] = {0.2, 0.3, 0.5}, delta[2] = {10.0, -4.0};
  double out[3];
  if (!simplex.Plus(w, delta, out) || out[0] + out[1] + out[2] != 1.0 || out[0] < 0 || out[1] < 0 || out[2] < 0)
    return 1;
  std::printf("simplex step: %.3f %.3f %.3f\n", out[0], out[1], out[2]);

#ifdef DSE_CONSUMER_WRITES_A_VIEW
  // dse::core's viewer page, its template found in the installed package: three.js and the scene in it.
  dse::ViewScene scene(chain, "consumer");
  scene.addGroup("ready", dse::fr3ReadyPose().transpose().replicate(1, 2));
  const auto page = std::filesystem::temp_directory_path() / "dse_consumer_view.html";
  dse::writeViewPage(page, scene);
  const std::string text = dse::readFile(page);
  std::filesystem::remove(page);
  if (text.size() < 200000 || text.find("\"name\":\"ready\"") == std::string::npos) return 1;
  std::printf("viewer page: %zu bytes\n", text.size());
#endif
  return 0;
}
