#pragma once
// The Ceres part of dse (target dse::ceres): the simplex manifold, the MMD-FK cost and the weight
// search.

#include "dse/ceres/simplex_manifold.hpp"
#include "dse/ceres/weight_cost.hpp"
#include "dse/ceres/weight_search.hpp"
