#pragma once
// The Eigen-only part of dse (target dse::core).

#include "dse/assert.hpp"
#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/rng.hpp"
#include "dse/thread_pool.hpp"
#include "dse/version.hpp"
#include "dse/diffusion/score_model.hpp"
