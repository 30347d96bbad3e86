find_package(benchmark REQUIRED)
include(dseKdlOracle)

# Every benchmarks/*.cpp is one Google Benchmark binary, dse_bench_<file name>. Benchmarks read the
# pinned workload from shared/bench/reference.json through DSE_REFERENCE_WORKLOAD (reference_workload.hpp).
set(DSE_REFERENCE_WORKLOAD "${PROJECT_SOURCE_DIR}/../shared/bench/reference.json" CACHE FILEPATH
    "The pinned benchmark workload")
file(GLOB _bench_sources CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/*.cpp")
foreach(_src IN LISTS _bench_sources)
  get_filename_component(_name "${_src}" NAME_WE)
  add_executable(dse_bench_${_name} "${_src}")
  target_link_libraries(dse_bench_${_name} PRIVATE dse::dse benchmark::benchmark)
  target_include_directories(dse_bench_${_name} PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}")
  target_compile_definitions(dse_bench_${_name} PRIVATE
    DSE_REFERENCE_WORKLOAD="${DSE_REFERENCE_WORKLOAD}")
  if(_name STREQUAL "kinematics" AND TARGET dse_kdl_oracle)
    target_link_libraries(dse_bench_${_name} PRIVATE dse_kdl_oracle)
  endif()
endforeach()
