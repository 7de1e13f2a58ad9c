// cellvisord as a separate process on cells/planar-positioning.json in virtual time: the 3-RRR
// planar parallel robot (modular_robot on assemblies/planar3rrr.json, three simulated CiA 402
// drives) carries each part to three spots under the camera, turning it to each spot's angle,
// on straight lines between them. The cell runs to Complete in that order per part, every move
// ends at its frame, and --check refuses a spot off the plane of motion and one beyond the
// workspace, naming the move.
#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>

#include "support/cell_run.hpp"
#include "support/steps.hpp"

using cellvisor::test::run;
using nlohmann::json;

namespace {

// check() plans every path of the net; in a sanitizer build on two busy cores one milling pass
// takes seconds, and the watchdog's 2 s is not what these tests are about.
const std::string kDaemon =
    std::string(CELLVISOR_BINARY_DIR) + "/bin/cellvisord --listen 127.0.0.1:0 --watchdog 30";
const std::string kCell = std::string(CELLVISOR_SOURCE_DIR) + "/cells/planar-positioning.json";

std::string scratch(const std::string& name) {
  return ::testing::TempDir() + "/planar_" + name;
}

}  // namespace

TEST(PlanarPositioning, ThePlanarRobotTakesEveryPartToEachSpot) {
  const json cell = json::parse(cellvisor::test::read_file(kCell));
  ASSERT_EQ(cell["devices"]["planar"]["assembly"], "assemblies/planar3rrr.json");
  auto r = cellvisor::test::run_cell(kCell, "--param parts=3", scratch("run"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.summary["state"], "Complete");
  EXPECT_EQ(r.summary["workpieces_done"], 3);
  EXPECT_EQ(r.summary["steps_failed"], 0);

  const auto& events = r.events;
  int moves = 0;
  for (const auto& e : events) {
    EXPECT_NE(e["kind"], "device.fault") << e.dump();
    if (e["kind"] != "step.complete" || e.value("device", "") != "planar") continue;
    // The tool (forward kinematics of the drives' positions) where the frame is, turned as it.
    const json& res = e["result"];
    const json& frame = cell["frames"][res["at"].get<std::string>()];
    for (int i = 0; i < 3; ++i)
      EXPECT_NEAR(res["tool"]["xyz"][i].get<double>(), frame["xyz"][i].get<double>(), 1e-3)
          << res.dump();
    EXPECT_NEAR(res["tool"]["rpy"][2].get<double>(), frame["rpy"][2].get<double>(), 1e-3)
        << res.dump();
    ++moves;
  }
  EXPECT_EQ(moves, 3 * 4);
  const auto spans = cellvisor::test::spans_of(events);
  ASSERT_EQ(spans.size(), 3u);
  ASSERT_NO_FATAL_FAILURE(cellvisor::test::expect_in_order(
      spans, {"mount", "to1", "shot1", "to2", "shot2", "to3", "shot3", "release"}));
}

TEST(PlanarPositioning, CheckRefusesASpotOffThePlaneAndOneOutOfReach) {
  auto ok = run(kDaemon + " " + kCell + " --check", scratch("check_ok"));
  ASSERT_EQ(ok.exit_code, 0) << ok.err;
  auto off = run(kDaemon + " " + kCell + " --check --set '/frames/spot.2/xyz=[-0.03,0.05,0.6]'",
                 scratch("check_off"));
  EXPECT_NE(off.exit_code, 0);
  EXPECT_NE(off.err.find("/net/transitions/to2/do/args: planar.move_linear can never be carried out"),
            std::string::npos)
      << off.err;
  EXPECT_NE(off.err.find("leaves the plane of motion"), std::string::npos) << off.err;
  auto far = run(kDaemon + " " + kCell + " --check --set '/frames/spot.3/xyz=[0.5,0,0.525]'",
                 scratch("check_far"));
  EXPECT_NE(far.exit_code, 0);
  EXPECT_NE(far.err.find("/net/transitions/to3/do/args: planar.move_linear can never be carried out"),
            std::string::npos)
      << far.err;
}
