#pragma once
// The few-shot pipeline (dse::dse): prior policies trained on generated demonstrations and cached
// on disk, and the experiment that composes them with a few-shot policy (paper §IV).
#include "dse/pipeline/config_text.hpp"
#include "dse/pipeline/few_shot_experiment.hpp"
#include "dse/pipeline/few_shot_members.hpp"
#include "dse/pipeline/few_shot_options.hpp"
#include "dse/pipeline/few_shot_policies.hpp"
#include "dse/pipeline/few_shot_result.hpp"
#include "dse/pipeline/few_shot_sampling.hpp"
#include "dse/pipeline/few_shot_tape.hpp"
#include "dse/pipeline/model_cache.hpp"
#include "dse/pipeline/paired_comparison.hpp"
#include "dse/pipeline/policy_quality.hpp"
#include "dse/pipeline/policy_training.hpp"
#include "dse/pipeline/prior_library.hpp"
#include "dse/pipeline/rollout_figures.hpp"
#include "dse/pipeline/seed_plan.hpp"
