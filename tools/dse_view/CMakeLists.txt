dse_add_tool(dse_view dse-view --group "demos=${PROJECT_SOURCE_DIR}/CMakeLists.txt")
dse_use_view_template(dse_view)
