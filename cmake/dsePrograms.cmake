# What dse's programs share (tools/ and examples/): the command-line target dse_cli (CLI11 and the
# shared option headers of tools/common/, included as "common/<name>.hpp") and the two tests every
# program gets: it answers --help, and it rejects an unknown option, naming it.
find_package(CLI11 REQUIRED)
if(NOT TARGET dse_cli)
  add_library(dse_cli INTERFACE)
  target_link_libraries(dse_cli INTERFACE CLI11::CLI11)
  target_include_directories(dse_cli INTERFACE "${PROJECT_SOURCE_DIR}/tools")
endif()

# dse_add_cli_tests(<target> [<required options>...]): the options a program requires are given
# (any existing file for a path: CLI11 reports a missing one before an unknown one).
function(dse_add_cli_tests program)
  if(NOT TARGET dse_tests)
    return()
  endif()
  add_dependencies(dse_tests ${program})
  add_test(NAME cli.${program}.answers_help COMMAND ${program} --help)
  add_test(NAME cli.${program}.rejects_unknown_option COMMAND ${program} ${ARGN} --no-such-option)
  set_tests_properties(cli.${program}.rejects_unknown_option PROPERTIES PASS_REGULAR_EXPRESSION
                                                                   "not expected: --no-such-option")
endfunction()
