// cellvisord as a separate process on cells/sliding-machining.json in virtual time: the 3-RPRS
// sliding parallel robot (modular_robot on assemblies/rprs6.json, six simulated CiA 402 drives:
// three yaws and three slides) mills each workpiece's dome in a rough and a finish pass between
// the loader's load and unload. The cell runs to Complete in that order per workpiece, each pass
// streams the whole dome and ends retreated above its apex, and --check accepts the cell and
// refuses a dome the robot cannot reach and a cutting force beyond its slides' rated effort.
#include <gtest/gtest.h>

#include <map>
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
const std::string kCell = std::string(CELLVISOR_SOURCE_DIR) + "/cells/sliding-machining.json";

std::string scratch(const std::string& name) {
  return ::testing::TempDir() + "/sliding_" + name;
}

}  // namespace

TEST(SlidingMachining, TheSlidingRobotMillsEveryDomeInTwoPasses) {
  const json cell = json::parse(cellvisor::test::read_file(kCell));
  ASSERT_EQ(cell["devices"]["slider"]["type"], "modular_robot");
  ASSERT_EQ(cell["devices"]["slider"]["assembly"], "assemblies/rprs6.json");

  auto r = cellvisor::test::run_cell(kCell, "--param workpieces=2", scratch("run"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.summary["state"], "Complete");
  EXPECT_EQ(r.summary["workpieces_done"], 2);
  EXPECT_EQ(r.summary["steps_failed"], 0);

  const auto& events = r.events;
  const json& top = cell["frames"]["workpiece.top"]["xyz"];
  const double apex =
      top[2].get<double>() + 0.020 + cell["devices"]["slider"]["approach_mm"].get<double>() / 1000;
  std::map<std::string, int> passes;
  for (const auto& e : events) {
    EXPECT_NE(e["kind"], "device.fault") << e.dump();
    if (e["kind"] != "step.complete" || e.value("device", "") != "slider") continue;
    const json& res = e["result"];
    ++passes[res["pass"].get<std::string>()];
    EXPECT_EQ(res["program"], "dome-150");
    EXPECT_GT(res["samples"].get<int>(), 1000) << res.dump();
    EXPECT_NEAR(res["tool"]["xyz"][0].get<double>(), top[0].get<double>(), 2e-3) << res.dump();
    EXPECT_NEAR(res["tool"]["xyz"][1].get<double>(), top[1].get<double>(), 2e-3) << res.dump();
    EXPECT_NEAR(res["tool"]["xyz"][2].get<double>(), apex + (res["pass"] == "rough" ? 0.001 : 0),
                2e-3)
        << res.dump();
  }
  EXPECT_EQ(passes["rough"], 2);
  EXPECT_EQ(passes["finish"], 2);
  const auto spans = cellvisor::test::spans_of(events);
  ASSERT_EQ(spans.size(), 2u);
  ASSERT_NO_FATAL_FAILURE(
      cellvisor::test::expect_in_order(spans, {"load", "rough", "finish", "unload"}));
}

TEST(SlidingMachining, CheckAcceptsTheCellAndRefusesADomeOutOfReach) {
  auto ok = run(kDaemon + " " + kCell + " --check", scratch("check_ok"));
  ASSERT_EQ(ok.exit_code, 0) << ok.err;
  auto r = run(kDaemon + " " + kCell +
                   " --check --set '/net/transitions/finish/do/args/dome/radius_mm=400'",
               scratch("check_dome"));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("/net/transitions/finish/do/args"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("slider.mill_path can never be carried out"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("/net/transitions/rough/"), std::string::npos) << r.err;
}

TEST(SlidingMachining, ACuttingForceBeyondTheSlidesRatingIsRefusedAtCheck) {
  // 2 kN of thrust along the tool: the vertical slides (prismatic-90, rated 400 N) carry it.
  auto r = run(kDaemon + " " + kCell +
                   " --check --set '/net/transitions/rough/do/args/force_n=[0,0,-2000]'",
               scratch("check_force"));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("/net/transitions/rough/do/args: slider.mill_path can never be carried out"),
            std::string::npos)
      << r.err;
  EXPECT_NE(r.err.find("against gravity, its acceleration and the tool force, more than its rated 400 N;"),
            std::string::npos)
      << r.err;
  EXPECT_NE(r.err.find("would need "), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("/net/transitions/finish/"), std::string::npos) << r.err;
  // The cell's own 60 N passes (the first test) are within every rating.
}
