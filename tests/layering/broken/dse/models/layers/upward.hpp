#pragma once
// Breaks the rule: a layer sits below the networks built from it.
#include "dse/models/mlp_denoiser.hpp"
