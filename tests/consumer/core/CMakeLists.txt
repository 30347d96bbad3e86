# A downstream project that uses only dse::core: find_package(dse COMPONENTS core) must need Eigen
# alone. run_consumer.cmake (MODE=core) configures it with Ceres, urdfdom and console_bridge
# disabled for find_package, and puts a tree first on the include path in which every header of
# theirs is an #error: so including one from a core header fails the build.
cmake_minimum_required(VERSION 3.22)
project(dse_core_consumer LANGUAGES CXX)

find_package(dse 0.1 CONFIG REQUIRED COMPONENTS core)
foreach(target dse::ceres dse::urdf dse::pipeline dse::dse Ceres::ceres urdfdom::urdfdom_model)
  if(TARGET ${target})
    message(FATAL_ERROR "find_package(dse COMPONENTS core) defined ${target}")
  endif()
endforeach()

add_executable(dse_core_consumer main.cpp)
target_link_libraries(dse_core_consumer PRIVATE dse::core)
target_include_directories(dse_core_consumer PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}/..")  # core_checks.hpp
if(DSE_POISON_INCLUDE_DIR)
  target_include_directories(dse_core_consumer BEFORE PRIVATE "${DSE_POISON_INCLUDE_DIR}")
endif()
