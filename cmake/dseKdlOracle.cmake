# dse_kdl_oracle: orocos KDL + kdl_parser as one imported target, for the tests and benchmarks that
# compare dse's kinematics with an independent implementation. Not part of the installed package.
if(TARGET dse_kdl_oracle)
  return()
endif()
find_package(orocos_kdl QUIET)
find_library(DSE_KDL_PARSER_LIBRARY kdl_parser)
find_path(DSE_KDL_PARSER_INCLUDE_DIR kdl_parser/kdl_parser.hpp)
find_library(DSE_TINYXML2_LIBRARY tinyxml2)
if(orocos_kdl_FOUND AND DSE_KDL_PARSER_LIBRARY AND DSE_KDL_PARSER_INCLUDE_DIR AND DSE_TINYXML2_LIBRARY)
  add_library(dse_kdl_oracle INTERFACE IMPORTED GLOBAL)
  target_include_directories(dse_kdl_oracle SYSTEM INTERFACE
    ${DSE_KDL_PARSER_INCLUDE_DIR} ${orocos_kdl_INCLUDE_DIRS})
  target_link_libraries(dse_kdl_oracle INTERFACE
    ${DSE_KDL_PARSER_LIBRARY} ${orocos_kdl_LIBRARIES} ${DSE_TINYXML2_LIBRARY} urdfdom::urdfdom_model)
  target_compile_definitions(dse_kdl_oracle INTERFACE DSE_HAVE_KDL=1)
endif()
