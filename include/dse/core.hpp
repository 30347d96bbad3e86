#pragma once
// The Eigen-only part of dse (target dse::core).

#include "dse/assert.hpp"
#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/rng.hpp"
#include "dse/thread_pool.hpp"
#include "dse/version.hpp"
#include "dse/diffusion/score_model.hpp"
#include "dse/diffusion/noise_schedule.hpp"
#include "dse/kinematics/kinematic_chain.hpp"
#include "dse/io/atomic_file.hpp"
#include "dse/data/normalizer.hpp"
