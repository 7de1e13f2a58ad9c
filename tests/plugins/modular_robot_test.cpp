// The modular_robot plugin from its shared library, in the supervisor, in virtual time: its
// model generated from the serial7 assembly, motions planned (IK to the cell's frames, joint
// trajectories within the limits) and streamed as CSP set-points to simulated CiA 402 drives
// on a virtual bus. Positions are checked by FK of the drives' own positions against the
// frames; refusals send no new set-point; drive faults and e-stops stop every axis.
#include "plugin_cell.hpp"

#include <cellvisor/kinematics/assembly.hpp>
#include <cellvisor/kinematics/ik.hpp>
#include <cellvisor/kinematics/kinematics.hpp>
#include <cellvisor/kinematics/model.hpp>

#include <cmath>
#include <map>

using namespace plugintest;
using canopen::cia402::State;
namespace kin = cellvisor::kinematics;

namespace {

constexpr int kJoints = 7;
constexpr double kCountsPerRad = 10000;
const std::vector<double> kInitialQ = {0, 0.6, 0, 1.2, 0, 0.6, 0};

std::string robot_cell(const std::string& bus, bool simulate, const std::string& extra = "") {
  return R"({"cell": "robot-test",
    "frames": {
      "fixture.pick": {"xyz": [0.55, -0.35, 0.12], "rpy": [0, 3.14159265, 0]},
      "stage.nest_A": {"xyz": [0.20, 0.60, 0.15], "rpy": [0, 3.14159265, 0]},
      "far": {"xyz": [1.70, 0.60, 0.15], "rpy": [0, 3.14159265, 0]}
    },
    "devices": {"robotA": {"type": "modular_robot", "assembly": "assemblies/serial7.json", "bus": ")" +
         bus + R"(", "node": 1, "initial_q": [0, 0.6, 0, 1.2, 0, 0.6, 0],
         "shift": {"at": "fixture.pick", "direction": [0, -1, 0]}, "simulate": )" + (simulate ? "true" : "false") +
         extra + R"(}},
    "net": {"places": {"a": {"tokens": 1}, "b": {}},
            "transitions": {"go": {"in": {"a": 1}, "out": {"b": 1},
                                   "do": {"device": "robotA", "instruction": "move_to", "args": {"at": "fixture.pick"}}}},
            "final": [{"b": 1}]}})";
}

kin::RobotModel serial7() {
  return kin::generate_model(
      kin::AssemblyIncidenceMatrix::load_file(std::string(CELLVISOR_SOURCE_DIR) + "/cells/assemblies/serial7.json"));
}

// Joint positions as the drives themselves report them (the test's drives, or the device's status).
kin::JointVector q_of(const Json& status) {
  kin::JointVector q(kJoints);
  for (int i = 0; i < kJoints; ++i) q[i] = status["q"][std::size_t(i)].get<double>();
  return q;
}

// The CSP set-points per node, in the order they went out.
std::map<int, std::vector<std::int32_t>> setpoints(const std::vector<SeenFrame>& seen) {
  std::map<int, std::vector<std::int32_t>> out;
  for (const auto& s : seen)
    if (s.frame.id > 0x200 && s.frame.id <= 0x200 + kJoints && s.frame.len == 4)
      out[int(s.frame.id - 0x200)].push_back(std::int32_t(std::uint32_t(s.frame.data[0]) | std::uint32_t(s.frame.data[1]) << 8 |
                                                          std::uint32_t(s.frame.data[2]) << 16 |
                                                          std::uint32_t(s.frame.data[3]) << 24));
  return out;
}

struct RobotCell : PluginCell {
  std::vector<SeenFrame>* seen = nullptr;
  std::vector<canopen::SimulatedDrive*> test_drives;

  explicit RobotCell(bool simulate, const std::string& extra = "", bool real_time = false, int tpdos = 4)
      : PluginCell(robot_cell(unique_bus("robot"), simulate, extra),
                   std::string(CELLVISOR_SOURCE_DIR) + "/cells/test.json", real_time) {
    EXPECT_TRUE(diagnostics.empty()) << diagnostics[0].pointer << ": " << diagnostics[0].message;
    const auto bus = unique_bus("robot");
    if (!simulate)
      for (int i = 0; i < kJoints; ++i)
        test_drives.push_back(&add_drive(bus, {.node = canopen::NodeId(i + 1),
                                               .initial_position = std::int32_t(std::lround(kInitialQ[std::size_t(i)] * kCountsPerRad)),
                                               .tpdo_count = tpdos}));
    seen = &listen(bus);
    bring_up_manual();
    EXPECT_TRUE(run_until([&] { return status("robotA")["ready"] == true; }, 10s));
  }
};

}  // namespace

