# The viewer page in a real browser: Debian's chromium, headless, driven by puppeteer-core from npm
# (tests/browser/package-lock.json, installed by `npm ci` into the build tree; it never downloads a
# browser), under node's test runner. Each test reports itself skipped, with the reason, when
# chromium is not installed (Debian: apt-get install chromium); without node and npm at configure
# time there is no viewer template, and one placeholder test says so.
#   browser.viewer            pages of dse-view: the FR3 and a three-link arm (viewer.test.mjs)
#   browser.meshes            a page of dse-view whose arm has an STL mesh link (meshes.test.mjs)
#   browser.fewshot_episodes  a robomimic file of 10 episodes of different lengths through
#                             dse.convert_episodes and dse-fewshot --view to the page (fewshot_episodes.test.mjs)
find_program(DSE_CHROMIUM NAMES chromium chromium-browser)
set(_skip_message "chromium is not installed|python3-h5py is not installed|SKIP: ")

if(NOT TARGET dse_view_template OR NOT DSE_BUILD_TOOLS)
  add_test(NAME browser.viewer COMMAND ${CMAKE_COMMAND} -E echo
           "SKIP: no viewer page template (node and npm were not found at configure time) or no tools")
  set_tests_properties(browser.viewer PROPERTIES SKIP_REGULAR_EXPRESSION "SKIP: ")
  return()
endif()
if(NOT DSE_CHROMIUM)
  message(STATUS "chromium not found: the browser tests will report themselves skipped (Debian: chromium)")
endif()

set(_work "${CMAKE_CURRENT_BINARY_DIR}/npm")
set(_stamp "${_work}/npm-ci.stamp")
file(MAKE_DIRECTORY "${_work}")
dse_npm_ci("${CMAKE_CURRENT_SOURCE_DIR}" "${_work}" "${_stamp}"
           "npm ci: puppeteer-core for the browser tests (tests/browser/package-lock.json)")
add_custom_target(dse_browser_test_modules DEPENDS "${_stamp}")
add_dependencies(dse_tests dse_browser_test_modules dse_view_template dse_view)

set(_environment
  "DSE_BROWSER_MODULES=${_work}/node_modules"
  "DSE_CHROMIUM=${DSE_CHROMIUM}"
  "DSE_TEST_OUT=${CMAKE_CURRENT_BINARY_DIR}/out"
  "DSE_VIEW_TOOL=$<TARGET_FILE:dse_view>")
add_test(NAME browser.viewer
  COMMAND ${DSE_NODE} --test --test-reporter=spec "${CMAKE_CURRENT_SOURCE_DIR}/viewer.test.mjs")
set_tests_properties(browser.viewer PROPERTIES ENVIRONMENT "${_environment}" TIMEOUT 120
                                               SKIP_REGULAR_EXPRESSION "${_skip_message}")
add_test(NAME browser.meshes
  COMMAND ${DSE_NODE} --test --test-reporter=spec "${CMAKE_CURRENT_SOURCE_DIR}/meshes.test.mjs")
set_tests_properties(browser.meshes PROPERTIES ENVIRONMENT "${_environment}" TIMEOUT 120
                                               SKIP_REGULAR_EXPRESSION "${_skip_message}")

# The episode file's way needs the Python package (dse.convert_episodes, dse.generate_demonstrations),
# which python/ adds after this folder.
if(DSE_BUILD_PYTHON)
  find_package(Python3 COMPONENTS Interpreter REQUIRED)
  add_dependencies(dse_tests dse_fewshot dse_python)
  add_test(NAME browser.fewshot_episodes
    COMMAND ${DSE_NODE} --test --test-reporter=spec "${CMAKE_CURRENT_SOURCE_DIR}/fewshot_episodes.test.mjs")
  set_tests_properties(browser.fewshot_episodes PROPERTIES
    ENVIRONMENT "${_environment};DSE_FEWSHOT_TOOL=$<TARGET_FILE:dse_fewshot>;DSE_PYTHON=${Python3_EXECUTABLE};PYTHONPATH=${PROJECT_BINARY_DIR}/python;PYTHONDONTWRITEBYTECODE=1"
    TIMEOUT 300 SKIP_REGULAR_EXPRESSION "${_skip_message}")
endif()
