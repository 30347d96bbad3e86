# libFuzzer targets for every reader of outside data (DSE_BUILD_FUZZERS=ON, Clang only); run them
# with scripts/fuzz.sh. The harness bodies live in data_readers.hpp and model_readers.hpp, which
# the replay tests tests/fuzz/replay/*_test.cpp (dse_fuzz_replay_tests) share.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "DSE_BUILD_FUZZERS needs Clang (libFuzzer), not ${CMAKE_CXX_COMPILER_ID}: "
                      "configure with -DCMAKE_CXX_COMPILER=clang++")
endif()

set(_dse_fuzz_sanitizers -fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)

function(dse_add_fuzzer reader library)
  add_executable(${reader}_fuzzer ${reader}_fuzzer.cpp)
  target_link_libraries(${reader}_fuzzer PRIVATE ${library})
  target_compile_options(${reader}_fuzzer PRIVATE -g -fsanitize=fuzzer ${_dse_fuzz_sanitizers})
  target_link_options(${reader}_fuzzer PRIVATE -fsanitize=fuzzer ${_dse_fuzz_sanitizers})
endfunction()

dse_add_fuzzer(npy dse::core)
dse_add_fuzzer(npz dse::core)
dse_add_fuzzer(csv dse::core)
dse_add_fuzzer(urdf dse::urdf)
dse_add_fuzzer(stl dse::urdf)
dse_add_fuzzer(policy dse::urdf)
dse_add_fuzzer(composed_policy dse::urdf)
dse_add_fuzzer(model_cache dse::urdf)

# The generator of the binary seeds under corpus/ (a plain program, not a fuzzer).
add_executable(dse_fuzz_seeds make_seeds.cpp)
target_link_libraries(dse_fuzz_seeds PRIVATE dse::urdf)
target_compile_options(dse_fuzz_seeds PRIVATE ${_dse_fuzz_sanitizers})
target_link_options(dse_fuzz_seeds PRIVATE ${_dse_fuzz_sanitizers})
