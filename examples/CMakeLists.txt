# Every folder under examples/ with a CMakeLists.txt is one example program.

# A command-line tool users install: target `target`, executable `output` (e.g. dse-fewshot).
function(dse_add_tool target output)
  find_package(CLI11 REQUIRED)
  add_executable(${target} main.cpp)
  set_target_properties(${target} PROPERTIES OUTPUT_NAME ${output})
  target_link_libraries(${target} PRIVATE dse::dse CLI11::CLI11)
  if(DSE_INSTALL)
    install(TARGETS ${target} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
  endif()
endfunction()

file(GLOB _example_dirs LIST_DIRECTORIES true CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/*")
foreach(_dir IN LISTS _example_dirs)
  if(IS_DIRECTORY "${_dir}" AND EXISTS "${_dir}/CMakeLists.txt")
    add_subdirectory("${_dir}")
  endif()
endforeach()

# Every program answers --help and rejects an unknown option, naming it (a program's required
# options are given, any existing file: CLI11 reports a missing one first).
if(TARGET dse_tests)
  set(_any_file "${CMAKE_CURRENT_SOURCE_DIR}/CMakeLists.txt")
  set(_required_dse_fewshot --demos ${_any_file})
  set(_required_dse_replan --policy ${_any_file})
  set(_required_dse_view --group demos=${_any_file})
  foreach(_program dse_fewshot dse_replan dse_view few_shot composition_table motions two_gaussians)
    if(TARGET ${_program})
      add_dependencies(dse_tests ${_program})
      add_test(NAME cli.${_program}.answers_help COMMAND ${_program} --help)
      add_test(NAME cli.${_program}.rejects_unknown_option COMMAND ${_program} ${_required_${_program}} --no-such-option)
      set_tests_properties(cli.${_program}.rejects_unknown_option PROPERTIES PASS_REGULAR_EXPRESSION
                                                                       "not expected: --no-such-option")
    endif()
  endforeach()
endif()
