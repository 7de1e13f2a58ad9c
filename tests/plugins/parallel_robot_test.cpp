// The modular_robot plugin on a closed-chain assembly (Robot B, the 3-RRRS of
// assemblies/rrrs6.json), in the supervisor, in virtual time: one simulated CiA 402 drive per
// actuated joint on a virtual bus. The set-points the drives receive are checked by forward
// kinematics written against the SDK's model (the loops close, the tool is where the
// instruction says); refused paths send no new set-point.
#include <cellvisor/kinematics/ik.hpp>
#include <cellvisor/kinematics/parallel.hpp>
#include <chrono>
#include <cmath>
#include <fstream>
#include <map>

#include "plugin_cell.hpp"

using namespace plugintest;
namespace kin = cellvisor::kinematics;

namespace {

constexpr int kDrives = 6;
constexpr double kCountsPerRad = 10000;
constexpr double kPi = 3.14159265358979;

// Robot B mounted upside down 1.33 m up: its home tool pose (1.0 m along its z) is 0.33 m above
// the floor, pointing down; the frame "top" is the top of a workpiece under it.
std::string robot_cell(const std::string& bus, const std::string& extra = "") {
  return R"({"cell": "parallel-test",
    "frames": {
      "top": {"xyz": [0, 0, 0.27], "rpy": [3.14159265358979, 0, 0]},
      "beside": {"xyz": [0.05, -0.04, 0.30], "rpy": [3.14159265358979, 0, 0]},
      "far": {"xyz": [0.9, 0, 0.30], "rpy": [3.14159265358979, 0, 0]}
    },
    "devices": {"robotB": {"type": "modular_robot", "assembly": "assemblies/rrrs6.json", "bus": ")" +
         bus + R"(", "node": 1, "base": {"xyz": [0, 0, 1.33], "rpy": [3.14159265358979, 0, 0]},
         "sync_hz": 100, "approach_mm": 30, "simulate": true)" +
         extra + R"(}},
    "net": {"places": {"a": {"tokens": 1}, "b": {}},
            "transitions": {"go": {"in": {"a": 1}, "out": {"b": 1},
                                   "do": {"device": "robotB", "instruction": "move_pose", "args": {"at": "beside"}}}},
            "final": [{"b": 1}]}})";
}

const kin::ParallelModel& rrrs6() {
  static const kin::ParallelModel m = kin::ParallelModel::load_file(
      std::string(CELLVISOR_SOURCE_DIR) + "/cells/assemblies/rrrs6.json");
  return m;
}
const kin::Pose kBase = kin::Pose::from_xyz_rpy(kin::Vector3(0, 0, 1.33), kin::Vector3(kPi, 0, 0));

// The CSP set-points per node, in the order they went out (one per SYNC while streaming).
std::map<int, std::vector<std::int32_t>> setpoints(const std::vector<SeenFrame>& seen) {
  std::map<int, std::vector<std::int32_t>> out;
  for (const auto& s : seen)
    if (s.frame.id > 0x200 && s.frame.id <= 0x200 + kDrives && s.frame.len == 4)
      out[int(s.frame.id - 0x200)].push_back(std::int32_t(
          std::uint32_t(s.frame.data[0]) | std::uint32_t(s.frame.data[1]) << 8 |
          std::uint32_t(s.frame.data[2]) << 16 | std::uint32_t(s.frame.data[3]) << 24));
  return out;
}

// The tool poses (cell coordinates) the set-points command, by forward kinematics from the home
// assembly, each seeded by the one before; fails the test when a loop does not close.
std::vector<kin::Pose> commanded_tool(const std::vector<SeenFrame>& seen) {
  auto sp = setpoints(seen);
  EXPECT_EQ(sp.size(), std::size_t(kDrives));
  std::size_t n = SIZE_MAX;
  for (auto& [node, v] : sp) n = std::min(n, v.size());
  if (sp.size() != std::size_t(kDrives)) n = 0;
  kin::ParallelIk ik(rrrs6());
  kin::JointVector all = ik.solve_centred(rrrs6().home()).q;
  std::vector<kin::Pose> out;
  for (std::size_t k = 0; k < n; ++k) {
    kin::JointVector a(kDrives);
    for (int i = 0; i < kDrives; ++i) a[i] = sp[i + 1][k] / kCountsPerRad;
    const auto fk = kin::forward_kinematics(rrrs6(), a, all);
    EXPECT_TRUE(fk.converged) << "set-point " << k << ": " << fk.reason;
    if (!fk.converged) return out;
    EXPECT_LT(rrrs6().closure_error(fk.q), 1e-6) << k;
    all = fk.q;
    out.push_back(kBase * fk.tool);
  }
  return out;
}

