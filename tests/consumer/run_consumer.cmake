# Builds and runs tests/consumer against dse, either installed into a fresh prefix (MODE=installed)
# or pulled in with add_subdirectory (MODE=subdirectory). Run by ctest with cmake -P.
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
  run(${CMAKE_COMMAND} --install "${DSE_BINARY_DIR}" --prefix "${prefix}")
  run(${CMAKE_COMMAND} -S "${DSE_SOURCE_DIR}/tests/consumer" -B "${build_dir}"
      -DCMAKE_BUILD_TYPE=Release "-DCMAKE_PREFIX_PATH=${prefix}")
elseif(MODE STREQUAL "subdirectory")
  run(${CMAKE_COMMAND} -S "${DSE_SOURCE_DIR}/tests/consumer" -B "${build_dir}"
      -DCMAKE_BUILD_TYPE=Release "-DDSE_SOURCE_DIR=${DSE_SOURCE_DIR}")
else()
  message(FATAL_ERROR "run_consumer.cmake: MODE must be installed or subdirectory, got ${MODE}")
endif()
run(${CMAKE_COMMAND} --build "${build_dir}" -j 2)
run("${build_dir}/dse_consumer")