TEST(ModularRobot, MoveToReachesTheFrameWithinTheJointLimits) {
  RobotCell cell(true);
  const auto model = serial7();
  const auto st = cell.status("robotA");
  EXPECT_EQ(st["model"], "serial7");
  EXPECT_EQ(st["joints"].size(), 7u);
  for (int i = 0; i < kJoints; ++i) EXPECT_NEAR(q_of(st)[i], kInitialQ[std::size_t(i)], 1e-4);
  cell.seen->clear();

  auto out = cell.execute("robotA", "move_to", {{"at", "fixture.pick"}});
  ASSERT_TRUE(out.ok) << out.code << ": " << out.message;
  cell.run_for(200ms);
  // Forward kinematics of the positions the drives report, against the cell's frame.
  const auto q = q_of(cell.status("robotA"));
  const auto tool = kin::forward_kinematics(model, q);
  const auto frame = kin::Pose::from_xyz_rpy(kin::Vector3(0.55, -0.35, 0.12), kin::Vector3(0, 3.14159265, 0));
  EXPECT_LT(kin::position_error(tool, frame), 0.002) << tool.p.transpose();
  EXPECT_LT(kin::orientation_error(tool, frame), 0.005);
  EXPECT_EQ(model.first_violation(q), -1);

  // The stream: many set-points per joint, none faster than the joint's catalog limit allows
  // (revolute-90 1.5 rad/s, revolute-70 2.0, wrist-70 2.5 and 3.0) at 250 SYNCs per second.
  const double vmax[kJoints] = {1.5, 1.5, 2.0, 2.0, 2.0, 2.5, 3.0};
  auto sp = setpoints(*cell.seen);
  ASSERT_EQ(sp.size(), std::size_t(kJoints));
  std::size_t moving = 0;
  for (auto& [node, values] : sp) {
    ASSERT_GT(values.size(), 50u) << "node " << node;
    for (std::size_t k = 1; k < values.size(); ++k)
      ASSERT_LE(std::abs(values[k] - values[k - 1]), vmax[node - 1] * kCountsPerRad * 0.004 + 2)
          << "node " << node << " sample " << k;
    if (values.front() != values.back()) ++moving;
  }
  EXPECT_GE(moving, 3u);
  EXPECT_GT(out.result["duration_s"].get<double>(), 0.1);
}

TEST(ModularRobot, PickAndPlaceApproachFromAboveAndWorkTheGripper) {
  RobotCell cell(true, R"(, "approach_mm": 80, "gripper_s": 0.4)");
  const auto model = serial7();
  auto out = cell.execute("robotA", "pick", {{"at", "stage.nest_A"}});
  ASSERT_TRUE(out.ok) << out.code << ": " << out.message;
  EXPECT_EQ(out.result["gripper"], "closed");
  cell.run_for(200ms);
  // It ends retreated: 80 mm above the frame, same orientation.
  auto tool = kin::forward_kinematics(model, q_of(cell.status("robotA")));
  auto above = kin::Pose::from_xyz_rpy(kin::Vector3(0.20, 0.60, 0.23), kin::Vector3(0, 3.14159265, 0));
  EXPECT_LT(kin::position_error(tool, above), 0.002) << tool.p.transpose();
  EXPECT_EQ(cell.status("robotA")["gripper"], "closed");

  out = cell.execute("robotA", "place", {{"at", "fixture.pick"}});
  ASSERT_TRUE(out.ok) << out.code << ": " << out.message;
  EXPECT_EQ(out.result["gripper"], "open");
  cell.run_for(200ms);
  tool = kin::forward_kinematics(model, q_of(cell.status("robotA")));
  above = kin::Pose::from_xyz_rpy(kin::Vector3(0.55, -0.35, 0.20), kin::Vector3(0, 3.14159265, 0));
  EXPECT_LT(kin::position_error(tool, above), 0.002) << tool.p.transpose();

  // shift: takes the part one pitch along the row, drags it onto the frame, lets go, retreats.
  out = cell.execute("robotA", "shift", {{"pitch_mm", 180}});
  ASSERT_TRUE(out.ok) << out.code << ": " << out.message;
  EXPECT_EQ(out.result["gripper"], "open");
  EXPECT_EQ(out.result["at"], "fixture.pick");
  cell.run_for(200ms);
  tool = kin::forward_kinematics(model, q_of(cell.status("robotA")));
  EXPECT_LT(kin::position_error(tool, above), 0.002) << tool.p.transpose();
}

