// cellvisor-design as a separate process, and cellvisord on what it writes: the paper's result
// (Robot A's pick-and-place task and a Table 4 inventory give a 4-joint SCARA-type arm), the
// applied cell passes `cellvisord --check` and runs to Complete in virtual time with that robot;
// bad files are refused with located errors and nothing is written.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>

#include "support/run.hpp"

using cellvisor::test::read_file;
using cellvisor::test::run;
using nlohmann::json;
namespace fs = std::filesystem;

namespace {

const std::string kTool = CELLVISOR_DESIGN_EXE;
const std::string kDaemon = std::string(CELLVISOR_BINARY_DIR) + "/bin/cellvisord";
const fs::path kCells = fs::path(CELLVISOR_SOURCE_DIR) / "cells";

fs::path scratch(const std::string& name) {
  const fs::path p = fs::path(::testing::TempDir()) / ("design_cli_" + name);
  fs::remove_all(p);
  return p;
}

}  // namespace

TEST(DesignCli, TaskFromCellGivesTheShippedTaskPoses) {
  const auto r = run(
      kTool + " task-from-cell " + (kCells / "light-machining-modular.json").string() + " robotA",
      scratch("tfc").string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json derived = json::parse(r.out);
  const json shipped =
      json::parse(read_file((kCells / "tasks" / "light-machining-pick.json").string()));
  std::map<std::string, json> want;
  for (const auto& p : shipped["poses"]) want[p["name"]] = p["xyz"];
  ASSERT_EQ(derived["poses"].size(), want.size());
  for (const auto& p : derived["poses"]) {
    ASSERT_TRUE(want.count(p["name"])) << p.dump();
    for (int k = 0; k < 3; ++k)
      EXPECT_NEAR(p["xyz"][k].get<double>(), want[p["name"]][k].get<double>(), 1e-9) << p.dump();
  }
}

TEST(DesignCli, BadFilesAreRefusedWithLocatedErrorsAndNothingIsWritten) {
  const fs::path dir = scratch("bad");
  fs::create_directories(dir);
  json task = json::parse(read_file((kCells / "tasks" / "light-machining-pick.json").string()));
  task["poses"][2]["rpy"] = "down";
  { std::ofstream(dir / "task.json") << task.dump(); }
  const fs::path out = dir / "out";
  auto r = run(kTool + " optimize " + (dir / "task.json").string() + " " +
                   (kCells / "inventories" / "table4.json").string() + " --out " + out.string(),
               (dir / "run").string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("task.json#/poses/2/rpy: expected an array of 3 numbers"), std::string::npos)
      << r.err;
  EXPECT_FALSE(fs::exists(out));

  json inv = json::parse(read_file((kCells / "inventories" / "table4.json").string()));
  inv["modules"]["wrist-70"] = "one";
  inv["catalog"] = (kCells / "modules" / "catalog.json").string();
  { std::ofstream(dir / "inv.json") << inv.dump(); }
  r = run(kTool + " optimize " + (kCells / "tasks" / "light-machining-pick.json").string() + " " +
              (dir / "inv.json").string() + " --out " + out.string(),
          (dir / "run2").string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("inv.json#/modules/wrist-70: expected an integer"), std::string::npos)
      << r.err;
  EXPECT_FALSE(fs::exists(out));

  // apply refuses a device that is not a modular robot, and writes no cell.
  r = run(kTool + " apply " + (kCells / "light-machining-modular.json").string() + " robotB " +
              (kCells / "assemblies" / "scara4.json").string() + " --out " +
              (dir / "cell.json").string(),
          (dir / "run3").string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("light-machining-modular.json#/devices/robotB/type: device \"robotB\" is a "
                       "sim_device, not a modular_robot"),
            std::string::npos)
      << r.err;
  EXPECT_FALSE(fs::exists(dir / "cell.json"));
}

TEST(DesignCli, TheLightMachiningPickTaskNeedsFourJointsAndTheDesignedCellRunsToComplete) {
  const fs::path dir = scratch("paper");
  const fs::path out = dir / "designs";
  // GA with synchronous generations: this seed gives the same answer with any number of workers.
  auto r =
      run(kTool + " optimize " + (kCells / "tasks" / "light-machining-pick.json").string() + " " +
              (kCells / "inventories" / "table4.json").string() +
              " --method ga --budget 30000 --seed 1 --workers 2 --out " + out.string() + " --json",
          (dir.string() + "_optimize"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json report = json::parse(r.out);
  EXPECT_EQ(report["designs"], json::parse(read_file((out / "report.json").string()))["designs"]);
  const json& best = report["designs"][0];
  ASSERT_TRUE(best["evaluation"]["feasible"].get<bool>()) << best.dump(2);
  EXPECT_EQ(best["evaluation"]["actuators"], 4) << best["design"];
  EXPECT_EQ(best["evaluation"]["poses_reached"], best["evaluation"]["poses_total"]);
  for (const auto& load : best["evaluation"]["joint_loads"])
    EXPECT_GT(load["margin"].get<double>(), 0.0) << load.dump();
  // The runners-up say why they lost.
  for (std::size_t i = 1; i < report["designs"].size(); ++i)
    EXPECT_FALSE(report["designs"][i]["lost_because"].get<std::string>().empty());

  // SCARA-type: three revolute joints and one prismatic quill.
  const fs::path assembly = out / best["assembly"].get<std::string>();
  r = run(std::string(CELLVISOR_BINARY_DIR) + "/bin/cellvisor-kin model " + assembly.string(),
          dir.string() + "_model");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json model = json::parse(r.out);
  int prismatic = 0;
  ASSERT_EQ(model["joints"].size(), 4u);
  for (const auto& j : model["joints"]) prismatic += j["type"] == "prismatic";
  EXPECT_EQ(prismatic, 1);
  r = run(kTool + " evaluate " + (kCells / "tasks" / "light-machining-pick.json").string() + " " +
              (kCells / "inventories" / "table4.json").string() + " " + assembly.string(),
          dir.string() + "_evaluate");
  EXPECT_EQ(r.exit_code, 0) << r.out << r.err;

  // Into the cell, checked and run by cellvisord as separate processes.
  const fs::path cell = dir / "light-machining-designed.json";
  r = run(kTool + " apply " + (kCells / "light-machining-modular.json").string() + " robotA " +
              assembly.string() + " --out " + cell.string(),
          dir.string() + "_apply");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json applied = json::parse(read_file(cell.string()));
  EXPECT_EQ(applied["devices"]["robotA"]["initial_q"].size(), 4u);
  r = run(kDaemon + " " + cell.string() + " --check", dir.string() + "_check");
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  const fs::path summary = dir / "summary.json";
  r = run(kDaemon + " " + cell.string() +
              " --listen 127.0.0.1:0 --virtual-time --autostart --exit-when-complete --param "
              "workpieces=2"
              " --log-level warn --summary-json " +
              summary.string(),
          dir.string() + "_run");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json sum = json::parse(read_file(summary.string()));
  EXPECT_EQ(sum["state"], "Complete");
  EXPECT_EQ(sum["workpieces_done"], 2);
  EXPECT_EQ(sum["steps_failed"], 0);
}
