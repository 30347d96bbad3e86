#pragma once
// A broad family of smooth task-space motions: what a demonstrated skill may ask of the temporal
// basis, beyond the priors the library happens to hold. Each member is a line of random direction
// and length, plus a circle in a random plane with a random radius and number of turns, plus an
// oscillation about a random axis with a random amplitude and number of cycles; turns and cycles
// are uniform in [0, max_cycles]. The pipeline fits the basis' coefficient standardisation over the
// priors' data and this family, so that a skill with more cycles than any prior still lies inside
// the sampler's clip (dse/pipeline/prior_library.hpp).

#include <cmath>
#include <cstdint>
#include <numbers>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/motion/motion_primitive.hpp"
#include "dse/motion/skill_mixture.hpp"
#include "dse/rng.hpp"

namespace dse {

struct MotionFamilyOptions {
  double max_cycles = 5.0;                      // of the circles and oscillations
  double max_length = 0.15;                     // m, of the lines
  double min_radius = 0.01, max_radius = 0.05;  // m
  double max_amplitude = 0.3;                   // rad, of the oscillations
};

// `count` members, each an equally likely component of the returned mixture, drawn from `seed`.
// InvalidArgument for count < 1 or options outside their domain (negative, or radii out of order).
[[nodiscard]] inline SkillMixture smoothMotionFamily(Index count, std::uint64_t seed,
                                                     const MotionFamilyOptions& o = {}) {
  if (count < 1) throw InvalidArgument(formatMessage("smoothMotionFamily: count = ", count, " < 1"));
  if (!(o.max_cycles >= 0.0 && o.max_length >= 0.0 && o.min_radius >= 0.0 && o.max_radius >= o.min_radius &&
        o.max_amplitude >= 0.0))
    throw InvalidArgument("smoothMotionFamily: options must be >= 0 with min_radius <= max_radius");
  Rng rng(seed);
  const auto direction = [&] {
    Eigen::Vector3d v;
    do v = Eigen::Vector3d(rng.normal(), rng.normal(), rng.normal());
    while (v.norm() < 1e-6);
    return Eigen::Vector3d(v.normalized());
  };
  SkillMixture family{"SmoothMotions", {}, {}};
  for (Index i = 0; i < count; ++i) {
    const Eigen::Vector3d line = direction() * rng.uniform(0.0, o.max_length);
    const Eigen::Vector3d normal = direction();
    const Eigen::Vector3d u = normal.unitOrthogonal(), v = normal.cross(u);
    const double radius = rng.uniform(o.min_radius, o.max_radius), turns = rng.uniform(0.0, o.max_cycles);
    const Eigen::Vector3d axis = direction();
    const double amplitude = rng.uniform(0.0, o.max_amplitude), cycles = rng.uniform(0.0, o.max_cycles);
    family.components.push_back(makeSkill(formatMessage("SmoothMotion", i), [=](double s) {
      const double phase = 2.0 * std::numbers::pi * turns * s;
      return PoseOffset{line * s + radius * ((std::cos(phase) - 1.0) * u + std::sin(phase) * v),
                        amplitude * std::sin(2.0 * std::numbers::pi * cycles * s) * axis};
    }));
    family.probabilities.push_back(1.0);
  }
  return family;
}

}  // namespace dse
