// The light-machining-modular cell on a real bus, every part its own process: a
// cellvisor-canhub, seven cellvisor-drive-sim processes for Robot A's joints and one for the
// stage, and cellvisord with the real plugins and "simulate": false, in real time (milling
// scaled down). It runs to Complete in the order of the paper's Table 2, and each drive's own
// candump log shows the set-points it received and the state changes it went through.
#include <gtest/gtest.h>

#include <cmath>
#include <future>
#include <thread>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "process.hpp"
#include "support/run.hpp"

using nlohmann::json;
using cellvisor::test::run;
using namespace std::chrono_literals;

namespace {

const std::string kCell = std::string(CELLVISOR_SOURCE_DIR) + "/cells/light-machining-modular.json";
constexpr int kJoints = 7;
constexpr double kCountsPerRad = 10000;  // the modular_robot's default

std::string scratch(const std::string& name) { return ::testing::TempDir() + "/hub_cell_" + name; }

struct Span {
  double start = -1, end = -1;
};

// The frames of a candump log with the given identifier.
std::vector<std::string> frames_with_id(const std::string& log, unsigned id) {
  char prefix[8];
  std::snprintf(prefix, sizeof prefix, " %03X#", id);
  std::vector<std::string> out;
  std::istringstream in(cellvisor::test::read_file(log));
  for (std::string line; std::getline(in, line);) {
    const auto at = line.find(prefix);
    if (at != std::string::npos) out.push_back(line.substr(at + 5));
  }
  return out;
}

// The hub, the eight drive processes (each with its candump log) and the daemon's command line.
struct HubCell {
  HubCell() : hub({CELLVISOR_CANHUB, "--listen", "127.0.0.1:0", "--quiet"}) {
    const auto listening = hub.read_line(5s);
    if (!listening) throw std::runtime_error("cellvisor-canhub did not start");
    const std::string port = listening->substr(listening->rfind(':') + 1);
    robot_bus = "socketcand:127.0.0.1:" + port + "/robotA";
    stage_bus = "socketcand:127.0.0.1:" + port + "/stage";
    const json cell = json::parse(cellvisor::test::read_file(kCell));
    for (int j = 1; j <= kJoints; ++j) {
      // Each joint's drive stands where the cell's initial_q puts it.
      const double q = cell["devices"]["robotA"]["initial_q"][std::size_t(j - 1)].get<double>();
      logs.push_back(scratch("joint" + std::to_string(j) + ".log"));
      std::remove(logs.back().c_str());
      drives.push_back(std::make_unique<cotest::Process>(std::vector<std::string>{
          CELLVISOR_DRIVE_SIM, "--bus", robot_bus, "--node", std::to_string(j), "--initial-position",
          std::to_string(std::lround(q * kCountsPerRad)), "--can-log", logs.back()}));
    }
    logs.push_back(scratch("stage.log"));
    std::remove(logs.back().c_str());
    drives.push_back(std::make_unique<cotest::Process>(
        std::vector<std::string>{CELLVISOR_DRIVE_SIM, "--bus", stage_bus, "--node", "1", "--can-log", logs.back()}));
    for (auto& d : drives)
      if (!d->read_line(5s)) throw std::runtime_error("a drive simulator did not boot");
  }

  std::string daemon(const std::string& extra) const {
    return std::string(CELLVISOR_BINARY_DIR) + "/bin/cellvisord --listen 127.0.0.1:0 " + kCell +
           " --autostart --exit-when-complete --log-level info" + " --set '/devices/robotA/bus=\"" + robot_bus +
           "\"' --set /devices/robotA/simulate=false" +
           // A shared machine does not keep a 250 Hz stream (docs/canopen.md, "Real time"): a
           // slower cycle, and a following-error window that rides out a late set-point.
           " --set /devices/robotA/sync_hz=100 --set /devices/robotA/following_error_rad=3" +
           " --set '/devices/stage/bus=\"" + stage_bus + "\"' --set /devices/stage/simulate=false" +
           " --set '/devices/robotB/instructions/mill/duration_s={\"min\": 0.5, \"max\": 0.8}' " + extra;
  }

  cotest::Process hub;
  std::string robot_bus, stage_bus;
  std::vector<std::unique_ptr<cotest::Process>> drives;
  std::vector<std::string> logs;
};

}  // namespace

