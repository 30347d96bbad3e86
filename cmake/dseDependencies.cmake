# The public dependencies of dse, by component, found the same way in the source tree and in the
# installed package (dseConfig.cmake includes this file):
#   core      Eigen 3.4, Threads
#   urdf      + urdfdom, console_bridge
#   ceres     + Ceres 2.1
#   pipeline  + Ceres (the weight search)
#   testing   + GoogleTest (the concepts' property suites in dse/testing)
#   hdf5      + HDF5's C library (robomimic episode files in dse/hdf5; FindHDF5 needs C enabled)
# Each is skipped when its target already exists, so a parent project may provide its own.
#
# dse_find_component_dependencies(<component> <result-variable>): finds what <component> needs;
# the variable is TRUE when all were found, else the missing packages' names. In the source tree
# (not from dseConfig.cmake) a missing dependency is a hard error.

function(dse_find_component_dependencies component result)
  set(missing "")
  if(component STREQUAL "core")
    set(packages "Eigen3 3.4 NO_MODULE|Eigen3::Eigen" "Threads|Threads::Threads")
  elseif(component STREQUAL "urdf")
    # urdfdom installs no version file: no version here.
    set(packages "urdfdom|urdfdom::urdfdom_model" "console_bridge|console_bridge::console_bridge")
  elseif(component STREQUAL "ceres" OR component STREQUAL "pipeline")
    set(packages "Ceres 2.1|Ceres::ceres")
  elseif(component STREQUAL "testing")
    set(packages "GTest|GTest::gtest")
  elseif(component STREQUAL "hdf5")
    set(packages "HDF5 COMPONENTS C|hdf5::hdf5")
  else()
    message(FATAL_ERROR "dse: unknown component '${component}' (core, urdf, ceres, pipeline, testing, hdf5)")
  endif()
  foreach(entry IN LISTS packages)
    string(REGEX REPLACE "\\|.*$" "" arguments "${entry}")
    string(REGEX REPLACE "^.*\\|" "" target "${entry}")
    if(TARGET ${target})
      continue()
    endif()
    separate_arguments(arguments)
    list(GET arguments 0 package)
    if(CMAKE_FIND_PACKAGE_NAME STREQUAL "dse")
      find_package(${arguments} QUIET)
      if(NOT ${package}_FOUND OR NOT TARGET ${target})
        list(APPEND missing ${package})
      endif()
    else()
      find_package(${arguments} REQUIRED)
    endif()
  endforeach()
  if(missing)
    set(${result} "${missing}" PARENT_SCOPE)
  else()
    set(${result} TRUE PARENT_SCOPE)
  endif()
endfunction()
