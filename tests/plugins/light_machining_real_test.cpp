// cellvisord as a separate process on cells/light-machining-real.json, the demo's default cell,
// in virtual time: Robot A a modular_robot (serial7), the stage a linear_stage and Robot B the
// 3-RRRS parallel modular_robot milling the dome, every drive a simulated CiA 402 drive on a
// virtual bus. The cell runs to Complete with Table 2's order per workpiece, Robot B's passes
// end retreated above the dome, and --check accepts the cell and refuses a dome out of reach.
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
const std::string kCell = std::string(CELLVISOR_SOURCE_DIR) + "/cells/light-machining-real.json";

std::string scratch(const std::string& name) {
  return ::testing::TempDir() + "/lm_real_" + name;
}

}  // namespace

TEST(LightMachiningReal, RunsToCompleteWithTableTwosOrderPerWorkpiece) {
  const json cell = json::parse(cellvisor::test::read_file(kCell));
  for (const char* d : {"robotA", "robotB"})
    ASSERT_EQ(cell["devices"][d]["type"], "modular_robot") << d;
  ASSERT_EQ(cell["devices"]["robotB"]["assembly"], "assemblies/rrrs6.json");
  ASSERT_EQ(cell["devices"]["stage"]["type"], "linear_stage");
  for (const char* t : {"B_mill", "B_finish"})
    ASSERT_EQ(cell["net"]["transitions"][t]["do"]["instruction"], "mill_path");

  auto r = cellvisor::test::run_cell(kCell, "--param workpieces=3", scratch("run"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.summary["state"], "Complete");
  EXPECT_EQ(r.summary["workpieces_done"], 3);
  EXPECT_EQ(r.summary["steps_failed"], 0);

  const auto& events = r.events;
  const auto spans = cellvisor::test::spans_of(events);
  std::map<std::string, int> passes;
  const json& top = cell["frames"]["workpiece.top_B"]["xyz"];
  const double apex =
      top[2].get<double>() + 0.020 + cell["devices"]["robotB"]["approach_mm"].get<double>() / 1000;
  for (const auto& e : events) {
    EXPECT_NE(e["kind"], "device.fault") << e.dump();
    if (!e.contains("workpiece") || !e.contains("transition")) continue;
    if (e["kind"] != "step.complete" || e["device"] != "robotB") continue;
    // Each pass: the whole dome streamed, then the tool retreated above its apex.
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
  EXPECT_EQ(passes["rough"], 3);
  EXPECT_EQ(passes["finish"], 3);
  // Table 2: steps 1-4 and 6-9 of a workpiece follow each other.
  const std::vector<std::string> order = {"A_pick_raw",  "A_place_stage",  "S_to_B",
                                          "B_mill",      "B_finish",       "S_to_A",
                                          "A_pick_done", "A_place_fixture"};
  ASSERT_EQ(spans.size(), 3u);
  ASSERT_NO_FATAL_FAILURE(cellvisor::test::expect_in_order(spans, order));
}

TEST(LightMachiningReal, CheckAcceptsTheCellAndRefusesADomeOutOfReach) {
  auto ok = run(kDaemon + " " + kCell + " --check", scratch("check_ok"));
  ASSERT_EQ(ok.exit_code, 0) << ok.err;
  auto r = run(kDaemon + " " + kCell +
                   " --check --set '/net/transitions/B_finish/do/args/dome/radius_mm=300'",
               scratch("check_dome"));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("/net/transitions/B_finish/do/args"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("robotB.mill_path can never be carried out"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("sample "), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("/net/transitions/B_mill/"), std::string::npos) << r.err;
}
