#pragma once
// The urdfdom part of dse (target dse::urdf): kinematic chains from URDF files and strings.

#include "dse/urdf/urdf_chain.hpp"
