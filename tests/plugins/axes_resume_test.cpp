// The CANopen plugins after cellvisord dies mid-move and comes back: the supervisor and its
// devices go at once, as in a crash (nothing deactivated; the master's heartbeat stops with
// them), while the test's simulated drives on the virtual bus live on; a new supervisor resumes
// the run from the events the first one published. The interrupted step is resolved from the
// drives' measured positions (Device::query_outcome), and the first motion after the resume
// starts from where the drives stand. In virtual time, in process.
#include "plugin_cell.hpp"

using namespace plugintest;
using canopen::cia402::State;

namespace {

constexpr canopen::NodeId kStageNode = 4;

std::string stage_cell(const std::string& bus) {
  return R"({"cell": "stage-resume",
    "devices": {"stage": {"type": "linear_stage", "bus": ")" +
         bus + R"(", "node": 4, "stroke_mm": 1500,
                          "stations": {"A": 0, "B": 1500}, "velocity_mm_s": 500,
                          "acceleration_mm_s2": 1000, "counts_per_mm": 100, "simulate": false}},
    "net": {"places": {"a": {"tokens": 1}, "b": {}},
            "transitions": {"go": {"in": {"a": 1}, "out": {"b": 1},
                                   "do": {"device": "stage", "instruction": "move", "args": {"to": "B"}}}},
            "final": [{"b": 1}]}})";
}

const std::string kCellFile = std::string(CELLVISOR_SOURCE_DIR) + "/cells/test.json";

// cellvisord dies: the supervisor and its devices are gone without a word to the drives. A new
// one, on the same cell, resumes the run from what the first one published.
ResumeSummary restart(PluginCell& cell, const std::string& text) {
  auto events = cell.events;
  cell.sup.reset();
  cell.sup =
      std::make_unique<Supervisor>(cell.io, cell.clock, cell.plugins, parse_cell(text, kCellFile));
  EXPECT_TRUE(cell.sup->prepare().empty());
  cell.sup->subscribe([&cell](const Event& e) { cell.events.push_back(e); });
  return cell.sup->resume(nullptr, events, events.back().seq);
}

// Starts the cell's one step in production and runs until `when` holds while it is under way.
void run_into_the_move(PluginCell& cell, const std::function<bool()>& when) {
  cell.sup->bring_up();
  ASSERT_TRUE(cell.run_until_state(packml::State::Idle)) << cell.sup->state_reason();
  ASSERT_TRUE(cell.sup->command(packml::Command::Start).ok);
  ASSERT_TRUE(cell.run_until([&] { return !cell.of_kind("step.start").empty() && when(); }, 60s));
  ASSERT_TRUE(cell.of_kind("step.complete").empty());
}

std::vector<Event> resumed(const PluginCell& cell, const std::string& kind) {
  std::vector<Event> out;
  for (const auto& e : cell.of_kind(kind))
    if (e.data.value("resumed", false)) out.push_back(e);
  return out;
}

}  // namespace