TEST(CanopenHubCell, LightMachiningModularRunsToCompleteWithDrivesInTheirOwnProcesses) {
  HubCell hc;
  auto& drives = hc.drives;
  auto& logs = hc.logs;
  const std::string events = scratch("events.jsonl"), summary = scratch("summary.json");
  std::remove(events.c_str());
  auto r = run(hc.daemon("--param workpieces=2 --event-log " + events + " --summary-json " + summary), scratch("run"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json sum = json::parse(cellvisor::test::read_file(summary));
  EXPECT_EQ(sum["state"], "Complete");
  EXPECT_EQ(sum["workpieces_done"], 2);
  EXPECT_EQ(sum["steps_failed"], 0);
  // What the bring-up chose for each drive, in the daemon's log.
  EXPECT_NE(r.err.find("drive robotA.j1 (node 1): feedback TPDO1 statusword 0x6041"), std::string::npos) << r.err;

  // Table 2: the steps of a workpiece follow each other.
  const std::vector<std::string> order = {"A_pick_raw", "A_place_stage", "S_to_B", "B_mill",
                                          "B_finish",   "S_to_A",        "A_pick_done", "A_place_fixture"};
  std::map<int, std::map<std::string, Span>> spans;
  for (const auto& e : cellvisor::test::read_json_lines(events)) {
    EXPECT_NE(e["kind"], "device.fault") << e.dump();
    if (!e.contains("workpiece") || !e.contains("transition")) continue;
    auto& s = spans[e["workpiece"].get<int>()][e["transition"].get<std::string>()];
    if (e["kind"] == "step.start") s.start = e["time"].get<double>();
    if (e["kind"] == "step.complete") s.end = e["time"].get<double>();
  }
  ASSERT_EQ(spans.size(), 2u);
  for (const auto& [wp, s] : spans)
    for (std::size_t i = 0; i < order.size(); ++i) {
      ASSERT_TRUE(s.contains(order[i])) << "workpiece " << wp << " missing " << order[i];
      EXPECT_GE(s.at(order[i]).end, s.at(order[i]).start) << order[i];
      if (i > 0) {
        EXPECT_GE(s.at(order[i]).start, s.at(order[i - 1]).end) << "workpiece " << wp << ": " << order[i];
      }
    }

  // The drives' own logs: every joint received a stream of CSP set-points (RPDO1) and went
  // through the power states to operation enabled (its statusword TPDO); the stage received its
  // targets by SDO (0x607A) and reported "target reached".
  drives.clear();  // the logs are complete once the drives are gone
  for (int j = 1; j <= kJoints; ++j) {
    const auto setpoints = frames_with_id(logs[std::size_t(j - 1)], 0x200 + unsigned(j));
    EXPECT_GT(setpoints.size(), 100u) << "joint " << j;
    const auto status = frames_with_id(logs[std::size_t(j - 1)], 0x180 + unsigned(j));
    std::set<std::string> states(status.begin(), status.end());
    EXPECT_GE(states.size(), 3u) << "joint " << j;
  }
  const auto sdo = frames_with_id(logs.back(), 0x601);
  std::size_t targets = 0;
  for (const auto& f : sdo)
    if (f.size() >= 8 && f.substr(0, 8) == "237A6000") ++targets;
  EXPECT_EQ(targets, 4u);  // S_to_B and S_to_A for each workpiece
}

TEST(CanopenHubCell, ADriveKilledMidMoveHoldsTheCellNamingTheJoint) {
  HubCell hc;
  const std::string events = scratch("kill_events.jsonl");
  std::remove(events.c_str());
  auto daemon = std::async(std::launch::async, [&] {
    return run(hc.daemon("--param workpieces=1 --event-log " + events), scratch("kill"));
  });
  // Joint 3's drive dies while Robot A moves: its second step (a step may start while the
  // bring-up still runs, the second one is sure to find the axes up and moving).
  bool moving = false;
  for (int i = 0; i < 600 && !moving; ++i) {
    std::this_thread::sleep_for(50ms);
    int starts = 0;
    for (const auto& e : cellvisor::test::read_json_lines(events))
      if (e["kind"] == "step.start" && e["device"] == "robotA") ++starts;
    moving = starts >= 2;
  }
  ASSERT_TRUE(moving) << "Robot A never started";
  std::this_thread::sleep_for(300ms);
  hc.drives[2]->kill(SIGKILL);
  ASSERT_EQ(daemon.wait_for(60s), std::future_status::ready);
  const auto r = daemon.get();
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("cell ended Held"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("(node 3): heartbeat lost (none within 1500 ms)"), std::string::npos) << r.err;
  bool fault_named = false;
  for (const auto& e : cellvisor::test::read_json_lines(events))
    if (e["kind"] == "device.fault" && e.dump().find("(node 3): heartbeat lost") != std::string::npos)
      fault_named = true;
  EXPECT_TRUE(fault_named);
}