kin::Pose pose_of(const Json& j) {
  return kin::Pose::from_xyz_rpy(kin::Vector3(j["xyz"][0], j["xyz"][1], j["xyz"][2]),
                                 kin::Vector3(j["rpy"][0], j["rpy"][1], j["rpy"][2]));
}

struct RobotCell : PluginCell {
  std::vector<SeenFrame>* seen = nullptr;
  explicit RobotCell(const std::string& extra = "", bool real_time = false)
      : PluginCell(robot_cell(unique_bus("robotB"), extra),
                   std::string(CELLVISOR_SOURCE_DIR) + "/cells/test.json", real_time) {
    EXPECT_TRUE(diagnostics.empty()) << diagnostics[0].pointer << ": " << diagnostics[0].message;
    seen = &listen(unique_bus("robotB"));
    bring_up_manual();
    EXPECT_TRUE(run_until([&] { return status("robotB")["ready"] == true; }, 10s));
  }
};

// Every set-point sent since `seen` was cleared is the same per node (nothing moved).
void expect_no_motion(const std::vector<SeenFrame>& seen) {
  auto sp = setpoints(seen);
  ASSERT_EQ(sp.size(), std::size_t(kDrives));
  for (auto& [node, values] : sp)
    for (auto v : values) ASSERT_EQ(v, values.front()) << "node " << node;
}

}  // namespace

TEST(ParallelRobot, StatusReportsThePlatformAndEveryJointPassiveOnesIncluded) {
  RobotCell cell;
  const auto st = cell.status("robotB");
  EXPECT_EQ(st["joints"].size(), std::size_t(kDrives));
  EXPECT_EQ(st["joints"][0], "leg1/j1a");
  ASSERT_EQ(st["drives"].size(), std::size_t(kDrives));
  ASSERT_EQ(st["all_joints"].size(), std::size_t(rrrs6().joint_count()));
  int actuated = 0;
  for (const auto& j : st["all_joints"]) actuated += j["actuated"].get<bool>();
  EXPECT_EQ(actuated, kDrives);
  // At home: the tool 1.0 m along the robot's z, so 0.33 m above the floor, pointing down.
  const kin::Pose tool = pose_of(st["tool"]);
  EXPECT_LT((tool.p - kin::Vector3(0, 0, 0.33)).norm(), 1e-3) << tool.p.transpose();
  const kin::Pose platform = pose_of(st["platform"]);
  EXPECT_LT((platform.p - kin::Vector3(0, 0, 0.33 + rrrs6().tool().p.z())).norm(), 1e-3)
      << platform.p.transpose();
  EXPECT_GT(st["singularity_measure"].get<double>(), 1.0);
  // The passive joints are the ones forward kinematics finds for the drives' positions.
  kin::JointVector all(rrrs6().joint_count());
  for (int i = 0; i < rrrs6().joint_count(); ++i)
    all[i] = st["all_joints"][std::size_t(i)]["q"].get<double>();
  EXPECT_LT(rrrs6().closure_error(all), 1e-6);
}

TEST(ParallelRobot, MovePoseTakesTheToolToTheFrame) {
  RobotCell cell;
  cell.seen->clear();
  auto out = cell.execute("robotB", "move_pose", {{"at", "beside"}});
  ASSERT_TRUE(out.ok) << out.code << ": " << out.message;
  const auto target =
      kin::Pose::from_xyz_rpy(kin::Vector3(0.05, -0.04, 0.30), kin::Vector3(kPi, 0, 0));
  // The drives' own positions at completion, through the test's FK.
  const auto tool = commanded_tool(*cell.seen);
  ASSERT_GT(tool.size(), 20u);
  EXPECT_LT(kin::position_error(tool.back(), target), 1e-3) << tool.back().p.transpose();
  EXPECT_LT(kin::orientation_error(tool.back(), target), 2e-3);
  EXPECT_LT(kin::position_error(pose_of(out.result["tool"]), target), 2e-3) << out.result.dump();
  // A pose given directly, with a tilt.
  out = cell.execute("robotB", "move_pose",
                     {{"pose", {{"xyz", {-0.03, 0.02, 0.31}}, {"rpy", {kPi, 0.1, 0}}}}});
  ASSERT_TRUE(out.ok) << out.code << ": " << out.message;
  const auto tilted =
      kin::Pose::from_xyz_rpy(kin::Vector3(-0.03, 0.02, 0.31), kin::Vector3(kPi, 0.1, 0));
  EXPECT_LT(kin::position_error(pose_of(out.result["tool"]), tilted), 2e-3) << out.result.dump();
  EXPECT_LT(kin::orientation_error(pose_of(out.result["tool"]), tilted), 3e-3);
}

