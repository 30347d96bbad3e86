# Paper Fig. 2, analytically: composing the scores of two Gaussians interpolates between them.
add_executable(two_gaussians main.cpp)
target_link_libraries(two_gaussians PRIVATE dse::core dse_cli)
dse_add_cli_tests(two_gaussians)
