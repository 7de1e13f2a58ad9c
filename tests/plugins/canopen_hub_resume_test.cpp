// cellvisord killed with SIGKILL while a linear stage moves, every part its own process: a
// cellvisor-canhub, a cellvisor-drive-sim for the stage, and cellvisord with the real
// linear_stage plugin on the socketcand bus, in real time, with a journal. The drive goes on
// with its Profile Position move by itself and stands at the target before its consumer time for
// the dead master's heartbeat runs out; the restarted cellvisord reads it there, resolves the
// interrupted step as done without the operator, and the run finishes with every step done once,
// counted from the journal and from the drive's own candump log.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <thread>

#include "api_harness.hpp"
#include "process.hpp"
#include "support/scratch.hpp"
#include "support/run.hpp"

using nlohmann::json;
using namespace std::chrono_literals;
namespace fs = std::filesystem;

using cellvisor::test::frames_with_id;

namespace {

struct Scratch : cellvisor::test::Scratch {
  Scratch() : cellvisor::test::Scratch("hub_resume") {}
};

// 300 mm at 300 mm/s with 600 mm/s^2 ramps: 1.5 s a move, well inside the drive's 4 s consumer
// time of the master's heartbeat, so a move the master dies in is finished by the drive.
json stage_cell(const std::string& bus) {
  json cell = json::parse(R"({"cell": "stage-hub-resume",
    "devices": {"stage": {"type": "linear_stage", "node": 1, "stroke_mm": 300,
                          "stations": {"A": 0, "B": 300}, "velocity_mm_s": 300,
                          "acceleration_mm_s2": 600, "counts_per_mm": 100, "simulate": false,
                          "master_heartbeat_timeout_ms": 4000}},
    "net": {"places": {"a": {"tokens": 1}, "b": {}, "done": {}},
            "transitions": {
              "to_B": {"in": {"a": 1}, "out": {"b": 1},
                       "do": {"device": "stage", "instruction": "move", "args": {"to": "B"}}},
              "to_A": {"in": {"b": 1}, "out": {"done": 1},
                       "do": {"device": "stage", "instruction": "move", "args": {"to": "A"}}}},
            "final": [{"done": 1}]}})");
  cell["devices"]["stage"]["bus"] = bus;
  return cell;
}

using apitest::poll_state;

}  // namespace

TEST(CanopenHubResume, AMoveTheDriveFinishedAfterTheDaemonDiedIsDoneAndNoStepRunsTwice) {
  Scratch scratch;
  cotest::Process hub({CELLVISOR_CANHUB, "--listen", "127.0.0.1:0", "--quiet"});
  const auto listening = hub.read_line(5s);
  ASSERT_TRUE(listening) << "cellvisor-canhub did not start";
  const std::string bus =
      "socketcand:127.0.0.1:" + listening->substr(listening->rfind(':') + 1) + "/stage";
  const std::string can_log = (scratch.dir / "stage.log").string();
  auto drive = std::make_unique<cotest::Process>(std::vector<std::string>{
      CELLVISOR_DRIVE_SIM, "--bus", bus, "--node", "1", "--can-log", can_log});
  ASSERT_TRUE(drive->read_line(5s)) << "the drive simulator did not boot";

  const fs::path cell = scratch.dir / "stage.json";
  std::ofstream(cell) << stage_cell(bus).dump(2);
  const std::string journal = (scratch.dir / "journal.db").string();
  const std::string events1 = (scratch.dir / "events1.jsonl").string(),
                    events2 = (scratch.dir / "events2.jsonl").string();

  // The first daemon starts the run and is killed once the stage is on its way to B.
  {
    apitest::Daemon first(
        {"--journal", journal, "--autostart", "--log-level", "info", "--event-log", events1}, true,
        true, cell);
    auto api = first.client(apitest::kObserverToken);
    bool moving = false;
    for (int i = 0; i < 600 && !moving; ++i) {
      const json st = api.call("device.status", {{"device", "stage"}});
      moving = st["status"].value("moving_to_mm", -1.0) == 300.0 &&
               st["status"].value("position_mm", 0.0) > 10.0;
      if (!moving) std::this_thread::sleep_for(20ms);
    }
    ASSERT_TRUE(moving) << first.stderr_text();
    ::kill(first.pid(), SIGKILL);
    ASSERT_TRUE(first.wait_exit(10s));
  }
  std::size_t completed_before = 0;
  for (const auto& e : cellvisor::test::read_json_lines(events1))
    if (e["kind"] == "step.complete") ++completed_before;
  EXPECT_EQ(completed_before, 0u);

  // The second resumes it: the interrupted move is done from the drive's position.
  apitest::Daemon second(
      {"--journal", journal, "--autostart", "--log-level", "info", "--event-log", events2}, true,
      true, cell);
  auto op = second.client(apitest::kOperatorToken);
  const json held = poll_state(op, "Held", 60s);
  ASSERT_EQ(held["state"], "Held") << held.dump() << "\n" << second.stderr_text();
  EXPECT_FALSE(held.contains("steps_interrupted")) << held.dump();
  const std::string err = second.stderr_text();
  EXPECT_NE(err.find("resuming run 1 of stage-hub-resume: 0 workpieces done, 1 steps were running"),
            std::string::npos)
      << err;
  EXPECT_NE(err.find("(move): done, every axis stands at its goal (stage at 30000, goal 30000"),
            std::string::npos)
      << err;
  op.call("cell.command", {{"command", "unhold"}});
  const json end = poll_state(op, "Complete", 60s);
  ASSERT_EQ(end["state"], "Complete") << end.dump() << "\n" << second.stderr_text();

  // The journal's second part: to_B completed as resumed, with the drive's position; to_A ran once.
  std::map<std::string, int> completed;
  for (const auto& e : cellvisor::test::read_json_lines(events2)) {
    EXPECT_NE(e["kind"], "step.fail") << e.dump();
    if (e["kind"] != "step.complete") continue;
    const std::string t = e.value("transition", "");
    ++completed[t];
    if (t == "to_B") {
      EXPECT_TRUE(e.value("resumed", false)) << e.dump();
      EXPECT_EQ(e["result"]["station"], "B") << e.dump();
      EXPECT_DOUBLE_EQ(e["result"]["position_mm"].get<double>(), 300.0) << e.dump();
    }
  }
  EXPECT_EQ(completed, (std::map<std::string, int>{{"to_A", 1}, {"to_B", 1}}));

  // The drive's own log: each target was written once (B = 30000 = 0x7530, then A = 0), and the
  // new master read where the drive stood before it reset the node.
  drive.reset();  // the log is complete once the drive is gone
  const auto sdo = frames_with_id(can_log, 0x601);
  EXPECT_EQ(std::count(sdo.begin(), sdo.end(), "237A600030750000"), 1) << "target B";
  EXPECT_EQ(std::count(sdo.begin(), sdo.end(), "237A600000000000"), 1) << "target A";
  const auto nmt = frames_with_id(can_log, 0x000);
  EXPECT_EQ(std::count(nmt.begin(), nmt.end(), "8101"), 2) << "one reset per daemon";
}
