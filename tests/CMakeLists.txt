find_package(GTest REQUIRED)
include(GoogleTest)

# `dse_tests` builds what ctest runs, and nothing else (scripts/test.sh builds only this).
add_custom_target(dse_tests)

# tests/ mirrors include/dse: tests/<folder>/ holds the tests of include/dse/<folder>/ (tests/core those
# of the headers directly in include/dse). A few test binaries each take several folders, every
# *.cpp in them, so adding a test file needs no CMake change, and each binary precompiles its heavy
# headers once (one binary per folder would compile and link many more). FOLDERS adds folders;
# SOURCES adds files of other folders (they then belong to this binary only: see
# DSE_OTHER_BINARY_SOURCES); TEST_PROPERTIES are set on every test of the binary.
set(DSE_OTHER_BINARY_SOURCES
  # What the readers construct, in the binary that CI runs under ASan + UBSan (the fuzz replay):
  # the packed kernel's degenerate shapes, and the bfloat16 products of a policy read from a file
  # (the sanitizer build targets no AVX512_BF16, so there they run the portable loop).
  "${CMAKE_CURRENT_SOURCE_DIR}/models/layers/packed_weights_degenerate_test.cpp"
  "${CMAKE_CURRENT_SOURCE_DIR}/models/layers/packed_weights_bf16_test.cpp")
