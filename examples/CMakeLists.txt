# Every folder under examples/ with a CMakeLists.txt is one example program; each gets the --help
# and unknown-option tests (cmake/dsePrograms.cmake).
include(dsePrograms)

file(GLOB _example_dirs LIST_DIRECTORIES true CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/*")
foreach(_dir IN LISTS _example_dirs)
  if(IS_DIRECTORY "${_dir}" AND EXISTS "${_dir}/CMakeLists.txt")
    add_subdirectory("${_dir}")
  endif()
endforeach()
