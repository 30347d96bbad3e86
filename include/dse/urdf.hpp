#pragma once
// The urdfdom part of dse (target dse::urdf): kinematic chains from URDF files and strings,
// the STL meshes their links name.

#include "dse/urdf/stl_mesh.hpp"
#include "dse/urdf/urdf_chain.hpp"
#include "dse/urdf/urdf_meshes.hpp"
