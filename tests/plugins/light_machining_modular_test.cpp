// cellvisord as a separate process on cells/light-machining-modular.json in virtual time: the
// light-machining net with Robot A a modular_robot (serial7, seven simulated CiA 402 drives in
// CSP) and the stage a linear_stage (Profile Position) runs to Complete, and every step of the
// robot and the stage ends where the cell says it should.
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>

#include "support/cell_run.hpp"

using nlohmann::json;
using cellvisor::test::run;

namespace {

const std::string kDaemon = std::string(CELLVISOR_BINARY_DIR) + "/bin/cellvisord --listen 127.0.0.1:0";
const std::string kCell = std::string(CELLVISOR_SOURCE_DIR) + "/cells/light-machining-modular.json";

std::string scratch(const std::string& name) { return ::testing::TempDir() + "/lm_modular_" + name; }

double distance(const json& a, const json& b) {
  double s = 0;
  for (int i = 0; i < 3; ++i) s += std::pow(a[i].get<double>() - b[i].get<double>(), 2);
  return std::sqrt(s);
}

}  // namespace

TEST(LightMachiningModular, RunsToCompleteOnTheCanopenDevices) {
  const json cell = json::parse(cellvisor::test::read_file(kCell));
  ASSERT_EQ(cell["devices"]["robotA"]["type"], "modular_robot");
  ASSERT_EQ(cell["devices"]["stage"]["type"], "linear_stage");
  ASSERT_EQ(cell["devices"]["robotB"]["type"], "sim_device");
  // The same net as the sim_device cell.
  const json plain = json::parse(cellvisor::test::read_file(std::string(CELLVISOR_SOURCE_DIR) + "/cells/light-machining.json"));
  EXPECT_EQ(cell["net"], plain["net"]);
  EXPECT_EQ(cell["frames"], plain["frames"]);

  // Two workpieces: every instruction of Robot A (pick, place and shift) and both stage moves.
  auto r = cellvisor::test::run_cell(kCell, "--param workpieces=2", scratch("run"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.summary["state"], "Complete");
  EXPECT_EQ(r.summary["workpieces_done"], 2);
  EXPECT_EQ(r.summary["steps_failed"], 0);

  const double approach = cell["devices"]["robotA"]["approach_mm"].get<double>() / 1000.0;
  std::map<std::string, int> done;
  for (const auto& e : r.events) {
    EXPECT_NE(e["kind"], "device.fault") << e.dump();
    if (e["kind"] != "step.complete") continue;
    const std::string transition = e["transition"];
    const json& res = e["result"];
    ++done[e["device"].get<std::string>() + "." + e["instruction"].get<std::string>()];
    if (e["device"] == "robotA") {
      // The arm ends retreated above the frame it worked at: the frame raised by the approach.
      json above = res["frame"]["xyz"];
      above[2] = above[2].get<double>() + approach;
      EXPECT_LT(distance(res["tool"]["xyz"], above), 0.003) << transition << ": " << res.dump();
      EXPECT_EQ(res["frame"]["xyz"], cell["frames"][res["at"].get<std::string>()]["xyz"]) << transition;
      EXPECT_EQ(res["gripper"], e["instruction"] == "pick" ? "closed" : "open") << transition;
    }
    if (e["device"] == "stage") {
      const double station = res["station"] == "A" ? 0.0 : 1500.0;
      EXPECT_NEAR(res["position_mm"].get<double>(), station, 0.5) << transition;
    }
  }
  EXPECT_EQ(done["robotA.pick"], 4);
  EXPECT_EQ(done["robotA.place"], 4);
  EXPECT_EQ(done["robotA.shift"], 1);
  EXPECT_EQ(done["stage.move"], 4);
  EXPECT_EQ(done["robotB.mill"], 4);
}

// Device::check at load: the devices check every instruction of the net before anything runs,
// so a frame Robot A cannot reach, or a stage target outside the stroke, is refused by --check
// with the transition named, instead of holding the cell when the rare path gets there.
TEST(LightMachiningModular, CheckRefusesAFrameTheRobotCannotReach) {
  auto ok = run(kDaemon + " " + kCell + " --check", scratch("check_ok"));
  ASSERT_EQ(ok.exit_code, 0) << ok.err;
  auto r = run(kDaemon + " " + kCell + " --check --set '/frames/fixture.pick/xyz=[2.5, 2.0, 0.1]'",
               scratch("check_reach"));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("/net/transitions/A_pick_raw/do/args"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("robotA.pick can never be carried out"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("out of reach"), std::string::npos) << r.err;
  // Only the transitions that use the frame are named.
  EXPECT_EQ(r.err.find("/net/transitions/A_place_stage/"), std::string::npos) << r.err;
}

TEST(LightMachiningModular, CheckRefusesAStageTargetOutsideTheStroke) {
  auto r = run(kDaemon + " " + kCell + " --check --set '/net/transitions/S_to_B/do/args={\"position_mm\": 1800}'",
               scratch("check_stroke"));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("/net/transitions/S_to_B/do/args"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("outside the stroke [0, 1500"), std::string::npos) << r.err;
}
