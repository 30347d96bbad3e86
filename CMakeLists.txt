cmake_minimum_required(VERSION 3.22)

# The version has one source: include/dse/version.hpp.
file(STRINGS "${CMAKE_CURRENT_SOURCE_DIR}/include/dse/version.hpp" _dse_version_lines
     REGEX "^#define DSE_VERSION_(MAJOR|MINOR|PATCH) [0-9]+$")
foreach(_part MAJOR MINOR PATCH)
  string(REGEX REPLACE ".*#define DSE_VERSION_${_part} ([0-9]+).*" "\\1" DSE_VERSION_${_part}
                       "${_dse_version_lines}")
endforeach()

project(dse
  VERSION ${DSE_VERSION_MAJOR}.${DSE_VERSION_MINOR}.${DSE_VERSION_PATCH}
  DESCRIPTION "Diffusion Score Equilibrium: composing diffusion policies for few-shot movement learning"
  LANGUAGES CXX)

if(NOT DEFINED PROJECT_IS_TOP_LEVEL)
  string(COMPARE EQUAL "${CMAKE_SOURCE_DIR}" "${PROJECT_SOURCE_DIR}" PROJECT_IS_TOP_LEVEL)
endif()

option(DSE_BUILD_TESTS "Build dse's tests" ${PROJECT_IS_TOP_LEVEL})
option(DSE_BUILD_EXAMPLES "Build dse's examples" ${PROJECT_IS_TOP_LEVEL})
option(DSE_BUILD_TOOLS "Build dse's command-line tools (dse-fewshot, dse-replan, dse-view) and the reproduction (few_shot)" ${PROJECT_IS_TOP_LEVEL})
option(DSE_BUILD_BENCHMARKS "Build dse's benchmarks" ${PROJECT_IS_TOP_LEVEL})
option(DSE_INSTALL "Generate dse's install rules" ${PROJECT_IS_TOP_LEVEL})
option(DSE_LONG_TESTS "Also register the long-running tests (minutes each)" OFF)
option(DSE_BUILD_FUZZERS "Build the libFuzzer targets in tests/fuzz (Clang only; scripts/fuzz.sh)" OFF)
option(DSE_BUILD_PYTHON "Build the Python package dse (pybind11; python/) and its tests" OFF)
option(DSE_WITH_HDF5 "Build dse::hdf5 (robomimic HDF5 episode files; HDF5's C library) when HDF5 is found" ON)
# Sanitizer builds run 5-50x slower; their presets raise this.
set(DSE_TEST_TIMEOUT 600 CACHE STRING "Timeout of one test in seconds")

if(PROJECT_IS_TOP_LEVEL)
  set(CMAKE_CXX_EXTENSIONS OFF)
  if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
    set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
  endif()
endif()

include(GNUInstallDirs)
list(APPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_SOURCE_DIR}/cmake")
include(dseDependencies)
foreach(_component core urdf ceres pipeline)
  dse_find_component_dependencies(${_component} _found)
endforeach()
find_package(GTest QUIET)  # only for dse::testing
# HDF5 (Debian: libhdf5-dev) is optional: without it there is no dse::hdf5. FindHDF5 compiles a C
# test program, so C is enabled for it.
if(DSE_WITH_HDF5 AND NOT TARGET hdf5::hdf5)
  include(CheckLanguage)
  check_language(C)
  if(CMAKE_C_COMPILER)
    enable_language(C)
    find_package(HDF5 COMPONENTS C QUIET)
  endif()
endif()

# ---- Targets, one per component, split along dependency lines ---------------------------------
# dse::core      the diffusion core, kinematics, MMD, models, training, data, persistence (Eigen only)
# dse::urdf      + kinematic chains from URDF (urdfdom)
# dse::ceres     + the simplex manifold, the MMD-FK cost and the weight search (Ceres)
# dse::pipeline  + the prior library, the model cache and the few-shot experiment (Ceres)
# dse::hdf5      + robomimic's HDF5 episode files (HDF5's C library), only where HDF5 is found
# dse::dse       everything but dse::hdf5

