# The one Python interpreter every Python step of the build uses: the package's extension
# (dsePython.cmake), its pytest runs, the h5py fixtures (tests/) and the browser test that writes a
# robomimic file (tests/browser). On Debian it is /usr/bin/python3, which python3-numpy, python3-h5py
# and python3-pytest are built for; a python3 earlier on PATH (pyenv, a virtualenv) has none of them.
# Set here, in the cache and before any folder looks for Python, so no folder finds another one;
# pass -DPython3_EXECUTABLE to use another interpreter.
if(NOT DEFINED Python3_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python3_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "The Python interpreter dse's Python steps use")
endif()
