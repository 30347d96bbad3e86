#pragma once
// The whole public API of dse. Prefer the component headers to keep compile times down:
//   dse/core.hpp   diffusion, kinematics, MMD-FK, models, data (Eigen only; link dse::core)
//   dse/urdf.hpp   kinematic chains from URDF (link dse::urdf)
//   dse/ceres.hpp  simplex manifold, MMD-FK cost, weight search (link dse::ceres)
//   dse/pipeline.hpp  prior library, model cache, few-shot experiment (link dse::ceres)

#include "dse/ceres.hpp"
#include "dse/core.hpp"
#include "dse/pipeline.hpp"
#include "dse/urdf.hpp"
