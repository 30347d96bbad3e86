# The 3-D viewer's page template (dse/view/view_page.hpp): three.js and data/viewer/viewer.js
# bundled by esbuild and inlined into data/viewer/page.html, as <build>/data/viewer/view_template.html.
# The npm packages are the pinned ones of data/viewer/package-lock.json, installed by `npm ci`
# into <build>/viewer-npm (never into the source tree). Without node and npm at configure time the
# template is not built: pages cannot be written (dse::viewTemplatePath says where it looked) and
# the browser tests skip, the rest of the build is unchanged.
#
#   DSE_VIEW_TEMPLATE           the template's path in the build tree
#   dse_view_template           the target that builds it (when node and npm exist)
#   dse_use_view_template(t)    t's sources find the build tree's template (DSE_BUILD_DATA_DIR)
find_program(DSE_NODE NAMES node nodejs)

# `stamp`, made by installing source's package-lock.json into work with `npm ci` (the pinned
# versions, outside the source tree), again whenever source's package files change.
function(dse_npm_ci source work stamp comment)
  add_custom_command(OUTPUT "${stamp}"
    COMMAND ${CMAKE_COMMAND} -E copy_if_different "${source}/package.json" "${source}/package-lock.json" "${work}"
    COMMAND ${DSE_NPM} ci --no-audit --no-fund --loglevel=error
    COMMAND ${CMAKE_COMMAND} -E touch "${stamp}"
    WORKING_DIRECTORY "${work}"
    DEPENDS "${source}/package.json" "${source}/package-lock.json"
    COMMENT "${comment}"
    VERBATIM)
endfunction()
find_program(DSE_NPM npm)
set(DSE_BUILD_DATA_DIR "${PROJECT_BINARY_DIR}/data")
set(DSE_VIEW_TEMPLATE "${DSE_BUILD_DATA_DIR}/viewer/view_template.html")

if(DSE_NODE AND DSE_NPM)
  set(_viewer_source "${PROJECT_SOURCE_DIR}/data/viewer")
  set(_viewer_work "${PROJECT_BINARY_DIR}/viewer-npm")
  set(_viewer_stamp "${_viewer_work}/npm-ci.stamp")
  file(MAKE_DIRECTORY "${_viewer_work}" "${DSE_BUILD_DATA_DIR}/viewer")
  dse_npm_ci("${_viewer_source}" "${_viewer_work}" "${_viewer_stamp}"
             "npm ci: three.js and esbuild for the viewer (data/viewer/package-lock.json)")
  set(_viewer_files viewer.js page.html bundle.mjs)
  list(TRANSFORM _viewer_files PREPEND "${_viewer_source}/" OUTPUT_VARIABLE _viewer_inputs)
  add_custom_command(OUTPUT "${DSE_VIEW_TEMPLATE}"
    COMMAND ${CMAKE_COMMAND} -E copy_if_different ${_viewer_inputs} "${_viewer_work}"
    COMMAND ${DSE_NODE} bundle.mjs "${DSE_VIEW_TEMPLATE}"
    WORKING_DIRECTORY "${_viewer_work}"
    DEPENDS ${_viewer_inputs} "${_viewer_stamp}"
    COMMENT "Bundling the viewer's page template"
    VERBATIM)
  # Part of `all` at the top level only: a project that adds dse as a subdirectory builds it when
  # one of its targets asks for it (dse_use_view_template).
  if(PROJECT_IS_TOP_LEVEL)
    set(_viewer_all ALL)
  endif()
  add_custom_target(dse_view_template ${_viewer_all} DEPENDS "${DSE_VIEW_TEMPLATE}")
  message(STATUS "viewer: the page template is bundled with ${DSE_NODE} and ${DSE_NPM}")
else()
  message(WARNING "node or npm not found: the viewer's page template is not built, so dse-fewshot --view, "
                  "dse-view, dse.write_view and dse::writeViewPage cannot write pages and the browser tests skip "
                  "(install Node.js and npm, then configure again)")
endif()

function(dse_use_view_template target)
  if(TARGET dse_view_template)
    add_dependencies(${target} dse_view_template)
  endif()
  target_compile_definitions(${target} PRIVATE DSE_BUILD_DATA_DIR="${DSE_BUILD_DATA_DIR}")
endfunction()
