#pragma once
// The processes of an `mpirun -n N` launch, each taking its share of a list of tasks (task i is
// rank i mod N's). Outside mpirun (no launcher in the environment) there is one rank and MPI is not
// initialised, so a plain run needs no MPI runtime. Built without MPI, a launch of more than one
// process is refused: every process would do all the work and write the same outputs.
#include <cstdlib>
#include <string>

#include "dse/error.hpp"

#ifdef DSE_WITH_MPI
#include <mpi.h>
#endif

namespace dse_tools {

class ProcessRanks {
 public:
  ProcessRanks(int* argc, char*** argv) {
    const int launched = launchedSize();
#ifdef DSE_WITH_MPI
    if (launched > 0) {
      MPI_Init(argc, argv);
      initialised_ = true;
      MPI_Comm_rank(MPI_COMM_WORLD, &rank_);
      MPI_Comm_size(MPI_COMM_WORLD, &size_);
    }
#else
    (void)argc, (void)argv;
    if (launched > 1)
      throw dse::InvalidArgument(dse::formatMessage("launched as ", launched,
                                                    " processes, but this program was built without MPI "
                                                    "(Debian: libopenmpi-dev, then rebuild)"));
#endif
  }
  ~ProcessRanks() {
#ifdef DSE_WITH_MPI
    if (initialised_) MPI_Finalize();
#endif
  }
  ProcessRanks(const ProcessRanks&) = delete;
  ProcessRanks& operator=(const ProcessRanks&) = delete;

  [[nodiscard]] int rank() const { return rank_; }
  [[nodiscard]] int size() const { return size_; }
  [[nodiscard]] bool mine(std::size_t task) const { return static_cast<int>(task % size_) == rank_; }
  // Every rank waits here until all have arrived (e.g. their models are in the shared cache).
  void barrier() const {
#ifdef DSE_WITH_MPI
    if (initialised_) MPI_Barrier(MPI_COMM_WORLD);
#endif
  }

 private:
  // The launcher's process count (Open MPI, MPICH/PMI), 0 outside one.
  static int launchedSize() {
    for (const char* name : {"OMPI_COMM_WORLD_SIZE", "PMI_SIZE"})
      if (const char* v = std::getenv(name)) return std::atoi(v);
    return 0;
  }
  int rank_ = 0, size_ = 1;
  bool initialised_ = false;
};

}  // namespace dse_tools
