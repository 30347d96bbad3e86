# Finds the Python interpreter, its headers and pybind11 for the `dse` Python package, and sets
#   DSE_PYTHON_PACKAGE_DIR   <build>/python/dse: the package as it is imported from the build tree
#   DSE_PYTHON_INSTALL_DIR   where the package directory is installed (relative: under the prefix)
#
# The interpreter: dseSystemPython.cmake.
include(dseSystemPython)
find_package(Python3 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
# Python3_FOUND makes pybind11 use FindPython's targets (its "new" mode).
find_package(pybind11 2.6 CONFIG REQUIRED)

set(DSE_PYTHON_PACKAGE_DIR "${PROJECT_BINARY_DIR}/python/dse")

# Debian's interpreter reads local packages from <prefix>/lib/python3.X/dist-packages
# (/usr/local/... is on its sys.path); other builds of CPython use site-packages.
if(Python3_SITEARCH MATCHES "dist-packages")
  set(_dse_site "dist-packages")
else()
  set(_dse_site "site-packages")
endif()
set(DSE_PYTHON_INSTALL_DIR "lib/python${Python3_VERSION_MAJOR}.${Python3_VERSION_MINOR}/${_dse_site}"
  CACHE STRING "Directory the Python package dse/ is installed into (relative: under CMAKE_INSTALL_PREFIX)")
message(STATUS "dse Python package: ${Python3_EXECUTABLE} (${Python3_VERSION}), pybind11 ${pybind11_VERSION}, "
               "installs into ${DSE_PYTHON_INSTALL_DIR}")
