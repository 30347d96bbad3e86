#pragma once
// The HDF5 part of dse (target dse::hdf5, only where CMake finds HDF5's C library: Debian's
// libhdf5-dev): robomimic's episode files read as trajectory datasets, resampled to a horizon.

#include "dse/hdf5/episode_file.hpp"
