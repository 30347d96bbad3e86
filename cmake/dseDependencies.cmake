# The public dependencies of dse, found the same way in the source tree and in the installed
# package (dseConfig.cmake includes this file). Each is skipped when its target already exists, so
# a parent project may provide its own. In the source tree a missing dependency is a hard error;
# in the installed package it makes find_package(dse) report "not found" with the reason.
include(CMakeFindDependencyMacro)

macro(_dse_find_dependency)
  if(CMAKE_FIND_PACKAGE_NAME STREQUAL "dse")
    find_dependency(${ARGN})
  else()
    find_package(${ARGN} REQUIRED)
  endif()
endmacro()

if(NOT TARGET Eigen3::Eigen)
  _dse_find_dependency(Eigen3 3.4 NO_MODULE)
endif()
if(NOT TARGET Threads::Threads)
  _dse_find_dependency(Threads)
endif()
if(NOT TARGET Ceres::ceres)
  _dse_find_dependency(Ceres 2.1)
endif()
if(NOT TARGET urdfdom::urdfdom_model)
  _dse_find_dependency(urdfdom)  # urdfdom installs no version file: no version here
endif()
if(NOT TARGET console_bridge::console_bridge)
  _dse_find_dependency(console_bridge)
endif()
