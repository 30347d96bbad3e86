# The Python package `dse` (DSE_BUILD_PYTHON): the pybind11 extension dse._dse and the pure-Python
# modules beside it, assembled in <build>/python/dse so that PYTHONPATH=<build>/python imports the
# package from the build tree, and installed as the component `python` into a site-packages layout:
#   cmake --install <build> --component python     (scripts/install_python.sh)
# Everything comes from Debian packages: pybind11-dev, python3-dev, python3-numpy, python3-pytest.
include(dsePython)

# Six translation units, one per area of bindings.hpp, each including the umbrella headers it needs
# once. NO_EXTRAS: no LTO (a link of minutes on 2 cores for nothing measurable: the hot loops are
# inside dse).
pybind11_add_module(dse_python MODULE NO_EXTRAS
  src/module.cpp
  src/data_bindings.cpp
  src/kinematics_bindings.cpp
  src/policy_bindings.cpp
  src/search_bindings.cpp
  src/view_bindings.cpp)
set_target_properties(dse_python PROPERTIES
  OUTPUT_NAME _dse
  LIBRARY_OUTPUT_DIRECTORY "${DSE_PYTHON_PACKAGE_DIR}"
  CXX_VISIBILITY_PRESET hidden)
target_link_libraries(dse_python PRIVATE dse::dse)
target_compile_options(dse_python PRIVATE -Wall -Wextra $<$<CXX_COMPILER_ID:GNU>:-Wno-maybe-uninitialized>)
target_compile_definitions(dse_python PRIVATE DSE_VERSION_TEXT="${PROJECT_VERSION}")

# The pure-Python files, copied beside the extension whenever they change.
file(GLOB _dse_python_sources CONFIGURE_DEPENDS
  "${CMAKE_CURRENT_SOURCE_DIR}/dse/*.py" "${CMAKE_CURRENT_SOURCE_DIR}/dse/*.pyi"
  "${CMAKE_CURRENT_SOURCE_DIR}/dse/py.typed")
set(_dse_python_copies)
foreach(_source IN LISTS _dse_python_sources)
  get_filename_component(_name "${_source}" NAME)
  add_custom_command(OUTPUT "${DSE_PYTHON_PACKAGE_DIR}/${_name}"
    COMMAND ${CMAKE_COMMAND} -E copy_if_different "${_source}" "${DSE_PYTHON_PACKAGE_DIR}/${_name}"
    DEPENDS "${_source}" VERBATIM)
  list(APPEND _dse_python_copies "${DSE_PYTHON_PACKAGE_DIR}/${_name}")
endforeach()
# The viewer's page template (cmake/dseViewer.cmake) ships inside the package: dse.write_view finds it
# beside _dse, in the build tree and installed.
if(TARGET dse_view_template)
  add_custom_command(OUTPUT "${DSE_PYTHON_PACKAGE_DIR}/view_template.html"
    COMMAND ${CMAKE_COMMAND} -E copy_if_different "${DSE_VIEW_TEMPLATE}" "${DSE_PYTHON_PACKAGE_DIR}/view_template.html"
    DEPENDS "${DSE_VIEW_TEMPLATE}" dse_view_template VERBATIM)
  list(APPEND _dse_python_copies "${DSE_PYTHON_PACKAGE_DIR}/view_template.html")
  install(FILES "${DSE_VIEW_TEMPLATE}" DESTINATION "${DSE_PYTHON_INSTALL_DIR}/dse" COMPONENT python)
endif()
add_custom_target(dse_python_files DEPENDS ${_dse_python_copies})
add_dependencies(dse_python dse_python_files)

install(TARGETS dse_python LIBRARY DESTINATION "${DSE_PYTHON_INSTALL_DIR}/dse" COMPONENT python)
install(FILES ${_dse_python_sources} DESTINATION "${DSE_PYTHON_INSTALL_DIR}/dse" COMPONENT python)

# ---- Tests -----------------------------------------------------------------------------------
# One ctest entry per file of tests/python, run by Debian's pytest on the package in the build
# tree; `dse_tests` (what scripts/test.sh builds) builds the extension first. A test that needs
# PyTorch skips itself with the message below when python3-torch is not installed, and ctest reports
# it as skipped; so do the ONNX tests without python3-onnx, or without node and onnxruntime-node
# (npm ci --prefix tests/onnx). No bytecode or pytest cache is written into the source tree.
if(DSE_BUILD_TESTS AND TARGET dse_tests)
  add_dependencies(dse_tests dse_python)
  file(GLOB _dse_python_tests CONFIGURE_DEPENDS "${PROJECT_SOURCE_DIR}/tests/python/test_*.py")
  foreach(_test IN LISTS _dse_python_tests)
    get_filename_component(_name "${_test}" NAME_WE)
    add_test(NAME python.${_name}
      COMMAND ${Python3_EXECUTABLE} -m pytest -q -rs -p no:cacheprovider "${_test}"
      WORKING_DIRECTORY "${PROJECT_BINARY_DIR}")
    set_tests_properties(python.${_name} PROPERTIES
      ENVIRONMENT "PYTHONPATH=${PROJECT_BINARY_DIR}/python;PYTHONDONTWRITEBYTECODE=1"
      SKIP_REGULAR_EXPRESSION "python3-(torch|hypothesis|h5py|zarr|onnx) is not installed;onnxruntime-node is not installed"
      TIMEOUT 600)
  endforeach()
  # The example end to end, with a recipe small enough for a test.
  add_test(NAME python.example_few_shot
    COMMAND ${Python3_EXECUTABLE} "${CMAKE_CURRENT_SOURCE_DIR}/examples/few_shot.py" --quick
            --out "${CMAKE_CURRENT_BINARY_DIR}/example-out")
  set_tests_properties(python.example_few_shot PROPERTIES
    ENVIRONMENT "PYTHONPATH=${PROJECT_BINARY_DIR}/python;PYTHONDONTWRITEBYTECODE=1" TIMEOUT 600)
endif()
