dse_add_tool(dse_replan dse-replan --policy "${PROJECT_SOURCE_DIR}/CMakeLists.txt")
