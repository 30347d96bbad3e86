add_executable(few_shot main.cpp)
target_link_libraries(few_shot PRIVATE dse::dse dse_cli)
# mpirun -n N few_shot ...: each rank trains its share of the priors and members (optional).
option(DSE_WITH_MPI "few_shot spreads its training over MPI ranks when MPI is found" ON)
if(DSE_WITH_MPI)
  find_package(MPI COMPONENTS CXX QUIET)
endif()
if(MPI_CXX_FOUND)
  target_link_libraries(few_shot PRIVATE MPI::MPI_CXX)
  target_compile_definitions(few_shot PRIVATE DSE_WITH_MPI=1)
  # tests/mpi: the same models, bit for bit, as one process.
  if(TARGET dse_tests AND MPIEXEC_EXECUTABLE)
    add_dependencies(dse_tests few_shot)
    add_test(NAME mpi.same_models_as_one_process
             COMMAND ${PROJECT_SOURCE_DIR}/tests/mpi/same_models_as_one_process.sh $<TARGET_FILE:few_shot>
                     ${MPIEXEC_EXECUTABLE})
    set_tests_properties(mpi.same_models_as_one_process PROPERTIES TIMEOUT ${DSE_TEST_TIMEOUT} SKIP_RETURN_CODE 77)
  endif()
else()
  message(STATUS "MPI not found: few_shot runs as one process (Debian: openmpi-bin libopenmpi-dev)")
endif()
dse_use_view_template(few_shot)
dse_add_cli_tests(few_shot)
