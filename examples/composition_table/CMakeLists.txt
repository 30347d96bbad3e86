# The paper's Table I: compositions of two priors with weights 1/2, 1/2, scored against each set.
add_executable(composition_table main.cpp)
target_link_libraries(composition_table PRIVATE dse::dse dse_cli)
dse_add_cli_tests(composition_table)