TEST(ModularRobot, MoveJointsArrivesAtTheJointPositions) {
  RobotCell cell(false);
  const std::vector<double> goal = {0.3, 0.4, -0.2, 1.0, 0.1, 0.9, -0.5};
  auto out = cell.execute("robotA", "move_joints", {{"q", goal}});
  ASSERT_TRUE(out.ok) << out.code << ": " << out.message;
  cell.run_for(200ms);
  for (int i = 0; i < kJoints; ++i)  // the test's own drives, in increments
    EXPECT_NEAR(cell.test_drives[std::size_t(i)]->position() / kCountsPerRad, goal[std::size_t(i)], 0.002) << i;
}

TEST(ModularRobot, TargetsOutOfReachOrOverALimitAreRefusedWithNoMotion) {
  RobotCell cell(true);
  cell.run_for(200ms);
  cell.seen->clear();
  struct Case {
    const char* instruction;
    Json args;
    const char* code;
    const char* words;
  };
  const Case cases[] = {
      {"move_to", {{"at", "far"}}, "out_of_reach", "frame \"far\" at [1.7, 0.6, 0.15] m is out of reach of robotA (best "},
      {"pick", {{"at", "far"}}, "out_of_reach", "the approach above \"far\" at [1.7, 0.6, 0.25] m is out of reach"},
      {"move_joints", {{"q", {0, 3.0, 0, 0, 0, 0, 0}}}, "joint_limit",
       "joint j2 target 3 is outside its limits [-2.96706, 2.96706]; nothing moved"},
      {"move_to", {{"at", "nowhere"}}, "unknown_frame", "the cell has no frame \"nowhere\""},
  };
  for (const auto& c : cases) {
    auto out = cell.execute("robotA", c.instruction, c.args);
    EXPECT_FALSE(out.ok) << c.instruction;
    EXPECT_EQ(out.code, c.code) << out.message;
    EXPECT_TRUE(contains(out.message, c.words)) << out.message;
    if (out.code != "unknown_frame") {
      EXPECT_TRUE(contains(out.message, "; nothing moved")) << out.message;
    }
  }
  cell.run_for(500ms);
  // The drives kept receiving their set-points, each the same value all along.
  auto sp = setpoints(*cell.seen);
  ASSERT_EQ(sp.size(), std::size_t(kJoints));
  for (auto& [node, values] : sp) {
    ASSERT_FALSE(values.empty());
    for (auto v : values) EXPECT_EQ(v, values.front()) << "node " << node;
    EXPECT_EQ(values.front(), std::lround(kInitialQ[std::size_t(node - 1)] * kCountsPerRad)) << "node " << node;
  }
  // No SDO request went to any drive either, but the reading of where each joint stands
  // (0x6064) before the first instruction after the bring-up is planned, once per joint.
  std::map<int, int> position_reads;
  for (const auto& s : *cell.seen) {
    if (!(s.frame.id > 0x600 && s.frame.id <= 0x600 + kJoints)) continue;
    EXPECT_EQ(can::to_string(s.frame).substr(3), "#4064600000000000");
    ++position_reads[int(s.frame.id - 0x600)];
  }
  for (int node = 1; node <= kJoints; ++node) EXPECT_EQ(position_reads[node], 1) << "node " << node;
}

