// The light-machining-modular cell on a real bus, every part its own process: a
// cellvisor-canhub, seven cellvisor-drive-sim processes for Robot A's joints and one for the
// stage, and cellvisord with the real plugins and "simulate": false, in real time (milling
// scaled down). It runs to Complete in the order of the paper's Table 2, and each drive's own
// candump log shows the set-points it received and the state changes it went through.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <future>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <thread>

#include "api_harness.hpp"
#include "process.hpp"
#include "support/run.hpp"
#include "support/steps.hpp"

using cellvisor::test::run;
using nlohmann::json;
using namespace std::chrono_literals;

using cellvisor::test::frames_with_id;

namespace {

const std::string kCell = std::string(CELLVISOR_SOURCE_DIR) + "/cells/light-machining-modular.json";
constexpr int kJoints = 7;
constexpr double kCountsPerRad = 10000;  // the modular_robot's default

std::string scratch(const std::string& name) {
  return ::testing::TempDir() + "/hub_cell_" + name;
}

// A frame of a candump log: when (seconds since the epoch) and its data in hex.
struct LogFrame {
  double time;
  std::string data;
};
std::vector<LogFrame> timed_frames(const std::string& log, unsigned id) {
  char prefix[8];
  std::snprintf(prefix, sizeof prefix, " %03X#", id);
  std::vector<LogFrame> out;
  std::istringstream in(cellvisor::test::read_file(log));
  for (std::string line; std::getline(in, line);) {
    const auto at = line.find(prefix);
    if (at != std::string::npos && line.size() > 1 && line[0] == '(')
      out.push_back({std::stod(line.substr(1)), line.substr(at + 5)});
  }
  return out;
}

std::size_t count_of(const std::vector<std::string>& frames, const std::string& data) {
  return std::size_t(std::count(frames.begin(), frames.end(), data));
}

double wall_now() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

// Until Robot A has started its second step (a step may start while the bring-up still runs, the
// second one is sure to find the axes up and moving).
bool robot_moving(const std::string& events) {
  for (int i = 0; i < 600; ++i) {
    std::this_thread::sleep_for(50ms);
    int starts = 0;
    for (const auto& e : cellvisor::test::read_json_lines(events))
      if (e["kind"] == "step.start" && e["device"] == "robotA") ++starts;
    if (starts >= 2) return true;
  }
  return false;
}

// The hub, the eight drive processes (each with its candump log) and the daemon's command line.
struct HubCell {
  // stage_options: more cellvisor-drive-sim options for the stage's drive.
  explicit HubCell(const std::vector<std::string>& stage_options = {})
      : hub({CELLVISOR_CANHUB, "--listen", "127.0.0.1:0", "--quiet"}) {
    const auto listening = hub.read_line(5s);
    if (!listening) throw std::runtime_error("cellvisor-canhub did not start");
    const std::string port = listening->substr(listening->rfind(':') + 1);
    robot_bus = "socketcand:127.0.0.1:" + port + "/robotA";
    stage_bus = "socketcand:127.0.0.1:" + port + "/stage";
    for (int j = 1; j <= kJoints; ++j) {
      logs.push_back(scratch("joint" + std::to_string(j) + ".log"));
      drives.push_back(start_joint(j, logs.back()));
    }
    logs.push_back(scratch("stage.log"));
    std::remove(logs.back().c_str());
    std::vector<std::string> stage = {CELLVISOR_DRIVE_SIM, "--bus",    stage_bus, "--node", "1",
                                      "--can-log",         logs.back()};
    stage.insert(stage.end(), stage_options.begin(), stage_options.end());
    drives.push_back(std::make_unique<cotest::Process>(stage));
    for (auto& d : drives)
      if (!d->read_line(5s)) throw std::runtime_error("a drive simulator did not boot");
  }

  // Joint j's drive process, standing where the cell's initial_q puts the joint, its frames in
  // `log`.
  std::unique_ptr<cotest::Process> start_joint(int j, const std::string& log) const {
    static const json cell = json::parse(cellvisor::test::read_file(kCell));
    const double q = cell["devices"]["robotA"]["initial_q"][std::size_t(j - 1)].get<double>();
    std::remove(log.c_str());
    return std::make_unique<cotest::Process>(std::vector<std::string>{
        CELLVISOR_DRIVE_SIM, "--bus", robot_bus, "--node", std::to_string(j), "--initial-position",
        std::to_string(std::lround(q * kCountsPerRad)), "--can-log", log});
  }

