# The paper's Table I: compositions of two priors with weights 1/2, 1/2, scored against each set.
find_package(CLI11 REQUIRED)
add_executable(composition_table main.cpp)
target_link_libraries(composition_table PRIVATE dse::dse CLI11::CLI11)
