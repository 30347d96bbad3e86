# A downstream project, exactly as a user writes it.
cmake_minimum_required(VERSION 3.22)
project(dse_consumer LANGUAGES CXX)

if(DSE_SOURCE_DIR)
  add_subdirectory(${DSE_SOURCE_DIR} dse)   # dse as a subproject: its tests etc. stay off
else()
  find_package(dse 0.1 CONFIG REQUIRED)
endif()

add_executable(dse_consumer main.cpp)
target_link_libraries(dse_consumer PRIVATE dse::dse)

# The installed package's viewer template (share/dse/viewer, when dse was built with node and npm):
# the consumer writes a page with it, found without a path.
if(NOT DSE_SOURCE_DIR AND EXISTS "${DSE_DATA_DIR}/viewer/view_template.html")
  target_compile_definitions(dse_consumer PRIVATE DSE_CONSUMER_WRITES_A_VIEW)
endif()
