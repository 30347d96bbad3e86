dse_add_tool(dse_fewshot dse-fewshot --demos "${PROJECT_SOURCE_DIR}/CMakeLists.txt")
dse_use_view_template(dse_fewshot)
# robomimic HDF5 episode files for --demos and --prior, where dse::hdf5 is built (DSE_HAS_HDF5).
if(TARGET dse::hdf5)
  target_link_libraries(dse_fewshot PRIVATE dse::hdf5)
endif()
