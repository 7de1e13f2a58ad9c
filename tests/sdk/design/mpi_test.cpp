// cellvisor-design under Open MPI's mpirun, as separate processes on this machine: the
// deterministic methods give the same designs with 1 and 3 ranks as on threads, and a worker
// rank killed mid-run ends the whole run with mpirun naming the rank (docs/design.md, "On
// several machines").
#include <gtest/gtest.h>
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>
#include <string>
#include <thread>

#include "support/run.hpp"

using cellvisor::test::read_file;
using cellvisor::test::run;
using nlohmann::json;
namespace fs = std::filesystem;

namespace {

const std::string kTool = CELLVISOR_DESIGN_EXE;
const std::string kMpirun = CELLVISOR_MPIRUN;
const fs::path kCells = fs::path(CELLVISOR_SOURCE_DIR) / "cells";
const std::string kTask = (kCells / "tasks" / "light-machining-pick.json").string();
const std::string kInventory = (kCells / "inventories" / "table4.json").string();

// mpirun as root (CI runs as root) with more ranks than cores.
std::string mpirun(int ranks) {
  return "OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 " + kMpirun + " -n " +
         std::to_string(ranks) + " --oversubscribe ";
}

fs::path scratch(const std::string& name) {
  const fs::path p = fs::path(::testing::TempDir()) / ("design_mpi_" + name);
  fs::remove_all(p);
  return p;
}

json optimize(const std::string& launcher, const std::string& method, const std::string& tag) {
  const auto r = run(launcher + kTool + " optimize " + kTask + " " + kInventory + " --method " +
                         method + " --budget 1200 --seed 5 --workers 2 --json",
                     scratch(tag).string());
  // 2: the best design found within this budget may be infeasible; the report is written.
  EXPECT_TRUE(r.exit_code == 0 || r.exit_code == 2) << r.err;
  return json::parse(r.out);
}

std::string environ_of(pid_t pid) {
  std::ifstream f("/proc/" + std::to_string(pid) + "/environ", std::ios::binary);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

// The process of the run marked `mark` whose MPI rank is `rank`.
std::optional<pid_t> rank_process(const std::string& mark, int rank) {
  for (const auto& e : fs::directory_iterator("/proc")) {
    const std::string name = e.path().filename().string();
    if (name.find_first_not_of("0123456789") != std::string::npos) continue;
    const std::string env = environ_of(std::stoi(name));
    if (env.find("CELLVISOR_TEST_MARK=" + mark) == std::string::npos) continue;
    if (env.find(std::string("OMPI_COMM_WORLD_RANK=") + std::to_string(rank) + '\0') ==
        std::string::npos)
      continue;
    return std::stoi(name);
  }
  return std::nullopt;
}

}  // namespace

TEST(DesignMpi, TheDeterministicMethodsGiveTheSameDesignsWithOneAndThreeRanksAsOnThreads) {
  for (const std::string method : {"exhaustive", "ga", "sa"}) {
    const json threads = optimize("", method, method + "_threads");
    const json one = optimize(mpirun(1), method, method + "_one");
    const json three = optimize(mpirun(3), method, method + "_three");
    EXPECT_EQ(threads["mpi_ranks"], 0);
    EXPECT_EQ(one["mpi_ranks"], 0) << "one rank has no one to share with: it runs on threads";
    EXPECT_EQ(three["mpi_ranks"], 3);
    for (const json* r : {&one, &three}) {
      EXPECT_EQ((*r)["evaluations"], threads["evaluations"]) << method;
      ASSERT_EQ((*r)["designs"].size(), threads["designs"].size()) << method;
      // The same designs in the same order, and (evaluated again on rank 0) the same reports.
      EXPECT_EQ((*r)["designs"], threads["designs"]) << method;
    }
  }
}

TEST(DesignMpi, AWorkerRankKilledMidRunEndsTheRunAndMpirunNamesIt) {
  const fs::path dir = scratch("killed");
  fs::create_directories(dir);
  const std::string mark = std::to_string(::getpid());
  const fs::path out = dir / "out", err = dir / "err", rc = dir / "rc";
  // The whole space, exhaustively: long enough to be killed in the middle.
  const std::string cmd = "(CELLVISOR_TEST_MARK=" + mark + " " + mpirun(3) +
                          "-x CELLVISOR_TEST_MARK " + kTool + " optimize " + kTask + " " +
                          kInventory + " --method exhaustive >" + out.string() + " 2>" +
                          err.string() + " </dev/null; echo $? >" + rc.string() + ") &";
  ASSERT_EQ(std::system(cmd.c_str()), 0);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
  // Killed once rank 0 reports progress (a line a second): the workers are evaluating.
  while (read_file(err.string()).find("evaluations") == std::string::npos) {
    ASSERT_LT(std::chrono::steady_clock::now(), deadline) << read_file(err.string());
    ASSERT_FALSE(fs::exists(rc)) << "the run ended before it could be killed: "
                                 << read_file(err.string());
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  const auto worker = rank_process(mark, 1);
  ASSERT_TRUE(worker) << "no process of MPI rank 1 found";
  ASSERT_EQ(::kill(*worker, SIGKILL), 0);
  while (!fs::exists(rc) || read_file(rc.string()).empty()) {
    ASSERT_LT(std::chrono::steady_clock::now(), deadline) << "mpirun did not end";
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  EXPECT_NE(std::stoi(read_file(rc.string())), 0);
  const std::string e = read_file(err.string());
  EXPECT_NE(e.find("rank 1"), std::string::npos) << e;
  EXPECT_NE(e.find("signal 9"), std::string::npos) << e;
  EXPECT_EQ(read_file(out.string()), "") << "no report from a run that lost a rank";
  // No rank of the run is left behind.
  std::this_thread::sleep_for(std::chrono::seconds(1));
  EXPECT_FALSE(rank_process(mark, 0));
  EXPECT_FALSE(rank_process(mark, 2));
}
