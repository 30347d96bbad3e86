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

// Every named skill, base and novel, by name ("LineX", "SpiralX", ...); InvalidArgument otherwise.
inline Skill skillByName(const std::string& name) {
  std::vector<Skill> all = baseSkills();
  for (auto make :
       {spiralXSkill, stepSkill, oscXLineXZSkill, sMotionSkill, springSkill, helixZSkill, loopLineYSkill, coilZSkill})
    all.push_back(make());
  std::string known;
  for (auto& skill : all) {
    if (skill.name == name) return skill;
    known += (known.empty() ? "" : ", ") + skill.name;
  }
  throw InvalidArgument(formatMessage("skillByName: unknown skill '", name, "' (known: ", known, ")"));
}

}  // namespace dse
