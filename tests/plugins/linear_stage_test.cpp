// The linear_stage plugin from its shared library, in the supervisor, in virtual time, against
// simulated CiA 402 drives on a virtual bus: Profile Position moves to stations and positions,
// refusals before anything is sent, quick stop on cancel and emergency stop, and drive faults
// (EMCY, heartbeat loss) becoming device faults.
#include "plugin_cell.hpp"

using namespace plugintest;
using canopen::cia402::State;

namespace {

constexpr canopen::NodeId kNode = 4;

std::string stage_cell(const std::string& bus, bool simulate, const std::string& extra = "",
                       const std::string& net = "") {
  return R"({"cell": "stage-test",
    "devices": {"stage": {"type": "linear_stage", "bus": ")" + bus + R"(", "node": 4, "stroke_mm": 1500,
                          "stations": {"A": 0, "B": 1500, "mid": 750}, "velocity_mm_s": 500,
                          "acceleration_mm_s2": 1000, "counts_per_mm": 100, "simulate": )" +
         (simulate ? "true" : "false") + extra + R"(}},
    "net": )" + (net.empty() ? R"({"places": {"a": {"tokens": 1}, "b": {}},
             "transitions": {"go": {"in": {"a": 1}, "out": {"b": 1},
                                    "do": {"device": "stage", "instruction": "move", "args": {"to": "B"}}}},
             "final": [{"b": 1}]})" : net) + "}";
}

}  // namespace

