#pragma once
// Breaks the rule: dse/core.hpp does not include it.
#include "dse/batch.hpp"