// Killed while decelerating into B: the drive finishes its profile by itself before its
// master-heartbeat consumer time runs out, stands at B, and the step is done from its position.
TEST(AxesResume, AMoveTheDriveFinishedByItselfIsDone) {
  const auto bus = unique_bus("stage");
  const auto text = stage_cell(bus);
  PluginCell cell(text);
  ASSERT_TRUE(cell.diagnostics.empty()) << cell.diagnostics[0].message;
  auto& drive = cell.add_drive(bus, {.node = kStageNode});
  auto& seen = cell.listen(bus);
  run_into_the_move(cell, [&] { return drive.position() >= 145'000; });
  const auto sum = restart(cell, text);
  EXPECT_EQ(drive.position(), 150'000);
  EXPECT_EQ(drive.state(), State::fault);  // it lost its master meanwhile, standing
  EXPECT_TRUE(sum.unresolved.empty());
  EXPECT_EQ(sum.state, packml::State::Held);
  const auto done = resumed(cell, "step.complete");
  ASSERT_EQ(done.size(), 1u);
  EXPECT_EQ(done[0].data["transition"], "go");
  EXPECT_NEAR(done[0].data["result"]["position_mm"].get<double>(), 1500.0, 1e-9);
  EXPECT_EQ(done[0].data["result"]["station"], "B");
  EXPECT_EQ(done[0].data["result"]["resumed_from"], "the drives' measured positions");
  ASSERT_TRUE(cell.sup->command(packml::Command::Unhold).ok);
  ASSERT_TRUE(cell.run_until_state(packml::State::Complete, 30s)) << cell.sup->state_reason();
  // The move's target went to the drive once, before the restart, and never again.
  EXPECT_EQ(sdo_writes(seen, kStageNode, 0x607A).size(), 1u);
}

// Killed mid-cruise: without its master the drive brakes midway; where it stands is neither the
// goal nor where the move began, so the operator decides, told where the drive stands. A retry
// is sent once, from there.
TEST(AxesResume, AMoveStoppedMidwayIsLeftToTheOperatorWithWhereTheDriveStands) {
  const auto bus = unique_bus("stage");
  const auto text = stage_cell(bus);
  PluginCell cell(text);
  auto& drive = cell.add_drive(bus, {.node = kStageNode});
  auto& seen = cell.listen(bus);
  run_into_the_move(cell, [&] { return drive.position() >= 50'000; });
  const auto sum = restart(cell, text);
  const auto stood = drive.position();
  EXPECT_GT(stood, 50'000);
  EXPECT_LT(stood, 100'000);
  ASSERT_EQ(sum.unresolved.size(), 1u);
  EXPECT_EQ(sum.state, packml::State::Held);
  const Json interrupted = cell.sup->state_json()["steps_interrupted"];
  ASSERT_EQ(interrupted.size(), 1u);
  const std::string says = interrupted[0].value("device_says", "");
  EXPECT_TRUE(contains(says, "stand neither at the goal nor where it began")) << says;
  EXPECT_TRUE(
      contains(says, "stage at " + std::to_string(stood) + ", goal 150000, drive's target 150000"))
      << says;
  EXPECT_FALSE(cell.sup->command(packml::Command::Unhold).ok);
  ASSERT_TRUE(cell.sup
                  ->resolve(interrupted[0]["id"].get<InstructionId>(),
                            Supervisor::Resolution::retry, "test")
                  .ok);
  ASSERT_TRUE(cell.sup->command(packml::Command::Unhold).ok);
  ASSERT_TRUE(cell.run_until_state(packml::State::Complete, 30s)) << cell.sup->state_reason();
  EXPECT_EQ(drive.position(), 150'000);
  EXPECT_EQ(sdo_writes(seen, kStageNode, 0x607A).size(), 2u);  // the first move and the one retry
}

// Killed before the instruction reached the device: the drive still has its old target and
// stands at it, so the step never started and is sent again (once) on Unhold.
TEST(AxesResume, AMoveWhoseTargetNeverReachedTheDriveIsNotStarted) {
  const auto bus = unique_bus("stage");
  const auto text = stage_cell(bus);
  PluginCell cell(text);
  auto& drive = cell.add_drive(bus, {.node = kStageNode});
  auto& seen = cell.listen(bus);
  run_into_the_move(cell, [] { return true; });
  EXPECT_TRUE(sdo_writes(seen, kStageNode, 0x607A).empty());
  const auto sum = restart(cell, text);
  EXPECT_EQ(drive.position(), 0);
  EXPECT_TRUE(sum.unresolved.empty());
  const auto failed = resumed(cell, "step.fail");
  ASSERT_EQ(failed.size(), 1u);
  EXPECT_EQ(failed[0].data["error"]["code"], "not_started");
  EXPECT_EQ(failed[0].data["routed"], "retry");
  ASSERT_TRUE(cell.sup->command(packml::Command::Unhold).ok);
  ASSERT_TRUE(cell.run_until_state(packml::State::Complete, 30s)) << cell.sup->state_reason();
  EXPECT_EQ(drive.position(), 150'000);
  EXPECT_EQ(sdo_writes(seen, kStageNode, 0x607A).size(), 1u);
}

// No drive answers (it is gone, and with it the bus's only other node): unknown, saying why.
TEST(AxesResume, ADriveThatDoesNotAnswerLeavesTheStepUnknownSayingWhy) {
  const auto bus = unique_bus("stage");
  const auto text = stage_cell(bus);
  PluginCell cell(text);
  auto& drive = cell.add_drive(bus, {.node = kStageNode});
  run_into_the_move(cell, [&] { return drive.position() >= 50'000; });
  drive.power_off();
  const auto sum = restart(cell, text);
  ASSERT_EQ(sum.unresolved.size(), 1u);
  const Json interrupted = cell.sup->state_json()["steps_interrupted"];
  ASSERT_EQ(interrupted.size(), 1u);
  const std::string says = interrupted[0].value("device_says", "");
  EXPECT_TRUE(contains(
      says,
      "the drives cannot be read: drive stage (node 4): node 4: SDO upload 0x6064:00 timed "
      "out after 500 ms (no response, 3 attempts)"))
      << says;
}

namespace {

const std::vector<double> kInitialQ = {0, 0.6, 0, 1.2, 0, 0.6, 0};

std::string robot_cell(const std::string& bus) {
  return R"({"cell": "robot-resume",
    "devices": {"robotA": {"type": "modular_robot", "assembly": "assemblies/serial7.json", "bus": ")" +
         bus + R"(", "node": 1, "initial_q": [0, 0.6, 0, 1.2, 0, 0.6, 0], "simulate": false}},
    "net": {"places": {"a": {"tokens": 1}, "b": {}},
            "transitions": {"go": {"in": {"a": 1}, "out": {"b": 1},
                                   "do": {"device": "robotA", "instruction": "move_joints",
                                          "args": {"q": [0.3, 0.6, 0, 1.2, 0, 0.6, 0]}}}},
            "final": [{"b": 1}]}})";
}

std::string le_hex(std::int32_t v) {
  char buf[16];
  const auto u = std::uint32_t(v);
  std::snprintf(buf, sizeof buf, "%02X%02X%02X%02X", u & 0xFF, (u >> 8) & 0xFF, (u >> 16) & 0xFF,
                u >> 24);
  return buf;
}

}  // namespace

// Killed mid-trajectory: every joint's drive holds its last set-point, then stops by itself
// without its master. After the resume (the operator retries the step) nothing is streamed
// towards a stale set-point: the first CSP set-point each drive receives is, byte for byte,
// the position it stands at, the motion is planned from the positions read from the drives
// (0x6064 by SDO) after Unhold, and it ends at the goal.
TEST(AxesResume, TheFirstSetPointAfterAResumeIsWhereTheDriveStands) {
  const auto bus = unique_bus("robot");
  const auto text = robot_cell(bus);
  PluginCell cell(text);
  ASSERT_TRUE(cell.diagnostics.empty()) << cell.diagnostics[0].message;
  std::vector<canopen::SimulatedDrive*> drives;
  for (int j = 0; j < 7; ++j)
    drives.push_back(&cell.add_drive(
        bus, {.node = canopen::NodeId(j + 1),
              .initial_position = std::int32_t(std::lround(kInitialQ[j] * 10000))}));
  auto& seen = cell.listen(bus);
  run_into_the_move(cell, [&] { return drives[0]->position() >= 1000; });
  const auto sum = restart(cell, text);
  ASSERT_EQ(sum.unresolved.size(), 1u);  // a robot's motion stopped midway: the operator decides
  const auto stood = drives[0]->position();
  EXPECT_GE(stood, 1000);
  EXPECT_LT(stood, 3000);
  const std::size_t from = seen.size();
  const Json interrupted = cell.sup->state_json()["steps_interrupted"];
  ASSERT_EQ(interrupted.size(), 1u);
  ASSERT_TRUE(cell.sup
                  ->resolve(interrupted[0]["id"].get<InstructionId>(),
                            Supervisor::Resolution::retry, "test")
                  .ok);
  cell.run_for(200ms);  // the bring-up streams where the drives stand
  const std::size_t unhold_at = seen.size();
  ASSERT_TRUE(cell.sup->command(packml::Command::Unhold).ok);
  ASSERT_TRUE(cell.run_until_state(packml::State::Complete, 60s)) << cell.sup->state_reason();
  EXPECT_NEAR(drives[0]->position(), 3000, 25);
  for (int j = 0; j < 7; ++j) {
    const unsigned rpdo = 0x201 + unsigned(j), sdo = 0x601 + unsigned(j);
    std::optional<std::string> first;
    std::size_t first_moving = seen.size();
    for (std::size_t i = from; i < seen.size(); ++i) {
      const auto& f = seen[i].frame;
      if (f.id != rpdo || f.len != 4) continue;
      const std::string data = can::to_string(f).substr(4);
      if (!first) first = data;
      if (data != *first && first_moving == seen.size()) first_moving = i;
    }
    ASSERT_TRUE(first) << "joint " << j + 1 << " got no set-point after the resume";
    const std::int32_t at =
        j == 0 ? stood : std::int32_t(std::lround(kInitialQ[std::size_t(j)] * 10000));
    EXPECT_EQ(*first, le_hex(at)) << "joint " << j + 1;
    // After Unhold and before the first set-point that moves: the position read by SDO.
    bool read = false;
    for (std::size_t i = unhold_at; i < std::min(first_moving, seen.size()); ++i)
      if (seen[i].frame.id == sdo && can::to_string(seen[i].frame).substr(4) == "4064600000000000")
        read = true;
    if (j == 0) {
      EXPECT_LT(first_moving, seen.size()) << "joint 1 never moved";
    }
    EXPECT_TRUE(read) << "joint " << j + 1;
  }
}
