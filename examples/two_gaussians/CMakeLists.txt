# Paper Fig. 2, analytically: composing the scores of two Gaussians interpolates between them.
add_executable(two_gaussians main.cpp)
find_package(CLI11 REQUIRED)
target_link_libraries(two_gaussians PRIVATE dse::core CLI11::CLI11)
