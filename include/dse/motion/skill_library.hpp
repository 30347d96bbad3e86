#pragma once
// The paper's skills as motion primitives (see motion_primitive.hpp for the offset convention).
//
// Base skills (paper Fig. 3), for axis A in {X, Y, Z} of the base frame:
//   Line<A>    straight line along +A:              position = length * s * e_A
//   Circle<A>  one turn of a circle in the plane normal to A, through the start point:
//              position = radius * ((cos(2 pi turns s) - 1) u + sin(2 pi turns s) v), (u, v, e_A)
//              right-handed (X: u = Y, v = Z; Y: u = Z, v = X; Z: u = X, v = Y)
//   Osc<A>     position fixed, orientation oscillating about A:
//              rotation = amplitude * sin(2 pi cycles s) * e_A
// Novel skills (paper §IV-D, Tables II and III):
//   SpiralX       LineX + CircleX (a helix along X)
//   Step          along X, rising by `height` in Z as a smooth (C1) step in the middle third
//   OscX+LineXZ   a line along (X + Z)/sqrt(2) while oscillating about X
//   S motion      along X, one full sine period sideways in Y (an S)
//   Spring        along X with three tight turns in the YZ plane (a spring)
// Multimodal skill sets are mixtures: each demonstration draws one component (skill_mixture.hpp).
//
// Defaults (metres, radians) are sized for the FR3's workspace around its ready pose: a 15 cm
// line, a 5 cm circle, a 0.35 rad oscillation with two cycles.

#include <algorithm>
#include <cmath>
#include <numbers>
#include <string>
#include <vector>

#include "dse/error.hpp"
#include "dse/motion/motion_primitive.hpp"

namespace dse {

enum class Axis : int { kX = 0, kY = 1, kZ = 2 };

inline const char* axisName(Axis a) {
  static constexpr const char* kNames[] = {"X", "Y", "Z"};
  return kNames[static_cast<int>(a)];
}

inline Eigen::Vector3d unitVector(Axis a) { return Eigen::Vector3d::Unit(static_cast<int>(a)); }

struct Line {
  Eigen::Vector3d direction = Eigen::Vector3d::UnitX();  // unit or not: the offset at s = 1
  PoseOffset operator()(double s) const { return {direction * s, Eigen::Vector3d::Zero()}; }

