#pragma once
// Breaks the rule: data sits below models.
#include "dse/models/mlp_denoiser.hpp"