TEST(ModularRobot, ADriveFaultStopsEveryAxisAndBecomesADeviceFault) {
  RobotCell cell(false);
  auto out = cell.start("robotA", "move_joints", {{"q", {1.2, 0.2, 0.5, 0.6, 0.4, 0.2, 1.0}}});
  cell.run_for(300ms);
  ASSERT_FALSE(out->has_value());
  ASSERT_NE(cell.test_drives[0]->velocity(), 0);
  cell.test_drives[2]->inject_overcurrent();
  ASSERT_TRUE(cell.run_until([&] { return out->has_value(); }, 1s));
  EXPECT_EQ((*out)->code, "device_fault");
  auto faults = cell.of_kind("device.fault");
  ASSERT_EQ(faults.size(), 1u);
  EXPECT_EQ(faults[0].data["message"], "drive robotA.j3 (node 3): EMCY 0x2310 over-current");
  // Every other axis is quick-stopped (its ramp ends in switch on disabled) and stays there.
  ASSERT_TRUE(cell.run_until([&] {
    for (auto* d : cell.test_drives)
      if (d->velocity() != 0 || (d->state() != State::switch_on_disabled && d->state() != State::fault)) return false;
    return true;
  }, 2s));
  std::vector<std::int32_t> at;
  for (auto* d : cell.test_drives) at.push_back(d->position());
  cell.run_for(1s);
  for (std::size_t i = 0; i < at.size(); ++i) EXPECT_EQ(cell.test_drives[i]->position(), at[i]) << i;
  EXPECT_EQ(cell.test_drives[0]->state(), State::switch_on_disabled);
  EXPECT_EQ(cell.test_drives[2]->state(), State::fault);
}

TEST(ModularRobot, EmergencyStopStopsTheMotion) {
  RobotCell cell(false);
  auto out = cell.start("robotA", "move_joints", {{"q", {1.2, 0.2, 0.5, 0.6, 0.4, 0.2, 1.0}}});
  cell.run_for(300ms);
  ASSERT_NE(cell.test_drives[0]->velocity(), 0);
  ASSERT_TRUE(cell.sup->estop("test").ok);
  ASSERT_TRUE(cell.run_until([&] { return out->has_value(); }, 1s));
  EXPECT_EQ((*out)->code, "emergency_stop");
  ASSERT_TRUE(cell.run_until([&] {
    for (auto* d : cell.test_drives)
      if (d->velocity() != 0 || d->state() != State::switch_on_disabled) return false;
    return true;
  }, 2s));
  const auto stopped = cell.test_drives[0]->position();
  EXPECT_LT(stopped, std::lround(1.2 * kCountsPerRad) - 1000);
  cell.run_for(1s);
  EXPECT_EQ(cell.test_drives[0]->position(), stopped);
  // Cleared, the robot enables again and moves from where it stopped, without a jump.
  ASSERT_TRUE(cell.run_until_state(packml::State::Aborted));
  ASSERT_TRUE(cell.sup->command(packml::Command::Clear).ok);
  ASSERT_TRUE(cell.run_until_state(packml::State::Stopped));
  cell.seen->clear();
  auto again = cell.execute("robotA", "move_joints", {{"q", {1.2, 0.2, 0.5, 0.6, 0.4, 0.2, 1.0}}});
  ASSERT_TRUE(again.ok) << again.code << ": " << again.message;
  auto sp = setpoints(*cell.seen);
  ASSERT_FALSE(sp[1].empty());
  EXPECT_NEAR(sp[1].front(), stopped, 50);
  EXPECT_NEAR(cell.test_drives[0]->position(), 1.2 * kCountsPerRad, 25);
}

TEST(ModularRobot, ConfigurationErrorsAreLocated) {
  auto first = [](const std::string& extra) {
    PluginCell cell(robot_cell("virtual:cfg", true, extra));
    return cell.diagnostics.empty() ? std::string("none") : cell.diagnostics[0].pointer + ": " + cell.diagnostics[0].message;
  };
  EXPECT_EQ(first(R"(, "sync_hz": 1000)"),
            "/devices/robotA/sync_hz: sync_hz 1000 puts an estimated 174% load on the 1000 kbit/s bus for 7 axes "
            "(limit 75%); at most 403 Hz fits");
  EXPECT_TRUE(contains(first(R"(, "catalog": "modules/none.json")"), "/devices/robotA/catalog: ")) << first(R"(, "catalog": "modules/none.json")");
  EXPECT_EQ(first(R"(, "shift": {"at": "nowhere"})"), "/devices/robotA/shift/at: the cell has no frame \"nowhere\"");
  EXPECT_EQ(first(R"(, "initial_q": [0, 0])"), "/devices/robotA/initial_q: expected 7 joint positions");
  EXPECT_TRUE(contains(first(R"(, "speed": 2)"),
                       "/devices/robotA/speed: unknown setting \"speed\"; allowed here: "))
      << first(R"(, "speed": 2)");
}

