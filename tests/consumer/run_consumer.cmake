# Builds and runs tests/consumer against dse, either installed into a fresh prefix (MODE=installed)
# or pulled in with add_subdirectory (MODE=subdirectory), and tests/consumer/core against the
# installed package with only its core component (MODE=core). Run by ctest with cmake -P.
foreach(var DSE_BINARY_DIR DSE_SOURCE_DIR WORK_DIR MODE)
  if(NOT DEFINED ${var})
    message(FATAL_ERROR "run_consumer.cmake: ${var} is not set")
  endif()
endforeach()

file(REMOVE_RECURSE "${WORK_DIR}")
set(build_dir "${WORK_DIR}/build")

function(run)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc)
  if(NOT rc EQUAL 0)
    string(REPLACE ";" " " cmd "${ARGN}")
    message(FATAL_ERROR "consumer step failed (${rc}): ${cmd}")
  endif()
endfunction()

if(MODE STREQUAL "installed")
  set(prefix "${WORK_DIR}/prefix")
  run(${CMAKE_COMMAND} --install "${DSE_BINARY_DIR}" --component cxx --prefix "${prefix}")
  run(${CMAKE_COMMAND} -S "${DSE_SOURCE_DIR}/tests/consumer" -B "${build_dir}"
      -DCMAKE_BUILD_TYPE=Release "-DCMAKE_PREFIX_PATH=${prefix}")
elseif(MODE STREQUAL "core")
  # dse::core alone, on a machine without Ceres or urdfdom: their packages are disabled for
  # find_package, and every header of theirs is shadowed by one that is an #error.
  set(prefix "${WORK_DIR}/prefix")
  run(${CMAKE_COMMAND} --install "${DSE_BINARY_DIR}" --component cxx --prefix "${prefix}")
  set(poison "${WORK_DIR}/poisoned-include")
  set(shadowed "")
  foreach(pattern ceres/*.h urdf_model/*.h urdf_parser/*.h urdf_world/*.h urdf_exception/*.h
                  console_bridge/*.h tinyxml.h tinyxml2.h glog/*.h)
    file(GLOB_RECURSE found RELATIVE /usr/include /usr/include/${pattern})
    list(APPEND shadowed ${found})
  endforeach()
  list(LENGTH shadowed count)
  if(count LESS 50)
    message(FATAL_ERROR "found only ${count} Ceres/urdfdom headers under /usr/include to shadow")
  endif()
  foreach(header IN LISTS shadowed)
    file(WRITE "${poison}/${header}" "#error \"dse::core included ${header}\"\n")
  endforeach()
  message(STATUS "shadowed ${count} headers of Ceres, urdfdom, console_bridge, TinyXML and glog")
  run(${CMAKE_COMMAND} -S "${DSE_SOURCE_DIR}/tests/consumer/core" -B "${build_dir}"
      --no-warn-unused-cli -DCMAKE_BUILD_TYPE=Release "-DCMAKE_PREFIX_PATH=${prefix}"
      "-DDSE_POISON_INCLUDE_DIR=${poison}"
      -DCMAKE_DISABLE_FIND_PACKAGE_Ceres=ON -DCMAKE_DISABLE_FIND_PACKAGE_urdfdom=ON
      -DCMAKE_DISABLE_FIND_PACKAGE_console_bridge=ON)
  run(${CMAKE_COMMAND} --build "${build_dir}" -j 2)
  run("${build_dir}/dse_core_consumer")
  return()
elseif(MODE STREQUAL "subdirectory")
  run(${CMAKE_COMMAND} -S "${DSE_SOURCE_DIR}/tests/consumer" -B "${build_dir}"
      -DCMAKE_BUILD_TYPE=Release "-DDSE_SOURCE_DIR=${DSE_SOURCE_DIR}")
else()
  message(FATAL_ERROR "run_consumer.cmake: MODE must be installed, core or subdirectory, got ${MODE}")
endif()
run(${CMAKE_COMMAND} --build "${build_dir}" -j 2)
run("${build_dir}/dse_consumer")