TEST(ParallelRobot, MoveLinearKeepsTheToolOnTheStraightLine) {
  RobotCell cell(R"(, "linear_speed_mm_s": 50)");
  const kin::Vector3 from(0, 0, 0.33), to(0.06, 0.04, 0.30);
  cell.seen->clear();
  auto out = cell.execute("robotB", "move_linear",
                          {{"pose", {{"xyz", {to.x(), to.y(), to.z()}}, {"rpy", {kPi, 0, 0}}}}});
  ASSERT_TRUE(out.ok) << out.code << ": " << out.message;
  const auto tool = commanded_tool(*cell.seen);
  // 78 mm at 50 mm/s: about 1.6 s plus the ramps, at 100 SYNCs per second.
  ASSERT_GT(tool.size(), 150u);
  const kin::Vector3 dir = (to - from).normalized();
  double worst = 0;
  for (const auto& p : tool) {
    const kin::Vector3 d = p.p - from;
    worst = std::max(worst, (d - d.dot(dir) * dir).norm());
    EXPECT_LT(kin::orientation_error(p, tool.front()), 1e-3);  // set-points are whole increments
  }
  EXPECT_LT(worst, 1e-4) << "farthest set-point from the line: " << worst << " m";
  EXPECT_LT((tool.back().p - to).norm(), 1e-4) << tool.back().p.transpose();
  EXPECT_LT((tool.front().p - from).norm(), 1e-3) << tool.front().p.transpose();
}

// The efforts checked along a path include the robot's own inertia: the same line with a hard
// acceleration needs many times the efforts of a gentle one (gravity alone would need the same),
// the result reports the peak per actuator, and a harder one is refused before anything moves.
TEST(ParallelRobot, PathEffortsIncludeTheRobotsInertia) {
  const Json to = {{"pose", {{"xyz", {0.06, 0.04, 0.30}}, {"rpy", {kPi, 0, 0}}}}};
  auto peaks = [&](const char* extra) {
    RobotCell cell(extra);
    auto out = cell.execute("robotB", "move_linear", to);
    EXPECT_TRUE(out.ok) << extra << ": " << out.code << ": " << out.message;
    std::map<std::string, double> p;
    for (auto& [joint, v] : out.result["peak_effort"].items()) p[joint] = v.get<double>();
    return p;
  };
  const auto gentle = peaks(R"(, "linear_speed_mm_s": 300)");
  const auto hard = peaks(R"(, "linear_speed_mm_s": 300, "linear_acceleration_mm_s2": 100000)");
  ASSERT_EQ(gentle.size(), std::size_t(kDrives));
  ASSERT_EQ(hard.size(), std::size_t(kDrives));
  double gentle_max = 0, ratio = 0;
  for (const auto& [joint, e] : gentle) {
    EXPECT_GT(e, 0) << joint;
    gentle_max = std::max(gentle_max, e);
    ratio = std::max(ratio, hard.at(joint) / e);
  }
  EXPECT_LT(gentle_max, 40);  // gravity and a slow ramp, well within the 80 N m rating
  EXPECT_GT(ratio, 5);        // the hard ramp's inertia dominates some joint

  RobotCell cell(R"(, "linear_speed_mm_s": 450, "linear_acceleration_mm_s2": 100000)");
  cell.seen->clear();
  auto out = cell.execute("robotB", "move_linear", to);
  EXPECT_FALSE(out.ok);
  EXPECT_EQ(out.code, "path_refused") << out.message;
  EXPECT_TRUE(contains(out.message, "against gravity, its acceleration and the tool force, more "
                                    "than its rated 80 N m; nothing moved"))
      << out.message;
  cell.run_for(300ms);
  expect_no_motion(*cell.seen);
}

