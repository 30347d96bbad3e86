#pragma once
// A deliberately broken tree for the layering check's own test: data includes models, a layer
// includes a network, and a header is missing here.
#include "dse/data/upward.hpp"
#include "dse/models/layers/upward.hpp"