TEST(ModularRobot, MovesInRealTimeToo) {
  // The same device on the steady clock; generous heartbeat times, as the test machine may be busy.
  // The virtual bus's per-frame timing is for virtual time; in real time frames go at once.
  RobotCell cell(true,
                 R"(, "virtual_bus_timing": false, "heartbeat_timeout_ms": 2000, "master_heartbeat_timeout_ms": 2000)",
                 true);
  const std::vector<double> goal = {0.2, 0.7, 0.1, 1.1, -0.1, 0.7, 0.2};
  auto out = cell.execute("robotA", "move_joints", {{"q", goal}}, 30s);
  ASSERT_TRUE(out.ok) << out.code << ": " << out.message;
  for (int i = 0; i < kJoints; ++i) EXPECT_NEAR(out.result["q"][std::size_t(i)].get<double>(), goal[std::size_t(i)], 0.002);
}

TEST(ModularRobot, RunsOnDrivesWithTwoTpdosAndReportsTheirOwnPositions) {
  RobotCell cell(false, "", false, 2);
  const auto st = cell.status("robotA");
  ASSERT_EQ(st["drives"].size(), std::size_t(kJoints));
  for (const auto& d : st["drives"])
    EXPECT_NE(d["feedback"].get<std::string>().find("(the drive has 2 TPDOs)"), std::string::npos) << d["feedback"];
  const std::vector<double> goal = {0.2, 0.7, 0.1, 1.1, -0.1, 0.7, 0.2};
  auto out = cell.execute("robotA", "move_joints", {{"q", goal}});
  ASSERT_TRUE(out.ok) << out.code << ": " << out.message;
  for (int i = 0; i < kJoints; ++i) {
    // Read from the drives at completion: exactly where each stands.
    EXPECT_DOUBLE_EQ(out.result["q"][std::size_t(i)].get<double>(), cell.test_drives[std::size_t(i)]->position() / kCountsPerRad)
        << "joint " << i;
    EXPECT_NEAR(out.result["q"][std::size_t(i)].get<double>(), goal[std::size_t(i)], 0.002);
  }
  EXPECT_TRUE(cell.of_kind("device.fault").empty());
}

// move_pose and move_linear work for the serial arm too: the line's set-points, through the
// arm's FK, stay on the straight line between the two frames.
TEST(ModularRobot, MoveLinearOfTheSerialArmKeepsTheToolOnTheLine) {
  RobotCell cell(true, R"(, "linear_speed_mm_s": 100)");
  const auto model = serial7();
  auto out = cell.execute("robotA", "move_pose", {{"at", "fixture.pick"}});
  ASSERT_TRUE(out.ok) << out.code << ": " << out.message;
  const kin::Vector3 from(0.55, -0.35, 0.12), to(0.55, -0.20, 0.20);
  cell.seen->clear();
  out = cell.execute("robotA", "move_linear",
                     {{"pose", {{"xyz", {to.x(), to.y(), to.z()}}, {"rpy", {0, 3.14159265, 0}}}}});
  ASSERT_TRUE(out.ok) << out.code << ": " << out.message;
  auto sp = setpoints(*cell.seen);
  ASSERT_EQ(sp.size(), std::size_t(kJoints));
  std::size_t n = SIZE_MAX;
  for (auto& [node, v] : sp) n = std::min(n, v.size());
  ASSERT_GT(n, 100u);  // 170 mm at 100 mm/s, 250 SYNCs per second
  const kin::Vector3 dir = (to - from).normalized();
  double worst = 0;
  for (std::size_t k = 0; k < n; ++k) {
    kin::JointVector q(kJoints);
    for (int i = 0; i < kJoints; ++i) q[i] = sp[i + 1][k] / kCountsPerRad;
    const kin::Vector3 d = kin::forward_kinematics(model, q).p - from;
    worst = std::max(worst, (d - d.dot(dir) * dir).norm());
  }
  EXPECT_LT(worst, 2e-4) << "farthest set-point from the line: " << worst << " m";
  const auto tool = kin::forward_kinematics(model, q_of(cell.status("robotA")));
  EXPECT_LT((tool.p - to).norm(), 2e-3) << tool.p.transpose();
}
