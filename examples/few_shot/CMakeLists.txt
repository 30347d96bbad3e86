find_package(CLI11 REQUIRED)
add_executable(few_shot main.cpp)
target_link_libraries(few_shot PRIVATE dse::dse CLI11::CLI11)
