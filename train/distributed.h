// The processes of one data-parallel training run (docs/distributed.md): MPI when the process was started by
// an MPI launcher (mpirun, mpiexec, srun) and the build has MPI, else a single process. The trainer asks this
// for its rank and world size, averages gradients with allreduceSum over one flat host bucket, and agrees on
// errors so that no rank is left waiting in a collective.
//
//   std::shared_ptr<train::Comm> comm = train::worldComm();   // MPI_Init_thread on first use under mpirun
//   cfg.comm = comm;  train::runTraining(cfg);                 // rank 0 writes, every rank trains
//   train::shutdownWorld();                                    // MPI_Finalize (also at exit)
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "runtime/error.h"

namespace endodepth::train {

class Comm {
 public:
  virtual ~Comm() = default;
  virtual int rank() const = 0;
  virtual int size() const = 0;
  virtual int localRank() const = 0;  // among the ranks on this machine
  virtual std::string describe() const = 0;

  // In place, over every rank; every rank must call it with the same count.
  virtual void allreduceSum(float* data, std::size_t n) = 0;
  virtual void allreduceSum(double* data, std::size_t n) = 0;
  // Every rank's string, in rank order.
  virtual std::vector<std::string> allgather(const std::string& s) = 0;
  virtual void barrier() = 0;
  // Ends every rank of the job at once, with `code` as the exit status (MPI_Abort); never returns.
  [[noreturn]] virtual void abort(int code) = 0;

  bool distributed() const { return size() > 1; }
};

// An error every rank raised together (agree(), a non-finite loss seen through a reduction): each rank can end
// normally with exit status 1; only rank 0 needs to print it.
class CollectiveError : public Error {
 public:
  using Error::Error;
};

// Collective: every rank calls it with its own error text (empty = fine). When any rank's text is non-empty,
// every rank throws the same CollectiveError naming the rank(s) and their messages.
void agree(Comm& comm, const std::string& error);

// True when this build has MPI support (CMake found MPI).
bool builtWithMpi();
// True when an MPI launcher started this process (Open MPI's, MPICH's / PMI, Slurm's srun with PMI).
bool launchedByMpi();

// The run's communicator: MPI's world when launchedByMpi() and builtWithMpi() (initialised on the first call),
// else a single process. Under a launcher without MPI support in the build this throws, naming the problem.
std::shared_ptr<Comm> worldComm();
// One process (rank 0 of 1).
std::shared_ptr<Comm> singleProcess();
// Finalises MPI if worldComm() initialised it (idempotent; also done at exit).
void shutdownWorld();

// FNV-1a over float data: the weight checksum that the ranks compare (--check-weights-every).
std::uint64_t checksum(const std::vector<float>& data, std::uint64_t seed = 1469598103934665603ULL);

}  // namespace endodepth::train