TEST(ParallelRobot, MillPathRunsTheDomeAndTheCsvPath) {
  RobotCell cell;
  cell.seen->clear();
  const double radius = 0.075, height = 0.02;
  auto out = cell.execute(
      "robotB", "mill_path",
      {{"at", "top"},
       {"dome", {{"radius_mm", 75}, {"height_mm", 20}, {"stepover_mm", 15}, {"pass", "finish"}}},
       {"feed_mm_s", 100},
       {"program", "dome-150"}},
      300s);
  ASSERT_TRUE(out.ok) << out.code << ": " << out.message;
  EXPECT_EQ(out.result["pass"], "finish");
  EXPECT_EQ(out.result["program"], "dome-150");
  const auto tool = commanded_tool(*cell.seen);
  ASSERT_GT(tool.size(), out.result["samples"].get<std::size_t>());
  // Every commanded tool position in the dome's cylinder (x, y within its radius) lies on the
  // cap's surface or above it (the approach, the retreat); the path's own samples on it.
  const double rs = (radius * radius + height * height) / (2 * height);
  const kin::Vector3 centre(0, 0, 0.27 + height - rs);  // the cap's sphere, in the cell
  std::size_t on_surface = 0;
  for (const auto& p : tool) {
    const double gap = (p.p - centre).norm() - rs;
    EXPECT_GT(gap, -2e-4) << "into the material at " << p.p.transpose();
    if (std::abs(gap) < 2e-4) ++on_surface;
    EXPECT_LT(kin::orientation_error(p, tool.front()),
              1e-3);  // set-points are whole increments  // the spindle stays vertical
  }
  EXPECT_GE(on_surface, out.result["samples"].get<std::size_t>() * 9 / 10);
  // It ends retreated 30 mm above the apex.
  EXPECT_LT((tool.back().p - kin::Vector3(0, 0, 0.27 + height + 0.03)).norm(), 1e-3)
      << tool.back().p.transpose();

  // A CSV of poses in the frame "top": a square 20 mm above the top face.
  const std::string csv = ::testing::TempDir() + "/parallel_robot_square.csv";
  {
    std::ofstream f(csv);
    f << "x,y,z\n# a "
         "square\n0.02,0.02,-0.02\n-0.02,0.02,-0.02\n-0.02,-0.02,-0.02\n0.02,-0.02,-0.02\n0.02,0."
         "02,-0.02\n";
  }
  cell.seen->clear();
  out = cell.execute("robotB", "mill_path", {{"at", "top"}, {"path", csv}, {"feed_mm_s", 40}});
  ASSERT_TRUE(out.ok) << out.code << ": " << out.message;
  EXPECT_NEAR(out.result["length_mm"].get<double>(), 160, 1e-6);
  // Ramped from rest and back at the default 500 mm/s2: 160 mm / 40 mm/s + 40 / 500 s = 4.08 s
  // of 100 Hz samples (4 s at a constant feed).
  EXPECT_NEAR(out.result["samples"].get<double>(), 409, 1.5);
  const auto square = commanded_tool(*cell.seen);
  std::size_t corners = 0;
  for (const auto& p : square)
    if (std::abs(std::abs(p.p.x()) - 0.02) < 1e-4 && std::abs(std::abs(p.p.y()) - 0.02) < 1e-4 &&
        std::abs(p.p.z() - 0.29) < 1e-4)
      ++corners;
  EXPECT_GE(corners, 4u);
}

