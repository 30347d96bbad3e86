#pragma once
// The Eigen-only part of dse (target dse::core, find_package(dse COMPONENTS core)): every header
// below dse/ but for dse/ceres, dse/urdf, dse/pipeline, dse/testing and dse/hdf5. A check in the
// test suite (tests/layering) fails when a header is missing here.

// the base: errors, batches, weights, random numbers, the thread pool
#include "dse/assert.hpp"
#include "dse/batch.hpp"
#include "dse/erased_value.hpp"
#include "dse/error.hpp"
#include "dse/finite_scan.hpp"
#include "dse/memory_budget.hpp"
#include "dse/rng.hpp"
#include "dse/row_chunks.hpp"
#include "dse/squared_norm.hpp"
#include "dse/thread_pool.hpp"
#include "dse/version.hpp"
#include "dse/weights.hpp"

// io: byte formats: .npy, .npz, CSV, atomic files
#include "dse/io/atomic_file.hpp"
#include "dse/io/crc32.hpp"
#include "dse/io/csv.hpp"
#include "dse/io/csv_field.hpp"
#include "dse/io/little_endian.hpp"
#include "dse/io/npy.hpp"
#include "dse/io/npy_array.hpp"
#include "dse/io/npy_header.hpp"
#include "dse/io/npz.hpp"
#include "dse/io/read_file.hpp"
#include "dse/io/utf32.hpp"

// data: trajectory datasets, the normaliser, temporal bases, waypoints as equations on a sample,
// recorded episodes resampled to a horizon
#include "dse/data/episode_resampling.hpp"
#include "dse/data/normalizer.hpp"
#include "dse/data/prefix_equations.hpp"
#include "dse/data/temporal_basis.hpp"
#include "dse/data/trajectory_dataset.hpp"

// kinematics: kinematic chains, forward kinematics, IK
#include "dse/kinematics/batched_control_points.hpp"
#include "dse/kinematics/chain_geometry.hpp"
#include "dse/kinematics/constant_rotation.hpp"
#include "dse/kinematics/control_point.hpp"
#include "dse/kinematics/control_point_selection.hpp"
#include "dse/kinematics/dls_ik.hpp"
#include "dse/kinematics/fr3.hpp"
#include "dse/kinematics/joint_spec.hpp"
#include "dse/kinematics/kinematic_chain.hpp"
#include "dse/kinematics/lane_sincos.hpp"
#include "dse/kinematics/link_meshes.hpp"
#include "dse/kinematics/serial_chain.hpp"

// mmd: kernels, MMD-FK, the permutation test
#include "dse/mmd/fk_features.hpp"
#include "dse/mmd/fk_kernel.hpp"
#include "dse/mmd/gaussian_kernel.hpp"
#include "dse/mmd/grouped_mmd.hpp"
#include "dse/mmd/kernel.hpp"
#include "dse/mmd/median_heuristic.hpp"
#include "dse/mmd/mmd.hpp"
#include "dse/mmd/permutation_test.hpp"
#include "dse/mmd/rational_quadratic_kernel.hpp"

// diffusion: score models, schedules, compositions, the sampler, its correctors and constraints
#include "dse/diffusion/any_score_model.hpp"
#include "dse/diffusion/composition.hpp"
#include "dse/diffusion/corrector.hpp"
#include "dse/diffusion/energy_score_model.hpp"
#include "dse/diffusion/gaussian_score_model.hpp"
#include "dse/diffusion/linear_constraint.hpp"
#include "dse/diffusion/linearizing_score_model.hpp"
#include "dse/diffusion/noise_schedule.hpp"
#include "dse/diffusion/noise_tape.hpp"
#include "dse/diffusion/sampler.hpp"
#include "dse/diffusion/sampling_plan.hpp"
#include "dse/diffusion/score_model.hpp"
#include "dse/diffusion/score_model_arguments.hpp"
#include "dse/diffusion/timesteps.hpp"

// training: DDPM training
#include "dse/training/adam.hpp"
#include "dse/training/ddpm_loss.hpp"
#include "dse/training/ddpm_trainer.hpp"
#include "dse/training/ddpm_trainer_options.hpp"
#include "dse/training/ema.hpp"
#include "dse/training/gradient_clipping.hpp"
#include "dse/training/learning_rate_schedule.hpp"
#include "dse/training/minibatch_sampler.hpp"
#include "dse/training/plateau_detector.hpp"
#include "dse/training/trainable_model.hpp"
#include "dse/training/training_progress.hpp"

// models: the denoisers and diffusion policies
#include "dse/models/adaptive_layer_norm.hpp"
#include "dse/models/conv1d.hpp"
#include "dse/models/conv_unet_architecture.hpp"
#include "dse/models/conv_unet_denoiser.hpp"
#include "dse/models/denoiser_base.hpp"
#include "dse/models/diffusion_policy.hpp"
#include "dse/models/dit_architecture.hpp"
#include "dse/models/dit_block.hpp"
#include "dse/models/dit_denoiser.hpp"
#include "dse/models/dit_workspace.hpp"
#include "dse/models/elementwise_arguments.hpp"
#include "dse/models/fused_mlp_composition.hpp"
#include "dse/models/gelu.hpp"
#include "dse/models/group_norm.hpp"
#include "dse/models/hyper_parameters.hpp"
#include "dse/models/layer_norm.hpp"
#include "dse/models/linear_layout.hpp"
#include "dse/models/mish.hpp"
#include "dse/models/mlp_architecture.hpp"
#include "dse/models/mlp_denoiser.hpp"
#include "dse/models/multi_head_attention.hpp"
#include "dse/models/packed_weights.hpp"
#include "dse/models/silu.hpp"
#include "dse/models/subnormal_floor.hpp"
#include "dse/models/time_embedding.hpp"
#include "dse/models/time_mlp.hpp"

// motion: motion primitives and demonstration generation
#include "dse/motion/demonstration_generator.hpp"
#include "dse/motion/motion_family.hpp"
#include "dse/motion/motion_primitive.hpp"
#include "dse/motion/skill_library.hpp"
#include "dse/motion/skill_mixture.hpp"

// search: the weight-search objectives
#include "dse/search/composed_mmd_objective.hpp"
#include "dse/search/mean_objective.hpp"
#include "dse/search/weight_objective.hpp"

// persistence: library types on disk: datasets, policies, composed policies
#include "dse/persistence/composed_policy_file.hpp"
#include "dse/persistence/policy_file.hpp"
#include "dse/persistence/trajectory_dataset_file.hpp"

// view: the 3-D viewer's scenes and its self-contained HTML page
#include "dse/view/view_mesh.hpp"
#include "dse/view/view_page.hpp"
#include "dse/view/view_scene.hpp"
#include "dse/view/view_scene_json.hpp"
