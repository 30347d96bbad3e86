#pragma once
// The Eigen-only part of dse (target dse::core): diffusion, kinematics, MMD-FK, models, training,
// data, motions and the weight objective.

#include "dse/assert.hpp"
#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/rng.hpp"
#include "dse/row_chunks.hpp"
#include "dse/thread_pool.hpp"
#include "dse/version.hpp"

#include "dse/diffusion/any_score_model.hpp"
#include "dse/diffusion/composition.hpp"
#include "dse/diffusion/gaussian_score_model.hpp"
#include "dse/diffusion/noise_schedule.hpp"
#include "dse/diffusion/noise_tape.hpp"
#include "dse/diffusion/sampler.hpp"
#include "dse/diffusion/sampling_plan.hpp"
#include "dse/diffusion/score_model.hpp"
#include "dse/diffusion/timesteps.hpp"

#include "dse/kinematics/dls_ik.hpp"
#include "dse/kinematics/fr3.hpp"
#include "dse/kinematics/kinematic_chain.hpp"
#include "dse/kinematics/serial_chain.hpp"

#include "dse/mmd/fk_features.hpp"
#include "dse/mmd/fk_kernel.hpp"
#include "dse/mmd/gaussian_kernel.hpp"
#include "dse/mmd/kernel.hpp"
#include "dse/mmd/median_heuristic.hpp"
#include "dse/mmd/mmd.hpp"
#include "dse/mmd/permutation_test.hpp"
#include "dse/mmd/rational_quadratic_kernel.hpp"

#include "dse/data/normalizer.hpp"
#include "dse/data/temporal_basis.hpp"
#include "dse/data/trajectory_dataset.hpp"
#include "dse/io/atomic_file.hpp"
#include "dse/io/csv.hpp"
#include "dse/io/npy.hpp"
#include "dse/io/npz.hpp"

#include "dse/io/policy_file.hpp"
#include "dse/models/conv_unet_denoiser.hpp"
#include "dse/models/diffusion_policy.hpp"
#include "dse/models/dit_denoiser.hpp"
#include "dse/models/mlp_denoiser.hpp"
#include "dse/training/ddpm_trainer.hpp"
#include "dse/training/training_progress.hpp"

#include "dse/motion/demonstration_generator.hpp"
#include "dse/motion/motion_primitive.hpp"
#include "dse/motion/skill_library.hpp"
#include "dse/motion/skill_mixture.hpp"

#include "dse/search/composed_mmd_objective.hpp"
#include "dse/search/weight_objective.hpp"
