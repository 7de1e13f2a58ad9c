// cellvisor-design under MPI (`mpirun -n N cellvisor-design optimize ...`): rank 0 runs the
// optimiser and ranks 1 .. N-1 evaluate the candidates it sends them. Every rank reads the same
// task and inventory from the same command line. See docs/design.md, "On several machines".
#pragma once

#include <memory>

#include "cellvisor/design/optimize.hpp"

namespace cellvisor::design::mpi {

// Started under an MPI launcher (Open MPI's mpirun sets OMPI_COMM_WORLD_SIZE)?
bool launched();

// MPI for the life of the tool: initialised with MPI_THREAD_MULTIPLE, finalised on destruction.
class Session {
 public:
  Session(int& argc, char**& argv);
  ~Session();
  Session(const Session&) = delete;
  Session& operator=(const Session&) = delete;
  int rank() const { return rank_; }
  int size() const { return size_; }

 private:
  int rank_ = 0;
  int size_ = 1;
};

// Rank 0's view of ranks 1 .. size-1; stops them when destroyed.
std::shared_ptr<RemoteEvaluators> remote_ranks(const Session& session);

// A rank other than 0: evaluates what rank 0 sends until it says stop.
void serve(const Evaluator& evaluator);

// Ends every rank of the run (MPI_Abort), with this exit code.
[[noreturn]] void abort_all(int code);

}  // namespace cellvisor::design::mpi