add_library(dse_core INTERFACE)
add_library(dse::core ALIAS dse_core)
set_target_properties(dse_core PROPERTIES EXPORT_NAME core)
target_compile_features(dse_core INTERFACE cxx_std_20)
target_include_directories(dse_core INTERFACE
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(dse_core INTERFACE Eigen3::Eigen Threads::Threads)
# Where the bundled robot models live; the installed package sets its own path (dseConfig.cmake).
target_compile_definitions(dse_core INTERFACE
  $<BUILD_INTERFACE:DSE_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data">)

add_library(dse_ceres INTERFACE)
add_library(dse::ceres ALIAS dse_ceres)
set_target_properties(dse_ceres PROPERTIES EXPORT_NAME ceres)
target_link_libraries(dse_ceres INTERFACE dse_core Ceres::ceres)

add_library(dse_urdf INTERFACE)
add_library(dse::urdf ALIAS dse_urdf)
set_target_properties(dse_urdf PROPERTIES EXPORT_NAME urdf)
target_link_libraries(dse_urdf INTERFACE dse_core urdfdom::urdfdom_model console_bridge::console_bridge)

add_library(dse_pipeline INTERFACE)
add_library(dse::pipeline ALIAS dse_pipeline)
set_target_properties(dse_pipeline PROPERTIES EXPORT_NAME pipeline)
target_link_libraries(dse_pipeline INTERFACE dse_ceres)

# dse::testing: the property suites of dse/testing, for users' own models, kernels and chains.
if(TARGET GTest::gtest)
  add_library(dse_testing INTERFACE)
  add_library(dse::testing ALIAS dse_testing)
  set_target_properties(dse_testing PROPERTIES EXPORT_NAME testing)
  target_link_libraries(dse_testing INTERFACE dse_core GTest::gtest)
endif()

# dse::hdf5: robomimic's HDF5 episode files (dse/hdf5.hpp). DSE_HAS_HDF5 tells its users it is there.
if(TARGET hdf5::hdf5)
  add_library(dse_hdf5 INTERFACE)
  add_library(dse::hdf5 ALIAS dse_hdf5)
  set_target_properties(dse_hdf5 PROPERTIES EXPORT_NAME hdf5)
  target_link_libraries(dse_hdf5 INTERFACE dse_core hdf5::hdf5)
  target_compile_definitions(dse_hdf5 INTERFACE DSE_HAS_HDF5)
  message(STATUS "dse::hdf5: HDF5 ${HDF5_VERSION}")
elseif(DSE_WITH_HDF5)
  message(STATUS "HDF5's C library not found: no dse::hdf5, and dse-fewshot refuses .hdf5 files (Debian: libhdf5-dev)")
endif()

# The 3-D viewer's page template, bundled from data/viewer with npm's three.js (cmake/dseViewer.cmake).
include(dseViewer)

add_library(dse INTERFACE)
add_library(dse::dse ALIAS dse)
set_target_properties(dse PROPERTIES EXPORT_NAME dse)
target_link_libraries(dse INTERFACE dse_core dse_ceres dse_urdf dse_pipeline)

# ---- Install and export: one export set per component, so find_package(dse COMPONENTS core)
# loads no target that needs Ceres or urdfdom ----------------------------------------------------
if(DSE_INSTALL)
  include(CMakePackageConfigHelpers)
  set(DSE_CMAKE_INSTALL_DIR "${CMAKE_INSTALL_DATADIR}/dse/cmake")
  set(DSE_DATA_INSTALL_DIR "${CMAKE_INSTALL_DATADIR}/dse")

  # The C++ package is the install component "cxx" (the Python package is "python").
  install(DIRECTORY include/dse DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} COMPONENT cxx)
  # data/viewer holds the template's sources; the bundled template is installed in their place.
  install(DIRECTORY data/ DESTINATION ${DSE_DATA_INSTALL_DIR} COMPONENT cxx PATTERN viewer EXCLUDE)
  install(FILES "${DSE_VIEW_TEMPLATE}" DESTINATION ${DSE_DATA_INSTALL_DIR}/viewer COMPONENT cxx OPTIONAL)
  set(_components core urdf ceres pipeline)
  if(TARGET dse_testing)
    list(APPEND _components testing)
  endif()
  if(TARGET dse_hdf5)
    list(APPEND _components hdf5)
  endif()
  foreach(_component IN LISTS _components)
    install(TARGETS dse_${_component} EXPORT dse-${_component} COMPONENT cxx)
    install(EXPORT dse-${_component} NAMESPACE dse:: FILE dse-${_component}-targets.cmake
            DESTINATION ${DSE_CMAKE_INSTALL_DIR} COMPONENT cxx)
  endforeach()
  install(TARGETS dse EXPORT dse-all COMPONENT cxx)
  install(EXPORT dse-all NAMESPACE dse:: FILE dse-all-targets.cmake DESTINATION ${DSE_CMAKE_INSTALL_DIR}
          COMPONENT cxx)

  configure_package_config_file(cmake/dseConfig.cmake.in
    "${CMAKE_CURRENT_BINARY_DIR}/dseConfig.cmake"
    INSTALL_DESTINATION ${DSE_CMAKE_INSTALL_DIR}
    PATH_VARS DSE_DATA_INSTALL_DIR)
  write_basic_package_version_file("${CMAKE_CURRENT_BINARY_DIR}/dseConfigVersion.cmake"
    COMPATIBILITY SameMinorVersion ARCH_INDEPENDENT)
  install(FILES
    "${CMAKE_CURRENT_BINARY_DIR}/dseConfig.cmake"
    "${CMAKE_CURRENT_BINARY_DIR}/dseConfigVersion.cmake"
    cmake/dseDependencies.cmake
    DESTINATION ${DSE_CMAKE_INSTALL_DIR} COMPONENT cxx)
endif()

# ---- Tests, Python package, examples, benchmarks ---------------------------------------------
include(dseSystemPython)  # before tests/ and python/: both run Python
if(DSE_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(DSE_BUILD_PYTHON)
  add_subdirectory(python)  # after tests: its pytest runs join dse_tests and ctest
endif()
if(DSE_BUILD_TOOLS)
  add_subdirectory(tools)
endif()
if(DSE_BUILD_EXAMPLES)
  add_subdirectory(examples)
endif()
if(DSE_BUILD_BENCHMARKS)
  add_subdirectory(benchmarks)
endif()
if(DSE_BUILD_FUZZERS)
  add_subdirectory(tests/fuzz)
endif()