TEST(ParallelRobot, PathsOutOfTheWorkspaceOrThroughASingularityAreRefusedBeforeAnyFrame) {
  RobotCell cell(R"(, "max_condition": 12)");
  cell.run_for(200ms);
  cell.seen->clear();
  // Out of the workspace: a tilt the spherical joints cannot follow; the sample and the leg named.
  auto out = cell.execute("robotB", "move_linear",
                          {{"pose", {{"xyz", {0, 0, 0.33}}, {"rpy", {kPi, 1.2, 0}}}}});
  EXPECT_FALSE(out.ok);
  EXPECT_EQ(out.code, "path_refused") << out.message;
  EXPECT_TRUE(contains(out.message, "move_linear: sample ")) << out.message;
  EXPECT_TRUE(contains(out.message, "cannot reach the pose")) << out.message;
  EXPECT_TRUE(contains(out.message, "; nothing moved")) << out.message;
  // Sideways towards a stretched leg: the singularity bound trips before the legs give out.
  out = cell.execute("robotB", "move_linear", {{"at", "far"}});
  EXPECT_FALSE(out.ok);
  EXPECT_EQ(out.code, "path_refused") << out.message;
  EXPECT_TRUE(contains(out.message, "too close to a singularity")) << out.message;
  EXPECT_TRUE(contains(out.message, "exceeds the bound 12")) << out.message;
  // A dome too wide for the robot.
  out = cell.execute("robotB", "mill_path",
                     {{"at", "top"}, {"dome", {{"radius_mm", 400}, {"height_mm", 20}}}});
  EXPECT_FALSE(out.ok);
  EXPECT_EQ(out.code, "path_refused") << out.message;
  EXPECT_TRUE(contains(out.message, "sample ")) << out.message;
  // A CSV row that is not a pose: the file and line named.
  const std::string csv = ::testing::TempDir() + "/parallel_robot_bad.csv";
  {
    std::ofstream f(csv);
    f << "x,y,z\n0.01,0.01,-0.02\n0.01,oops,-0.02\n";
  }
  out = cell.execute("robotB", "mill_path", {{"at", "top"}, {"path", csv}});
  EXPECT_FALSE(out.ok);
  EXPECT_EQ(out.code, "invalid_args") << out.message;
  EXPECT_TRUE(contains(out.message,
                       "parallel_robot_bad.csv:3: expected x, y, z[, roll, pitch, yaw] (m, rad)"))
      << out.message;
  // A feed so slow that the plan would not fit in memory: refused before it is made.
  out = cell.execute("robotB", "mill_path",
                     {{"at", "top"}, {"dome", {{"pass", "finish"}}}, {"feed_mm_s", 1e-3}});
  EXPECT_FALSE(out.ok);
  EXPECT_EQ(out.code, "invalid_args") << out.message;
  EXPECT_TRUE(contains(out.message, "would take more than 900000 samples at 100 Hz"))
      << out.message;
  // Pick is a serial arm's instruction.
  out = cell.execute("robotB", "pick", {{"at", "top"}});
  EXPECT_FALSE(out.ok);
  EXPECT_TRUE(contains(out.message, "has no pick")) << out.message;
  cell.run_for(300ms);
  expect_no_motion(*cell.seen);
  // Nothing written either: the only SDO requests are uploads of where the drives stand
  // (0x6064), which the first motion after a bring-up reads before it plans.
  for (const auto& s : *cell.seen) {
    if (!(s.frame.id > 0x600 && s.frame.id <= 0x600 + kDrives)) continue;
    EXPECT_EQ(s.frame.data[0], 0x40) << "an SDO request other than an upload";
    EXPECT_EQ(s.frame.data[1], 0x64);
    EXPECT_EQ(s.frame.data[2], 0x60);
  }
}

// In real time a tool path is planned off the device's executor: an emergency stop that comes
// while a long path is being planned is answered at once, long before the plan could have been
// finished, and nothing moves. The plan's own time is measured first, on the same path.
TEST(ParallelRobot, InRealTimeAnEmergencyStopDoesNotWaitForThePlanBeingMade) {
#if defined(__SANITIZE_ADDRESS__)
  // Instrumented, the simulated drives miss their real-time SDO deadlines beside the plan
  // (activation was seen to fail on SDO timeouts, even at 5 s); the plain build runs it.
  GTEST_SKIP() << "real-time drives beside an instrumented plan: run in the plain build";
#endif
  using WallClock = std::chrono::steady_clock;
  const Json slow_dome = {{"at", "top"}, {"dome", {{"pass", "finish"}}}, {"feed_mm_s", 5}};
  auto moving = [](const std::vector<SeenFrame>& seen) {
    for (auto& [node, values] : setpoints(seen))
      for (auto v : values)
        if (v != values.front()) return true;
    return false;
  };
  double plan_s = 0;
  {
    RobotCell cell("", true);
    cell.seen->clear();
    const auto t0 = WallClock::now();
    auto out = cell.start("robotB", "mill_path", slow_dome);
    ASSERT_TRUE(cell.run_until([&] { return moving(*cell.seen) || out->has_value(); }, 120s));
    ASSERT_FALSE(out->has_value()) << (*out)->code << ": " << (*out)->message;
    plan_s = std::chrono::duration<double>(WallClock::now() - t0).count();
    cell.sup->estop("end of the measurement");
    ASSERT_TRUE(cell.run_until([&] { return out->has_value(); }, 10s));
  }
  std::printf("planning the slow dome took %.2f s\n", plan_s);
  ASSERT_GT(plan_s, 0.3) << "the path is too short to tell planning from the stop";

  RobotCell cell("", true);
  cell.seen->clear();
  auto out = cell.start("robotB", "mill_path", slow_dome);
  cell.run_for(std::chrono::milliseconds(100));
  ASSERT_FALSE(out->has_value());
  const auto t1 = WallClock::now();
  cell.sup->estop("stop while planning");
  ASSERT_TRUE(cell.run_until([&] { return out->has_value(); }, 120s));
  const double answered_s = std::chrono::duration<double>(WallClock::now() - t1).count();
  EXPECT_EQ((*out)->code, "emergency_stop") << (*out)->message;
  EXPECT_LT(answered_s, plan_s / 3) << "the stop waited for the plan";
  cell.run_for(std::chrono::milliseconds(200));
  EXPECT_FALSE(moving(*cell.seen));
}
