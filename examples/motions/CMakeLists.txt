# The paper's Fig. 3: the base skills' and the novel skills' paths on the FR3, drawn by gnuplot.
add_executable(motions main.cpp)
find_package(CLI11 REQUIRED)
target_link_libraries(motions PRIVATE dse::core CLI11::CLI11)
