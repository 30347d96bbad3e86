#pragma once
// A deliberately broken tree for the layering check's own test: data includes models.
#include "dse/data/upward.hpp"
