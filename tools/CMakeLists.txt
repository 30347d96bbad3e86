# The programs users install (DSE_BUILD_TOOLS), and the paper's reproduction (few_shot, run by
# scripts/run.sh, not installed): every folder under tools/ with a CMakeLists.txt is one, the
# installed ones declared with dse_add_tool; tools/common/ holds the command-line options they share.
include(dsePrograms)

# dse_add_tool(<target> <executable> [<required options>...]): e.g. dse_fewshot -> dse-fewshot,
# installed into bin/, with the --help and unknown-option tests.
function(dse_add_tool target output)
  add_executable(${target} main.cpp)
  set_target_properties(${target} PROPERTIES OUTPUT_NAME ${output})
  target_link_libraries(${target} PRIVATE dse::dse dse_cli)
  if(DSE_INSTALL)
    install(TARGETS ${target} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
  endif()
  dse_add_cli_tests(${target} ${ARGN})
endfunction()

file(GLOB _tool_dirs LIST_DIRECTORIES true CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/*")
foreach(_dir IN LISTS _tool_dirs)
  if(IS_DIRECTORY "${_dir}" AND EXISTS "${_dir}/CMakeLists.txt")
    add_subdirectory("${_dir}")
  endif()
endforeach()