function(dse_add_test_suite name folder)
  cmake_parse_arguments(ARG "" "" "FOLDERS;LIBRARIES;PRECOMPILE;SOURCES;TEST_PROPERTIES" ${ARGN})
  set(_sources "")
  foreach(_folder IN ITEMS ${folder} ${ARG_FOLDERS})
    file(GLOB _folder_sources CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/${_folder}/*.cpp")
    list(APPEND _sources ${_folder_sources})
  endforeach()
  list(REMOVE_ITEM _sources ${DSE_OTHER_BINARY_SOURCES})
  list(TRANSFORM ARG_SOURCES PREPEND "${CMAKE_CURRENT_SOURCE_DIR}/")
  list(APPEND _sources ${ARG_SOURCES})
  if(NOT _sources)
    return()
  endif()
  add_executable(${name} ${_sources})
  add_dependencies(dse_tests ${name})
  target_link_libraries(${name} PRIVATE ${ARG_LIBRARIES} GTest::gmock GTest::gtest_main)
  target_include_directories(${name} PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}")
  # GCC 12 reports hundreds of false -Wmaybe-uninitialized inside Eigen's AVX-512 kernels.
  target_compile_options(${name} PRIVATE -Wall -Wextra -Wpedantic $<$<CXX_COMPILER_ID:GNU>:-Wno-maybe-uninitialized>)
  target_precompile_headers(${name} PRIVATE <gtest/gtest.h> <gmock/gmock.h> <Eigen/Dense> ${ARG_PRECOMPILE})
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT ${DSE_TEST_TIMEOUT} ${ARG_TEST_PROPERTIES})
endfunction()

dse_add_test_suite(dse_core_tests core FOLDERS diffusion search LIBRARIES dse::core)
dse_add_test_suite(dse_data_tests data FOLDERS io motion LIBRARIES dse::core)
dse_add_test_suite(dse_models_tests models FOLDERS models/layers training persistence LIBRARIES dse::core)
# The bfloat16 products' portable loop, which a release build on an AVX512_BF16 CPU never takes: the
# same tests built without the instruction, in a binary of their own (no inline function of it
# meets one compiled with the instruction).
include(CheckCXXCompilerFlag)
check_cxx_compiler_flag(-mno-avx512bf16 DSE_HAVE_NO_AVX512BF16_FLAG)
if(DSE_HAVE_NO_AVX512BF16_FLAG)
  add_executable(dse_portable_bf16_tests models/layers/packed_weights_bf16_test.cpp)
  add_dependencies(dse_tests dse_portable_bf16_tests)
  target_link_libraries(dse_portable_bf16_tests PRIVATE dse::core GTest::gtest_main)
  target_include_directories(dse_portable_bf16_tests PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}")
  target_compile_options(dse_portable_bf16_tests PRIVATE -mno-avx512bf16 -Wall -Wextra -Wpedantic
                                                         $<$<CXX_COMPILER_ID:GNU>:-Wno-maybe-uninitialized>)
  gtest_discover_tests(dse_portable_bf16_tests TEST_PREFIX "portable." DISCOVERY_TIMEOUT 60
                       PROPERTIES TIMEOUT ${DSE_TEST_TIMEOUT})
endif()
# Its oracle needs the file to set a warning option before any include (the file says why).
set_source_files_properties(training/minibatch_noise_test.cpp PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
# Every reader's fuzz seeds and past findings through the fuzzers' own harness (tests/fuzz/*_readers.hpp),
# and the degenerate shapes a reader can hand to the packed kernel: a small binary of its own, so that
# scripts/sanitize.sh asan --quick runs them under ASan + UBSan (undefined behaviour that Release hides).
dse_add_test_suite(dse_fuzz_replay_tests fuzz/replay LIBRARIES dse::urdf
                   SOURCES models/layers/packed_weights_degenerate_test.cpp models/layers/packed_weights_bf16_test.cpp)

# The forward-kinematics oracle: orocos KDL and its URDF parser (test-only). kdl_parser's own CMake
# config drags in ROS' ament machinery, so its library is found directly.
include(dseKdlOracle)
if(TARGET dse_kdl_oracle)
  # Ceres only for ceres::Jet: the chains are checked against autodiff.
  dse_add_test_suite(dse_kinematics_tests kinematics FOLDERS urdf LIBRARIES dse::urdf Ceres::ceres dse_kdl_oracle)
else()
  message(WARNING "orocos KDL / kdl_parser not found: the kinematics tests are not built "
                  "(Debian: liborocos-kdl-dev libkdl-parser-dev)")
endif()

# The viewer's scenes and pages (dse/view); the bundled template too, when node built it.
dse_add_test_suite(dse_view_tests view LIBRARIES dse::urdf)
dse_use_view_template(dse_view_tests)
if(TARGET dse_view_template)
  target_compile_definitions(dse_view_tests PRIVATE DSE_VIEW_TEMPLATE_BUILT)
endif()

# MMD-FK's tests live here for ceres::Jet (the features and kernels are checked against autodiff).
dse_add_test_suite(dse_ceres_tests ceres FOLDERS mmd LIBRARIES dse::dse PRECOMPILE <ceres/manifold.h>)
dse_add_test_suite(dse_pipeline_tests pipeline LIBRARIES dse::dse PRECOMPILE <ceres/manifold.h>)
# The pipeline tests also run the dse-fewshot tool on files, and dse-replan on its composed
# policy, when the tools are built.
if(TARGET dse_pipeline_tests AND DSE_BUILD_TOOLS)
  add_dependencies(dse_tests dse_fewshot dse_replan)
  target_compile_definitions(dse_pipeline_tests PRIVATE DSE_FEWSHOT_TOOL="$<TARGET_FILE:dse_fewshot>"
                                                        DSE_REPLAN_TOOL="$<TARGET_FILE:dse_replan>")
endif()

# robomimic HDF5 episode files (dse::hdf5) written by h5py, not by dse: the fixture
# hdf5.write_episode_files writes them and python/dse/episodes.py's reading of them (the reference)
# into one directory, once (the tests run the script themselves when started outside ctest).
if(TARGET dse::hdf5)
  if(DEFINED Python3_EXECUTABLE)  # cmake/dseSystemPython.cmake: Debian's, which python3-h5py is built for
    set(_dse_h5py_python "${Python3_EXECUTABLE}")
  else()
    find_program(_dse_h5py_python python3)
  endif()
  execute_process(COMMAND "${_dse_h5py_python}" -c "import h5py, numpy" RESULT_VARIABLE _dse_h5py_missing
                  OUTPUT_QUIET ERROR_QUIET)
  if(_dse_h5py_missing)
    message(WARNING "h5py not found for ${_dse_h5py_python}: the HDF5 episode tests are not built (Debian: python3-h5py)")
  else()
    set(_dse_hdf5_files "${CMAKE_CURRENT_BINARY_DIR}/hdf5-files")
    add_test(NAME hdf5.write_episode_files
             COMMAND "${_dse_h5py_python}" "${CMAKE_CURRENT_SOURCE_DIR}/hdf5/write_episode_files.py" "${_dse_hdf5_files}")
    set_tests_properties(hdf5.write_episode_files PROPERTIES FIXTURES_SETUP dse_hdf5_files)
    dse_add_test_suite(dse_hdf5_tests hdf5 LIBRARIES dse::hdf5 TEST_PROPERTIES FIXTURES_REQUIRED dse_hdf5_files)
    target_compile_definitions(dse_hdf5_tests PRIVATE DSE_HDF5_TEST_FILES="${_dse_hdf5_files}"
      DSE_HDF5_PYTHON="${_dse_h5py_python}" DSE_HDF5_WRITER="${CMAKE_CURRENT_SOURCE_DIR}/hdf5/write_episode_files.py")
    # dse-fewshot on the episode files, when the tools are built.
    if(DSE_BUILD_TOOLS)
      add_dependencies(dse_tests dse_fewshot)
      target_compile_definitions(dse_hdf5_tests PRIVATE DSE_FEWSHOT_TOOL="$<TARGET_FILE:dse_fewshot>")
    endif()
  endif()
endif()

# The crash-safety tests' child process (tests/pipeline/crash_safety_test.cpp).
if(TARGET dse_pipeline_tests)
  add_executable(dse_fault_writer fault_writer/fault_writer.cpp)
  target_link_libraries(dse_fault_writer PRIVATE dse::dse)
  target_include_directories(dse_fault_writer PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}/fault_writer")
  add_dependencies(dse_tests dse_fault_writer)
  target_compile_definitions(dse_pipeline_tests PRIVATE DSE_FAULT_WRITER="$<TARGET_FILE:dse_fault_writer>")
endif()

# The layering of include/dse (tests/layering/check_layering.cmake), and the check failing on a
# tree that breaks it.
add_test(NAME layering.include_rules
  COMMAND ${CMAKE_COMMAND} -DDSE_INCLUDE_DIR=${PROJECT_SOURCE_DIR}/include
          -P ${CMAKE_CURRENT_SOURCE_DIR}/layering/check_layering.cmake)
add_test(NAME layering.fails_on_a_broken_tree
  COMMAND ${CMAKE_COMMAND} -DDSE_INCLUDE_DIR=${CMAKE_CURRENT_SOURCE_DIR}/layering/broken
          -P ${CMAKE_CURRENT_SOURCE_DIR}/layering/check_layering.cmake)
set_tests_properties(layering.fails_on_a_broken_tree PROPERTIES PASS_REGULAR_EXPRESSION
  "dse/data/unlisted.hpp: not included by dse/core.hpp.*dse/data/upward.hpp: includes dse/models/mlp_denoiser.hpp.*dse/models/layers/upward.hpp: includes dse/models/mlp_denoiser.hpp")

# No header over 450 lines, no example over 200 (tests/layering/check_sizes.cmake), and the check
# failing where tighter limits are broken.
add_test(NAME layering.sizes
  COMMAND ${CMAKE_COMMAND} -DDSE_SOURCE_DIR=${PROJECT_SOURCE_DIR}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/layering/check_sizes.cmake)
add_test(NAME layering.sizes_fail_when_exceeded
  COMMAND ${CMAKE_COMMAND} -DDSE_SOURCE_DIR=${PROJECT_SOURCE_DIR} -DDSE_MAX_HEADER_LINES=440
          -DDSE_MAX_EXAMPLE_LINES=150 -P ${CMAKE_CURRENT_SOURCE_DIR}/layering/check_sizes.cmake)
set_tests_properties(layering.sizes_fail_when_exceeded PROPERTIES PASS_REGULAR_EXPRESSION
  "conv_unet_denoiser.hpp: 449 lines.*examples/two_gaussians: 175 lines")

# Every header the README's header map names exists (tests/layering/check_readme_headers.cmake),
# and the check failing on a map with a renamed header.
add_test(NAME layering.readme_header_map
  COMMAND ${CMAKE_COMMAND} -DDSE_SOURCE_DIR=${PROJECT_SOURCE_DIR}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/layering/check_readme_headers.cmake)
add_test(NAME layering.readme_header_map_fails_on_a_stale_map
  COMMAND ${CMAKE_COMMAND} -DDSE_SOURCE_DIR=${PROJECT_SOURCE_DIR}
          -DDSE_README=${CMAKE_CURRENT_SOURCE_DIR}/layering/stale_readme/README.md
          -P ${CMAKE_CURRENT_SOURCE_DIR}/layering/check_readme_headers.cmake)
set_tests_properties(layering.readme_header_map_fails_on_a_stale_map PROPERTIES PASS_REGULAR_EXPRESSION
  "names headers that do not exist:[ \n]*composition_of_old.hpp")

# The 3-D viewer page in headless chromium (tests/browser/CMakeLists.txt).
add_subdirectory(browser)

# The sources match .clang-format (when clang-format is installed: Debian's clang-format).
find_program(DSE_CLANG_FORMAT NAMES clang-format clang-format-14)
if(DSE_CLANG_FORMAT)
  add_test(NAME format.clang_format
    COMMAND ${CMAKE_COMMAND} -DCLANG_FORMAT=${DSE_CLANG_FORMAT} -DDSE_SOURCE_DIR=${PROJECT_SOURCE_DIR}
            -P ${CMAKE_CURRENT_SOURCE_DIR}/format/check_format.cmake)
endif()

# The package as a user gets it (tests/consumer/run_consumer.cmake): installed into a prefix and
# found with find_package, the same consumer through add_subdirectory, and a consumer of the core
# component alone on a machine without Ceres or urdfdom. Entries are <test name>:<mode>.
foreach(_consumer installed_package:installed add_subdirectory:subdirectory core_component_alone:core)
  string(REPLACE ":" ";" _parts "${_consumer}")
  list(GET _parts 0 _name)
  list(GET _parts 1 _mode)
  add_test(NAME consumer.${_name}
    COMMAND ${CMAKE_COMMAND}
      -DDSE_BINARY_DIR=${PROJECT_BINARY_DIR}
      -DDSE_SOURCE_DIR=${PROJECT_SOURCE_DIR}
      -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/consumer-${_mode}
      -DMODE=${_mode}
      -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer/run_consumer.cmake)
  set_tests_properties(consumer.${_name} PROPERTIES TIMEOUT ${DSE_TEST_TIMEOUT})
endforeach()