TEST(LinearStage, MovesToStationsAndPositionsInProfilePosition) {
  const auto bus = unique_bus("stage");
  PluginCell cell(stage_cell(bus, true));
  ASSERT_TRUE(cell.diagnostics.empty()) << cell.diagnostics[0].message;
  auto& seen = cell.listen(bus);
  cell.bring_up_manual();
  ASSERT_TRUE(cell.run_until([&] { return cell.status("stage")["ready"] == true; }, 10s));
  EXPECT_EQ(cell.status("stage")["state"], "operation enabled");
  // Bring-up wrote the stroke as the drive's software limits.
  auto min_limit = sdo_writes(seen, kNode, 0x607D, 1), max_limit = sdo_writes(seen, kNode, 0x607D, 2);
  ASSERT_EQ(min_limit.size(), 1u);
  ASSERT_EQ(max_limit.size(), 1u);
  EXPECT_EQ(sdo_value(min_limit[0].frame), 0);
  EXPECT_EQ(sdo_value(max_limit[0].frame), 150'000);

  const auto start = cell.clock.now();
  auto out = cell.execute("stage", "move", {{"to", "B"}});
  ASSERT_TRUE(out.ok) << out.code << ": " << out.message;
  // 1500 mm at 500 mm/s with 1000 mm/s^2 ramps: 3 s cruise plus 0.5 s of ramps, and the SDO exchange.
  const double took = to_seconds(cell.clock.now() - start);
  EXPECT_GT(took, 3.4);
  EXPECT_LT(took, 3.7);
  // Target reached: the last feedback PDO may be a control period behind the motor.
  EXPECT_NEAR(out.result["position_mm"].get<double>(), 1500.0, 0.5);
  EXPECT_EQ(out.result["station"], "B");
  auto targets = sdo_writes(seen, kNode, 0x607A);
  ASSERT_EQ(targets.size(), 1u);
  EXPECT_EQ(sdo_value(targets[0].frame), 150'000);
  cell.run_for(100ms);
  EXPECT_NEAR(cell.status("stage")["position_mm"].get<double>(), 1500.0, 0.01);
  EXPECT_EQ(cell.status("stage")["station"], "B");

  out = cell.execute("stage", "move", {{"position_mm", 420.5}});
  ASSERT_TRUE(out.ok) << out.message;
  EXPECT_NEAR(out.result["position_mm"].get<double>(), 420.5, 0.5);
  out = cell.execute("stage", "move", {{"to", "A"}});
  ASSERT_TRUE(out.ok) << out.message;
  EXPECT_NEAR(out.result["position_mm"].get<double>(), 0.0, 0.5);
}

TEST(LinearStage, TargetOutsideTheStrokeIsRefusedBeforeAnythingIsSent) {
  const auto bus = unique_bus("stage");
  PluginCell cell(stage_cell(bus, true));
  auto& seen = cell.listen(bus);
  cell.bring_up_manual();
  ASSERT_TRUE(cell.run_until([&] { return cell.status("stage")["ready"] == true; }, 10s));
  cell.run_for(200ms);
  seen.clear();
  for (double mm : {1500.5, -1.0, 1e9}) {
    auto out = cell.execute("stage", "move", {{"position_mm", mm}});
    EXPECT_FALSE(out.ok);
    EXPECT_EQ(out.code, "out_of_stroke");
    EXPECT_TRUE(contains(out.message, "outside the stroke [0, 1500 mm] of stage; nothing moved")) << out.message;
  }
  cell.run_for(1s);
  // Not a single SDO request went to the drive (targets and controlwords go by SDO).
  for (const auto& s : seen) EXPECT_NE(s.frame.id, 0x600u + kNode) << can::to_string(s.frame);
  EXPECT_NEAR(cell.status("stage")["position_mm"].get<double>(), 0.0, 1e-9);
  // An unknown station is refused by the instruction's schema before it reaches the device.
  auto out = cell.execute("stage", "move", {{"to", "C"}});
  EXPECT_EQ(out.code, "refused_by_supervisor");
  EXPECT_TRUE(contains(out.message, "invalid args at /to")) << out.message;
}

TEST(LinearStage, ConfigurationErrorsAreLocated) {
  auto first = [](const std::string& text) {
    PluginCell cell(text);
    return cell.diagnostics.empty() ? std::string("none") : cell.diagnostics[0].pointer + ": " + cell.diagnostics[0].message;
  };
  EXPECT_EQ(first(stage_cell("virtual:x", true, R"(, "stations": {"far": 1600})")),
            "/devices/stage/stations/far: station far at 1600 mm is outside the stroke [0, 1500 mm]");
  EXPECT_EQ(first(stage_cell("socketcan:can0", false)),
            "/devices/stage/bus: bus \"socketcan:can0\" is real hardware, which only runs in real time; in virtual "
            "time use a virtual: bus with \"simulate\": true");
  // Types and ranges are the settings schema's, checked by the loader before configure().
  EXPECT_TRUE(contains(first(stage_cell("virtual:x", true, R"(, "velocity": 3)")),
                       "/devices/stage/velocity: unknown setting \"velocity\"; allowed here: "))
      << first(stage_cell("virtual:x", true, R"(, "velocity": 3)"));
  EXPECT_EQ(first(stage_cell("virtual:x", true, R"(, "node": 200)")),
            "/devices/stage/node: 200 is above the maximum 127");
  EXPECT_EQ(first(stage_cell("virtual:x", true, R"(, "sdo_timeout_ms": 5)")),
            "/devices/stage/sdo_timeout_ms: 5 is below the minimum 10");
  EXPECT_EQ(first(stage_cell("virtual:x", true, R"(, "initial_mm": 1501)")),
            "/devices/stage/initial_mm: initial_mm 1501 mm is outside the stroke [0, 1500 mm]");
  EXPECT_EQ(first(stage_cell("virtual:x", true, R"(, "sdo_timeout_ms": 2000)")), "none");
}

TEST(LinearStage, EmergencyStopQuickStopsTheMove) {
  const auto bus = unique_bus("stage");
  PluginCell cell(stage_cell(bus, false));
  auto& drive = cell.add_drive(bus, {.node = kNode});
  auto& seen = cell.listen(bus);
  cell.bring_up_manual();
  ASSERT_TRUE(cell.run_until([&] { return cell.status("stage")["ready"] == true; }, 10s));
  auto out = cell.start("stage", "move", {{"to", "B"}});
  cell.run_for(1500ms);
  ASSERT_GT(drive.velocity(), 40'000);  // cruising at 500 mm/s
  ASSERT_TRUE(cell.sup->estop("test").ok);
  ASSERT_TRUE(cell.run_until([&] { return out->has_value(); }, 1s));
  EXPECT_EQ((*out)->code, "emergency_stop");
  ASSERT_TRUE(cell.run_until([&] { return drive.velocity() == 0 && drive.state() == State::switch_on_disabled; }, 2s));
  const auto stopped_at = drive.position();
  EXPECT_LT(stopped_at, 100'000);
  auto cw = sdo_writes(seen, kNode, 0x6040);
  ASSERT_FALSE(cw.empty());
  EXPECT_EQ(sdo_value(cw.back().frame) & 0xFFFF, 0x0002);  // quick stop
  cell.run_for(1s);
  EXPECT_EQ(drive.position(), stopped_at);
  EXPECT_TRUE(cell.status("stage")["emergency_stopped"].get<bool>());
  // Latched until the operator clears; then the stage enables again and finishes the move.
  EXPECT_EQ(cell.execute("stage", "move", {{"to", "B"}}).code, "emergency_stop");
  ASSERT_TRUE(cell.run_until_state(packml::State::Aborted));
  ASSERT_TRUE(cell.sup->command(packml::Command::Clear).ok);
  ASSERT_TRUE(cell.run_until_state(packml::State::Stopped));
  auto again = cell.execute("stage", "move", {{"to", "B"}});
  ASSERT_TRUE(again.ok) << again.code << ": " << again.message;
  EXPECT_NEAR(drive.position(), 150'000, 5);
}

TEST(LinearStage, ATimedOutStepIsCancelledWithAQuickStopAndResumesOnUnhold) {
  const auto bus = unique_bus("stage");
  const std::string net = R"({"places": {"a": {"tokens": 1}, "b": {}},
      "transitions": {"go": {"in": {"a": 1}, "out": {"b": 1}, "timeout_s": 2.5,
                             "do": {"device": "stage", "instruction": "move", "args": {"to": "B"}}}},
      "final": [{"b": 1}]})";
  PluginCell cell(stage_cell(bus, false, "", net));
  auto& drive = cell.add_drive(bus, {.node = kNode});
  cell.sup->bring_up();
  ASSERT_TRUE(cell.run_until_state(packml::State::Idle));
  ASSERT_TRUE(cell.sup->command(packml::Command::Start).ok);
  ASSERT_TRUE(cell.run_until_state(packml::State::Held)) << cell.sup->state_reason();
  EXPECT_TRUE(contains(cell.sup->state_reason(), "timeout")) << cell.sup->state_reason();
  ASSERT_TRUE(cell.run_until([&] { return drive.velocity() == 0 && drive.state() == State::switch_on_disabled; }, 2s));
  EXPECT_LT(drive.position(), 150'000 - 10'000);
  // Unhold retries the step: the stage enables again and completes from where it stopped.
  ASSERT_TRUE(cell.sup->command(packml::Command::Unhold).ok);
  ASSERT_TRUE(cell.run_until_state(packml::State::Complete)) << cell.sup->state_reason();
  EXPECT_NEAR(drive.position(), 150'000, 5);
}

TEST(LinearStage, AnOvercurrentInTheDriveBecomesADeviceFault) {
  const auto bus = unique_bus("stage");
  PluginCell cell(stage_cell(bus, false));
  auto& drive = cell.add_drive(bus, {.node = kNode});
  cell.bring_up_manual();
  ASSERT_TRUE(cell.run_until([&] { return cell.status("stage")["ready"] == true; }, 10s));
  auto out = cell.start("stage", "move", {{"to", "B"}});
  cell.run_for(1s);
  drive.inject_overcurrent();
  ASSERT_TRUE(cell.run_until([&] { return out->has_value(); }, 1s));
  EXPECT_EQ((*out)->code, "device_fault");
  auto faults = cell.of_kind("device.fault");
  ASSERT_EQ(faults.size(), 1u);
  EXPECT_EQ(faults[0].data["device"], "stage");
  EXPECT_EQ(faults[0].data["code"], "emergency");
  EXPECT_EQ(faults[0].data["message"], "drive stage (node 4): EMCY 0x2310 over-current");
  EXPECT_EQ(cell.sup->device_status_json("stage")["state"], "fault");
  // The operator's reset re-activates the device: the node is reset and moves again.
  ASSERT_TRUE(cell.sup->command(packml::Command::Stop).ok);
  ASSERT_TRUE(cell.run_until_state(packml::State::Stopped));
  ASSERT_TRUE(cell.sup->command(packml::Command::Reset).ok);
  ASSERT_TRUE(cell.run_until_state(packml::State::Idle)) << cell.sup->state_reason();
  EXPECT_EQ(cell.sup->device_status_json("stage")["state"], "active");
  ASSERT_TRUE(cell.run_until([&] { return cell.status("stage")["ready"] == true; }, 10s));
  auto again = cell.execute("stage", "move", {{"to", "B"}});
  ASSERT_TRUE(again.ok) << again.code << ": " << again.message;
  EXPECT_NEAR(drive.position(), 150'000, 5);
}

TEST(LinearStage, LostHeartbeatOfTheDriveBecomesADeviceFault) {
  const auto bus = unique_bus("stage");
  PluginCell cell(stage_cell(bus, false));
  auto& drive = cell.add_drive(bus, {.node = kNode});
  cell.bring_up_manual();
  ASSERT_TRUE(cell.run_until([&] { return cell.status("stage")["ready"] == true; }, 10s));
  cell.run_for(1s);
  EXPECT_TRUE(cell.of_kind("device.fault").empty());
  drive.set_heartbeat_silent(true);
  ASSERT_TRUE(cell.run_until([&] { return !cell.of_kind("device.fault").empty(); }, 2s));
  auto f = cell.of_kind("device.fault")[0];
  EXPECT_EQ(f.data["code"], "heartbeat_lost");
  EXPECT_EQ(f.data["message"], "drive stage (node 4): heartbeat lost (none within 350 ms)");
  auto out = cell.execute("stage", "move", {{"to", "B"}});
  EXPECT_FALSE(out.ok);
}

TEST(LinearStage, MovesInRealTimeToo) {
  // The same device on the steady clock; generous heartbeat times, as the test machine may be busy.
  const auto bus = unique_bus("stage");
  PluginCell cell(stage_cell(bus, true, R"(, "heartbeat_timeout_ms": 2000, "master_heartbeat_timeout_ms": 2000)"),
                  std::string(CELLVISOR_SOURCE_DIR) + "/cells/test.json", true);
  ASSERT_TRUE(cell.diagnostics.empty()) << cell.diagnostics[0].message;
  cell.bring_up_manual();
  ASSERT_TRUE(cell.run_until([&] { return cell.status("stage")["ready"] == true; }, 10s));
  auto out = cell.execute("stage", "move", {{"position_mm", 100}}, 30s);
  ASSERT_TRUE(out.ok) << out.code << ": " << out.message;
  EXPECT_NEAR(out.result["position_mm"].get<double>(), 100.0, 0.5);
}

TEST(LinearStage, RunsOnADriveWithTwoTpdosAndReportsWhereItStands) {
  const auto bus = unique_bus("stage");
  PluginCell cell(stage_cell(bus, false));
  auto& drive = cell.add_drive(bus, {.node = kNode, .tpdo_count = 2});
  cell.bring_up_manual();
  ASSERT_TRUE(cell.run_until([&] { return cell.status("stage")["ready"] == true; }, 10s));
  EXPECT_TRUE(contains(cell.status("stage")["feedback"].get<std::string>(),
                       "by SDO every 50 ms: following error actual 0x60F4 (the drive has 2 TPDOs)"))
      << cell.status("stage")["feedback"];
  for (double mm : {1500.0, 420.37, 0.0}) {
    auto out = cell.execute("stage", "move", {{"position_mm", mm}});
    ASSERT_TRUE(out.ok) << out.code << ": " << out.message;
    // The position in the result is the drive's own at "target reached", not the last PDO's.
    EXPECT_DOUBLE_EQ(out.result["position_mm"].get<double>(), drive.position() / 100.0);
    EXPECT_NEAR(out.result["position_mm"].get<double>(), mm, 0.11);
  }
  EXPECT_TRUE(cell.of_kind("device.fault").empty());
}

TEST(LinearStage, AnAbortDuringBringUpIsADeviceFaultInWords) {
  const auto bus = unique_bus("stage");
  PluginCell cell(stage_cell(bus, false));
  cell.add_drive(bus, {.node = kNode, .refused_writes = {{0x6065, 0, 0x06090030}}});
  cell.sup->bring_up();
  ASSERT_TRUE(cell.run_until([&] { return !cell.of_kind("device.fault").empty(); }, 10s));
  const auto f = cell.of_kind("device.fault")[0];
  EXPECT_EQ(f.data["device"], "stage");
  EXPECT_EQ(f.data["code"], "sdo_abort");
  EXPECT_EQ(f.data["message"],
            "activation failed: drive stage: setting the following error window to 500: node 4: SDO download "
            "0x6065:00 aborted by the node: invalid value for parameter (0x06090030)");
  EXPECT_EQ(cell.status("stage")["ready"], false);
}

// A drive whose PDO mapping is fixed (every mapping write answered with "read only") and no EDS:
// each PDO it refuses is left out, and the stage runs on SDO polling alone, saying so.
TEST(LinearStage, RunsBySdoPollingOnADriveThatRefusesThePdoMapping) {
  const auto bus = unique_bus("stage");
  PluginCell cell(stage_cell(bus, false));
  auto& seen = cell.listen(bus);
  std::vector<canopen::SimulatedDriveOptions::RefusedWrite> refused;
  for (std::uint16_t index : {0x1A00, 0x1A01, 0x1A02, 0x1A03, 0x1600})
    refused.push_back({index, 0, 0x06010002});
  auto& drive = cell.add_drive(bus, {.node = kNode, .refused_writes = refused});
  cell.bring_up_manual();
  ASSERT_TRUE(cell.run_until([&] { return cell.status("stage")["ready"] == true; }, 10s))
      << cell.status("stage").dump();
  const std::string plan = cell.status("stage")["feedback"].get<std::string>();
  EXPECT_EQ(
      plan.rfind(
          "by SDO every 50 ms: statusword 0x6041, position actual 0x6064, velocity actual 0x606C, "
          "following error actual 0x60F4, mode display 0x6061 (the drive has 4 TPDOs; refused: 5 "
          "PDOs)",
          0),
      0u)
      << plan;
  EXPECT_TRUE(contains(plan, "no CSP: the drive refused the mapping of its RPDO")) << plan;
  const auto brought_up = seen.size();
  for (double mm : {1500.0, 0.0}) {
    auto out = cell.execute("stage", "move", {{"position_mm", mm}});
    ASSERT_TRUE(out.ok) << out.code << ": " << out.message;
    EXPECT_DOUBLE_EQ(out.result["position_mm"].get<double>(), drive.position() / 100.0);
    EXPECT_NEAR(out.result["position_mm"].get<double>(), mm, 0.11);
  }
  EXPECT_TRUE(cell.of_kind("device.fault").empty());
  // The drive sent no PDO (each stayed disabled once its mapping was refused); the statusword
  // came by SDO upload (0x40 0x41 0x60).
  std::size_t pdos = 0, status_reads = 0;
  for (std::size_t i = brought_up; i < seen.size(); ++i) {
    const auto& f = seen[i].frame;
    if (f.id >= 0x180 + kNode && f.id <= 0x480 + kNode && (f.id & 0x7F) == kNode) ++pdos;
    if (f.id == 0x600u + kNode && f.len >= 4 && f.data[0] == 0x40 && f.data[1] == 0x41 &&
        f.data[2] == 0x60)
      ++status_reads;
  }
  EXPECT_EQ(pdos, 0u);
  EXPECT_GT(status_reads, 10u);
}

TEST(LinearStage, RealTimeRefusesHeartbeatTimeoutsTheMachineCannotKeep) {
  auto first = [](const std::string& extra) {
    PluginCell cell(stage_cell(unique_bus("stage"), true, extra), std::string(CELLVISOR_SOURCE_DIR) + "/cells/test.json",
                    true);
    return cell.diagnostics.empty() ? std::string("none")
                                    : cell.diagnostics[0].pointer + ": " + cell.diagnostics[0].message;
  };
  // The defaults in real time cover a loaded machine.
  EXPECT_EQ(first(""), "none");
  EXPECT_EQ(first(R"(, "heartbeat_timeout_ms": 350)"),
            "/devices/stage/heartbeat_timeout_ms: heartbeat_timeout_ms 350 is too short in real time: the drives' "
            "heartbeat every 100 ms can arrive up to 700 ms late on a loaded machine (docs/canopen.md, \"Real time\"); "
            "set heartbeat_timeout_ms to at least 800, or run the cell in virtual time");
  EXPECT_EQ(first(R"(, "master_heartbeat_timeout_ms": 500)"),
            "/devices/stage/master_heartbeat_timeout_ms: master_heartbeat_timeout_ms 500 is too short in real time: "
            "the master's heartbeat every 100 ms can arrive up to 700 ms late on a loaded machine (docs/canopen.md, "
            "\"Real time\"); set master_heartbeat_timeout_ms to at least 800, or run the cell in virtual time");
  // In virtual time nothing is late: the short ones stand.
  PluginCell virtual_cell(stage_cell(unique_bus("stage"), true, R"(, "heartbeat_timeout_ms": 350)"));
  EXPECT_TRUE(virtual_cell.diagnostics.empty());
}