  static Line along(Axis a, double length = 0.15) { return Line{unitVector(a) * length}; }
};

struct Circle {
  Axis normal = Axis::kX;
  double radius = 0.05;
  double turns = 1.0;
  PoseOffset operator()(double s) const {
    const int n = static_cast<int>(normal);
    const Eigen::Vector3d u = Eigen::Vector3d::Unit((n + 1) % 3), v = Eigen::Vector3d::Unit((n + 2) % 3);
    const double phase = 2.0 * std::numbers::pi * turns * s;
    return {radius * ((std::cos(phase) - 1.0) * u + std::sin(phase) * v), Eigen::Vector3d::Zero()};
  }
};

struct Oscillation {
  Axis axis = Axis::kX;
  double amplitude = 0.35;  // rad
  double cycles = 2.0;
  PoseOffset operator()(double s) const {
    return {Eigen::Vector3d::Zero(), amplitude * std::sin(2.0 * std::numbers::pi * cycles * s) * unitVector(axis)};
  }
};

// Along X by `length`, rising by `height` in Z with a C1 smoothstep over s in [1/3, 2/3].
struct StepMotion {
  double length = 0.15;
  double height = 0.08;
  PoseOffset operator()(double s) const {
    const double u = std::clamp((s - 1.0 / 3.0) * 3.0, 0.0, 1.0);
    return {Eigen::Vector3d(length * s, 0.0, height * u * u * (3.0 - 2.0 * u)), Eigen::Vector3d::Zero()};
  }
};

// Along X by `length` with one sine period of amplitude `width` in Y.
struct SMotion {
  double length = 0.15;
  double width = 0.05;
  PoseOffset operator()(double s) const {
    return {Eigen::Vector3d(length * s, width * std::sin(2.0 * std::numbers::pi * s), 0.0), Eigen::Vector3d::Zero()};
  }
};

inline Skill lineSkill(Axis a) { return makeSkill(std::string("Line") + axisName(a), Line::along(a)); }
inline Skill circleSkill(Axis a) { return makeSkill(std::string("Circle") + axisName(a), Circle{a}); }
inline Skill oscillationSkill(Axis a) { return makeSkill(std::string("Osc") + axisName(a), Oscillation{a}); }

// LineX, LineY, LineZ, CircleX, CircleY, CircleZ, OscX, OscY, OscZ: the order of the paper's Fig. 3.
inline std::vector<Skill> baseSkills() {
  std::vector<Skill> skills;
  for (auto make : {lineSkill, circleSkill, oscillationSkill})
    for (Axis a : {Axis::kX, Axis::kY, Axis::kZ}) skills.push_back(make(a));
  return skills;
}

inline Skill spiralXSkill() { return makeSkill("SpiralX", Line::along(Axis::kX) + Circle{Axis::kX}); }
inline Skill stepSkill() { return makeSkill("Step", StepMotion{}); }
inline Skill oscXLineXZSkill() {
  return makeSkill("OscX+LineXZ", Line{Eigen::Vector3d(1.0, 0.0, 1.0).normalized() * 0.15} + Oscillation{Axis::kX});
}
inline Skill sMotionSkill() { return makeSkill("SMotion", SMotion{}); }
inline Skill springSkill() { return makeSkill("Spring", Line::along(Axis::kX) + Circle{Axis::kX, 0.03, 3.0}); }

// Skills that are not in the paper, made from the same primitives, for checking the pipeline on
// movements nobody tuned it on: a helix rising along Z, a line along Y with a fast small loop, and a
// coil with more cycles than any prior.
inline Skill helixZSkill() { return makeSkill("HelixZ", Line::along(Axis::kZ) + Circle{Axis::kZ}); }
inline Skill loopLineYSkill() { return makeSkill("LoopLineY", Line::along(Axis::kY) + Circle{Axis::kY, 0.025, 2.0}); }
// Twice the cycles of any base skill (the oscillations' two): a coil of four turns rising along Z.
inline Skill coilZSkill() { return makeSkill("CoilZ", Line::along(Axis::kZ) + Circle{Axis::kZ, 0.03, 4.0}); }

// The base skills' parameters varied, for a larger prior library (41 skills):
//   lines along the 26 directions of the cube's faces, edges and corners but +X, +Y and +Z (the
//     base lines), 15 cm: "Line-X", "Line+X+Y", "Line+X-Y+Z", ...;
//   circles of 3 and 7 cm normal to X, Y and Z ("CircleX-r3", ...), and of 5 cm normal to the
//     face diagonals X+Y, X+Z, Y+Z ("Circle+X+Y", ...);
//   oscillations of 1 and 3 cycles ("OscX-1c", "OscX-3c", ...) and of 0.2 rad ("OscX-a20", ...).
inline std::vector<Skill> libraryExtensionSkills() {
  std::vector<Skill> skills;
  const auto signedAxes = [](const Eigen::Vector3i& d) {
    std::string name;
    for (int a = 0; a < 3; ++a)
      if (d[a] != 0) name += std::string(d[a] > 0 ? "+" : "-") + axisName(static_cast<Axis>(a));
    return name;
  };
  for (int x = -1; x <= 1; ++x)
    for (int y = -1; y <= 1; ++y)
      for (int z = -1; z <= 1; ++z) {
        const Eigen::Vector3i d(x, y, z);
        if (d.cwiseAbs().sum() == 0 || (d.cwiseAbs().sum() == 1 && d.sum() == 1)) continue;  // none, or a base line
        skills.push_back(makeSkill("Line" + signedAxes(d), Line{d.cast<double>().normalized() * 0.15}));
      }
  for (Axis a : {Axis::kX, Axis::kY, Axis::kZ})
    for (const int cm : {3, 7})
      skills.push_back(makeSkill(formatMessage("Circle", axisName(a), "-r", cm), Circle{a, cm / 100.0}));
  for (const Eigen::Vector3i& d : {Eigen::Vector3i(1, 1, 0), Eigen::Vector3i(1, 0, 1), Eigen::Vector3i(0, 1, 1)}) {
    const Eigen::Vector3d normal = d.cast<double>().normalized(), u = normal.unitOrthogonal(), v = normal.cross(u);
    skills.push_back(makeSkill("Circle" + signedAxes(d), [=](double s) {
      const double phase = 2.0 * std::numbers::pi * s;
      return PoseOffset{0.05 * ((std::cos(phase) - 1.0) * u + std::sin(phase) * v), Eigen::Vector3d::Zero()};
    }));
  }
  for (Axis a : {Axis::kX, Axis::kY, Axis::kZ}) {
    for (const double cycles : {1.0, 3.0})
      skills.push_back(makeSkill(formatMessage("Osc", axisName(a), "-", cycles, "c"), Oscillation{a, 0.35, cycles}));
    skills.push_back(makeSkill(formatMessage("Osc", axisName(a), "-a20"), Oscillation{a, 0.2, 2.0}));
  }
  return skills;
}

// Two skills for the larger library: a line backwards and up, along (-2, 1, 1), 12 cm (no
// composition of the base lines, all along +X, +Y or +Z, moves backwards; no library line has
// that direction), and a 6 cm circle normal to Y (between the library's 5 and 7 cm).
inline Skill lineBackSkill() {
  return makeSkill("LineBack", Line{Eigen::Vector3d(-2.0, 1.0, 1.0).normalized() * 0.12});
}
inline Skill wideCircleYSkill() { return makeSkill("WideCircleY", Circle{Axis::kY, 0.06}); }

// Every named skill, base, novel and the library extension's, by name ("LineX", "SpiralX", ...);
// InvalidArgument otherwise.
inline Skill skillByName(const std::string& name) {
  std::vector<Skill> all = baseSkills();
  for (auto make : {spiralXSkill, stepSkill, oscXLineXZSkill, sMotionSkill, springSkill, helixZSkill, loopLineYSkill,
                    coilZSkill, lineBackSkill, wideCircleYSkill})
    all.push_back(make());
  for (Skill& skill : libraryExtensionSkills()) all.push_back(std::move(skill));
  std::string known;
  for (auto& skill : all) {
    if (skill.name == name) return skill;
    known += (known.empty() ? "" : ", ") + skill.name;
  }
  throw InvalidArgument(formatMessage("skillByName: unknown skill '", name, "' (known: ", known, ")"));
}

}  // namespace dse
