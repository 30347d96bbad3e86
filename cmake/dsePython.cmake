# Finds the Python interpreter, its headers and pybind11 for the `dse` Python package, and sets
#   DSE_PYTHON_PACKAGE_DIR   <build>/python/dse: the package as it is imported from the build tree
#   DSE_PYTHON_INSTALL_DIR   where the package directory is installed (relative: under the prefix)
#
# The interpreter is the system's: on Debian /usr/bin/python3, which is what `python3` means on a
# fresh machine and what python3-numpy and python3-pytest are built for. A python3 earlier on PATH
# (pyenv, a virtualenv) would otherwise be found first and have neither; pass -DPython3_EXECUTABLE
# to build for another interpreter.
if(NOT DEFINED Python3_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python3_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "The Python interpreter dse's Python package is built for")
endif()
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
