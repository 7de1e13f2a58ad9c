// The optimisers of the configuration search, behind one interface: a budget of evaluations, a
// seed, and a number of worker threads that evaluate candidates in parallel.
//  - exhaustive: enumeration by joint count with branch and bound on the cost's lower bound
//    (actuators and mass so far); when it finishes within its budget the optimum is certified.
//  - ga: a genetic algorithm with synchronous generations.
//  - sa: simulated annealing, a few neighbours per step evaluated together.
//  - agents: the paper's master-slave agent scheme; a master dispatches candidates to worker
//    agents on the thread pool, each improves its candidate by local moves and reports back
//    asynchronously; the master re-dispatches from what it has heard.
// exhaustive, ga and sa give the same result for a seed whatever the number of workers, threads
// or remote evaluators; the agents' result depends on the order in which reports arrive once
// there are several workers.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "cellvisor/design/evaluate.hpp"

namespace cellvisor::design {

struct Progress {
  std::uint64_t evaluations = 0;
  double seconds = 0.0;
  double best_cost = 0.0;
  std::string best;  // SearchSpace::describe of the best so far
};

// Evaluators in other processes (the MPI ranks of `mpirun -n N cellvisor-design optimize`, see
// docs/design.md), numbered 0 .. count() - 1. A remote evaluation carries the verdict, the cost
// and its terms, but not the per-pose results and joint loads: the optimisers evaluate the
// designs they return once more where they run, so the result is complete.
class RemoteEvaluators {
 public:
  virtual ~RemoteEvaluators() = default;
  virtual int count() const = 0;
  // Evaluates the designs on evaluator `w` and waits for the answers, in the designs' order.
  // Calls for different evaluators may come from different threads at once; for one
  // evaluator, one at a time. Throws std::runtime_error when the evaluator is lost.
  virtual std::vector<Evaluation> evaluate_on(int w, const std::vector<Design>& designs) = 0;
};

struct OptimizeOptions {
  std::uint64_t budget = 0;  // distinct evaluations; 0 = the method's default
  std::uint64_t seed = 1;
  int workers = 1;  // threads evaluating candidates; 0 = every core
  int keep = 5;     // how many of the best designs the result lists
  std::function<void(const Progress&)>
      progress;  // called about once a second, from the caller's thread
  // Stop as soon as a design of this cost or lower is found (benchmarks: time to the optimum).
  double target_cost = -1.0;
  // When set, candidates are evaluated there instead of on `workers` threads: a batch is split
  // into one contiguous share per remote evaluator, and each agent job runs on one of them.
  // Results for a seed are the same as on threads (exhaustive, ga, sa).
  std::shared_ptr<RemoteEvaluators> remote;
};

struct Candidate {
  Design design;
  Evaluation evaluation;
};

struct OptimizeResult {
  std::string method;
  std::vector<Candidate> best;            // cheapest first
  std::uint64_t evaluations = 0;          // distinct designs evaluated
  std::uint64_t evaluations_to_best = 0;  // when the best was first evaluated
  double seconds = 0.0;
  bool certified = false;  // exhaustive only: every design not evaluated was pruned by the bound
  std::uint64_t space_size = 0;  // exhaustive only (0 when not counted)
};

class Optimizer {
 public:
  virtual ~Optimizer() = default;
  virtual std::string name() const = 0;
  virtual OptimizeResult run(const Evaluator& evaluator, const OptimizeOptions& options) const = 0;
};

// "exhaustive", "ga", "sa" or "agents"; throws std::invalid_argument for any other name.
std::unique_ptr<Optimizer> make_optimizer(const std::string& method);
const std::vector<std::string>& optimizer_names();

}  // namespace cellvisor::design
