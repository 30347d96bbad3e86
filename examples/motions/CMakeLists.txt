# The paper's Fig. 3: the base skills' and the novel skills' paths on the FR3, drawn by gnuplot.
add_executable(motions main.cpp)
target_link_libraries(motions PRIVATE dse::core dse_cli)
dse_add_cli_tests(motions)