  // The cell's settings for these buses, as cellvisord arguments.
  std::vector<std::string> settings() const {
    return {"--set", "/devices/robotA/bus=\"" + robot_bus + "\"", "--set",
            "/devices/robotA/simulate=false",
            // A shared machine does not keep a 250 Hz stream (docs/canopen.md, "Real time"): a
            // slower cycle, and a following-error window that rides out a late set-point.
            "--set", "/devices/robotA/sync_hz=100", "--set",
            "/devices/robotA/following_error_rad=3", "--set",
            "/devices/stage/bus=\"" + stage_bus + "\"", "--set", "/devices/stage/simulate=false",
            "--set", "/devices/robotB/instructions/mill/duration_s={\"min\": 0.5, \"max\": 0.8}"};
  }

  std::string daemon(const std::string& extra) const {
    std::string cmd = std::string(CELLVISOR_BINARY_DIR) + "/bin/cellvisord --listen 127.0.0.1:0 " +
                      kCell + " --autostart --exit-when-complete --log-level info";
    for (const auto& a : settings()) cmd += " '" + a + "'";
    return cmd + " " + extra;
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
  auto r =
      run(hc.daemon("--param workpieces=2 --event-log " + events + " --summary-json " + summary),
          scratch("run"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json sum = json::parse(cellvisor::test::read_file(summary));
  EXPECT_EQ(sum["state"], "Complete");
  EXPECT_EQ(sum["workpieces_done"], 2);
  EXPECT_EQ(sum["steps_failed"], 0);
  // What the bring-up chose for each drive, in the daemon's log.
  EXPECT_NE(r.err.find("drive robotA.j1 (node 1): feedback TPDO1 statusword 0x6041"),
            std::string::npos)
      << r.err;

  // Table 2: the steps of a workpiece follow each other.
  const std::vector<std::string> order = {"A_pick_raw",  "A_place_stage",  "S_to_B",
                                          "B_mill",      "B_finish",       "S_to_A",
                                          "A_pick_done", "A_place_fixture"};
  const auto run_events = cellvisor::test::read_json_lines(events);
  for (const auto& e : run_events) EXPECT_NE(e["kind"], "device.fault") << e.dump();
  const auto spans = cellvisor::test::spans_of(run_events);
  ASSERT_EQ(spans.size(), 2u);
  ASSERT_NO_FATAL_FAILURE(cellvisor::test::expect_in_order(spans, order));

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
  // Joint 3's drive dies while Robot A moves.
  ASSERT_TRUE(robot_moving(events)) << "Robot A never started";
  std::this_thread::sleep_for(300ms);
  hc.drives[2]->kill(SIGKILL);
  ASSERT_EQ(daemon.wait_for(60s), std::future_status::ready);
  const auto r = daemon.get();
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("cell ended Held"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("(node 3): heartbeat lost (none within 1500 ms)"), std::string::npos)
      << r.err;
  bool fault_named = false;
  for (const auto& e : cellvisor::test::read_json_lines(events))
    if (e["kind"] == "device.fault" &&
        e.dump().find("(node 3): heartbeat lost") != std::string::npos)
      fault_named = true;
  EXPECT_TRUE(fault_named);
}

using apitest::poll_state;

// The fault above, then the recovery an operator makes: the dead drive's process is started
// again, and the operator stops and resets the cell with cellctl (the reset activates Robot A
// again: every node reset, configured, enabled) and starts it; the step the fault interrupted is
// sent again and the cell finishes. The drives' own logs show the other axes quick-stopped when
// joint 3 died, the restarted drive brought up again, and no step of Robot A or the stage done
// twice.
TEST(CanopenHubCell, ARestartedDriveAndTheOperatorsResetFinishTheCellWithNoStepDoneTwice) {
  HubCell hc;
  const std::string events = scratch("recover_events.jsonl");
  std::remove(events.c_str());
  std::vector<std::string> args = {"--autostart",  "--log-level", "info", "--param",
                                   "workpieces=1", "--event-log", events};
  for (const auto& a : hc.settings()) args.push_back(a);
  apitest::Daemon daemon(args, true, true, kCell);
  auto api = daemon.client(apitest::kOperatorToken);

  ASSERT_TRUE(robot_moving(events)) << "Robot A never started\n" << daemon.stderr_text();
  std::this_thread::sleep_for(300ms);
  const double killed_at = wall_now();
  hc.drives[2]->kill(SIGKILL);
  const json held = poll_state(api, "Held", 60s);
  ASSERT_EQ(held["state"], "Held") << held.dump() << "\n" << daemon.stderr_text();
  EXPECT_NE(held.value("reason", "").find("(node 3): heartbeat lost"), std::string::npos)
      << held.dump();

  // The drive comes back (a new process, as after a power cycle), then the operator's commands.
  const std::string relog = scratch("joint3_restarted.log");
  auto restarted = hc.start_joint(3, relog);
  ASSERT_TRUE(restarted->read_line(5s)) << "the restarted drive did not boot";
  const double restarted_at = wall_now();
  // The operator's commands, with cellctl.
  auto cellctl = [&](const std::string& command) {
    const auto r = run(std::string(CELLVISOR_BINARY_DIR) +
                           "/bin/cellctl --host 127.0.0.1:" + std::to_string(daemon.port()) +
                           " --token " + apitest::kOperatorToken + " " + command,
                       scratch("cellctl"));
    EXPECT_EQ(r.exit_code, 0) << "cellctl " << command << ": " << r.out << r.err;
  };
  cellctl("stop");
  ASSERT_EQ(poll_state(api, "Stopped", 30s)["state"], "Stopped") << daemon.stderr_text();
  cellctl("reset");
  ASSERT_EQ(poll_state(api, "Idle", 30s)["state"], "Idle") << daemon.stderr_text();
  cellctl("start");
  const json end = poll_state(api, "Complete", 120s);
  ASSERT_EQ(end["state"], "Complete") << end.dump() << "\n" << daemon.stderr_text();
  EXPECT_EQ(end.value("steps_to_retry", 0), 0);

  // The journal: each step of Table 2 completed once; the interrupted one failed once, kept to
  // be sent again.
  std::map<std::string, int> completed, retried;
  for (const auto& e : cellvisor::test::read_json_lines(events)) {
    if (!e.contains("transition")) continue;
    const auto t = e["transition"].get<std::string>();
    if (e["kind"] == "step.complete") ++completed[t];
    if (e["kind"] == "step.fail" && e.value("routed", "") == "retry") ++retried[t];
  }
  for (const char* t : {"A_pick_raw", "A_place_stage", "S_to_B", "B_mill", "B_finish", "S_to_A",
                        "A_pick_done", "A_place_fixture"})
    EXPECT_EQ(completed[t], 1) << t;
  // Robot A's second step, A_place_stage, runs for seconds: the kill lands in it.
  ASSERT_EQ(retried.size(), 1u);
  EXPECT_EQ(retried.begin()->first, "A_place_stage");
  EXPECT_EQ(retried.begin()->second, 1);

  hc.drives.clear();  // the logs are complete once the drives are gone
  restarted.reset();
  int robot_steps = 0;
  for (const auto& [t, n] : completed)
    if (t.rfind("A_", 0) == 0) robot_steps += n;
  for (int j = 1; j <= kJoints; ++j) {
    if (j == 3) continue;
    const auto& log = hc.logs[std::size_t(j - 1)];
    // Quick stop (controlword 0x0002 by SDO) after joint 3 died and before it was back; the
    // drive's statusword went through quick stop active (0x0217) to switch on disabled (0x0240).
    double stopped = 0;
    for (const auto& f : timed_frames(log, 0x600 + unsigned(j)))
      if (f.data == "2B40600002000000" && f.time >= killed_at && f.time <= restarted_at)
        stopped = f.time;
    ASSERT_GT(stopped, 0) << "joint " << j << " was not quick-stopped";
    bool active = false, disabled = false;
    for (const auto& f : timed_frames(log, 0x180 + unsigned(j))) {
      if (f.time < stopped) continue;
      if (f.data == "1702") active = true;
      if (active && f.data == "4002") disabled = true;
      if (disabled) break;
    }
    EXPECT_TRUE(active && disabled) << "joint " << j;
    // Robot A's steps, from the drive's side: the master reads the position actual value (SDO
    // upload of 0x6064) twice per bring-up (before NMT start, and before the first motion after
    // it), and once per completed instruction.
    const auto sdo = frames_with_id(log, 0x600 + unsigned(j));
    const auto nmt = frames_with_id(log, 0x000);
    char start[8];
    std::snprintf(start, sizeof start, "01%02X", unsigned(j));
    const auto bring_ups = count_of(nmt, start);
    EXPECT_EQ(bring_ups, 2u) << "joint " << j;
    EXPECT_EQ(count_of(sdo, "4064600000000000") - 2 * bring_ups, std::size_t(robot_steps))
        << "joint " << j;
  }
  EXPECT_EQ(robot_steps, 4);
  // The restarted drive was reset, configured (its PDOs mapped again), started and streamed to.
  const auto nmt3 = frames_with_id(relog, 0x000);
  EXPECT_EQ(count_of(nmt3, "8103"), 1u);
  EXPECT_EQ(count_of(nmt3, "0103"), 1u);
  EXPECT_GT(frames_with_id(relog, 0x203).size(), 50u);
  const auto status3 = frames_with_id(relog, 0x183);
  EXPECT_NE(std::find(status3.begin(), status3.end(), "3712"), status3.end());
  // The stage drove to each of its two targets once (SDO writes of 0x607A).
  std::size_t targets = 0;
  for (const auto& f : frames_with_id(hc.logs.back(), 0x601))
    if (f.rfind("237A6000", 0) == 0) ++targets;
  EXPECT_EQ(targets, 2u);
}

// The hub dies while Robot A moves: both CANopen devices lose their bus. Each faults with code
// "bus" and a message naming its bus, the cell is Held, and cellvisord goes on answering the API
// (the state, the devices' status). With the hub back, the operator's reset finishes the cell.
TEST(CanopenHubCell,
     AHubKilledMidRunHoldsTheCellNamingTheBusAndTheResetFinishesItOnceTheHubIsBack) {
  HubCell hc;
  const std::string events = scratch("hub_killed_events.jsonl");
  std::remove(events.c_str());
  std::vector<std::string> args = {"--autostart",  "--log-level", "info", "--param",
                                   "workpieces=1", "--event-log", events};
  for (const auto& a : hc.settings()) args.push_back(a);
  apitest::Daemon daemon(args, true, true, kCell);
  auto api = daemon.client(apitest::kObserverToken);

  ASSERT_TRUE(robot_moving(events)) << "Robot A never started\n" << daemon.stderr_text();
  std::this_thread::sleep_for(300ms);
  hc.hub.kill(SIGKILL);
  const json held = poll_state(api, "Held", 60s);
  ASSERT_EQ(held["state"], "Held") << held.dump() << "\n" << daemon.stderr_text();

  // Each device's first fault names its own bus.
  std::map<std::string, json> first_fault;
  for (const auto& e : cellvisor::test::read_json_lines(events))
    if (e["kind"] == "device.fault") first_fault.try_emplace(e["device"].get<std::string>(), e);
  ASSERT_TRUE(first_fault.contains("robotA")) << daemon.stderr_text();
  ASSERT_TRUE(first_fault.contains("stage")) << daemon.stderr_text();
  for (const auto& [device, bus] :
       {std::pair{"robotA", hc.robot_bus}, std::pair{"stage", hc.stage_bus}}) {
    const json& f = first_fault[device];
    EXPECT_EQ(f["code"], "bus") << f.dump();
    EXPECT_EQ(f["message"].get<std::string>().rfind("bus " + bus + " disconnected", 0), 0u)
        << f.dump();
  }
  EXPECT_NE(held.value("reason", "").find("fault: bus: bus socketcand:"), std::string::npos)
      << held.dump();

  // The daemon still answers while the buses try to reconnect, and says what is wrong with each
  // device.
  for (int i = 0; i < 10; ++i) {
    const json s = api.call("cell.state");
    EXPECT_EQ(s["state"], "Held");
    std::this_thread::sleep_for(300ms);
  }
  const json devices = api.call("device.list");
  int faulted = 0;
  for (const auto& d : devices)
    if ((d["name"] == "robotA" || d["name"] == "stage") && d["state"] == "fault") ++faulted;
  EXPECT_EQ(faulted, 2) << devices.dump();
  const json robot = api.call("device.status", {{"device", "robotA"}});
  EXPECT_NE(robot.dump().find("bus " + hc.robot_bus + " disconnected"), std::string::npos)
      << robot.dump();
  ASSERT_TRUE(daemon.running()) << daemon.stderr_text();

  // The hub back on its port: the buses reconnect (the drives boot again), and the operator's
  // stop, reset and start finish the cell.
  const std::string port = hc.robot_bus.substr(
      hc.robot_bus.rfind(':') + 1, hc.robot_bus.find('/') - hc.robot_bus.rfind(':') - 1);
  cotest::Process hub({CELLVISOR_CANHUB, "--listen", "127.0.0.1:" + port, "--quiet"});
  ASSERT_TRUE(hub.read_line(5s)) << "cellvisor-canhub did not start again";
  for (auto& d : hc.drives) EXPECT_TRUE(d->read_line(10s)) << "a drive did not boot again";
  auto op = daemon.client(apitest::kOperatorToken);
  op.call("cell.command", {{"command", "stop"}});
  ASSERT_EQ(poll_state(op, "Stopped", 30s)["state"], "Stopped") << daemon.stderr_text();
  op.call("cell.command", {{"command", "reset"}});
  ASSERT_EQ(poll_state(op, "Idle", 30s)["state"], "Idle") << daemon.stderr_text();
  op.call("cell.command", {{"command", "start"}});
  const json end = poll_state(op, "Complete", 120s);
  ASSERT_EQ(end["state"], "Complete") << end.dump() << "\n" << daemon.stderr_text();
  std::map<std::string, int> completed;
  for (const auto& e : cellvisor::test::read_json_lines(events))
    if (e["kind"] == "step.complete") ++completed[e["transition"].get<std::string>()];
  EXPECT_EQ(completed.size(), 8u);
  for (const auto& [t, n] : completed) EXPECT_EQ(n, 1) << t;

  ::kill(daemon.pid(), SIGTERM);
  EXPECT_EQ(daemon.wait_exit(30s), 0) << daemon.stderr_text();
}

// The stage's drive answers every PDO mapping write with "read only" (a drive with a fixed
// mapping, `cellvisor-drive-sim --refuse-write`) and the cell gives no EDS: the stage runs on SDO
// polling, the daemon warns naming the drive and the refusals, and the cell completes.
TEST(CanopenHubCell, AStageDriveThatRefusesThePdoMappingRunsTheCellBySdoPolling) {
  std::vector<std::string> refuse;
  for (const char* object : {"1A00", "1A01", "1A02", "1A03", "1600"})
    refuse.insert(refuse.end(), {"--refuse-write", std::string(object) + ":0:06010002"});
  HubCell hc(refuse);
  const std::string summary = scratch("polled_summary.json");
  auto r = run(hc.daemon("--param workpieces=1 --summary-json " + summary), scratch("polled"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(json::parse(cellvisor::test::read_file(summary))["state"], "Complete");
  EXPECT_NE(
      r.err.find(
          "[warning] [stage] drive stage (node 1): the drive refused the PDO mapping of TPDO1 (SDO "
          "download 0x1A00:00 aborted by the node: attempt to write a read only object "
          "(0x06010002))"),
      std::string::npos)
      << r.err;
  EXPECT_NE(
      r.err.find("[stage] drive stage (node 1): feedback by SDO every 50 ms: statusword 0x6041"),
      std::string::npos)
      << r.err;

  hc.drives.clear();
  // The stage's drive sent no PDO (each stayed disabled once its mapping was refused), its
  // statusword was read by SDO (upload of 0x6041), and it drove to its two targets once each.
  const auto& log = hc.logs.back();
  for (unsigned cob : {0x181u, 0x281u, 0x381u, 0x481u})
    EXPECT_TRUE(frames_with_id(log, cob).empty()) << cob;
  const auto sdo = frames_with_id(log, 0x601);
  EXPECT_GT(count_of(sdo, "4041600000000000"), 20u);
  std::size_t targets = 0;
  for (const auto& f : sdo)
    if (f.rfind("237A6000", 0) == 0) ++targets;
  EXPECT_EQ(targets, 2u);
}
