// The evaluation term by term on a planar two-link arm in a vertical plane, computed by hand:
// reach, the reach bound, static torques under gravity and payload against the rated efforts,
// manipulability, keep-out boxes, and the cost.
#include <gtest/gtest.h>

#include <cellvisor/design/evaluate.hpp>
#include <cellvisor/kinematics/kinematics.hpp>
#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <numbers>

using namespace cellvisor::design;
namespace kin = cellvisor::kinematics;
using nlohmann::json;

namespace {

constexpr double L1 = 0.5, L2 = 0.3, m1 = 2.0, m2 = 1.0, mp = 0.5, g = 9.81;
constexpr double pi = std::numbers::pi;

// Two revolute joints about y, link 1 along x (L1, mass m1 at its middle), link 2 likewise; the
// tool at the end of link 2. Turning about y by q takes x to (cos q, 0, -sin q).
kin::RobotModel planar() {
  std::vector<kin::Joint> joints(2);
  for (int i = 0; i < 2; ++i) {
    auto& j = joints[static_cast<std::size_t>(i)];
    j.name = "q" + std::to_string(i + 1);
    j.parent = i - 1;
    j.axis = kin::Vector3::UnitY();
    j.lower = -pi;
    j.upper = pi;
  }
  joints[1].origin.p = kin::Vector3(L1, 0, 0);
  joints[0].link.mass = m1;
  joints[0].link.com = kin::Vector3(L1 / 2, 0, 0);
  joints[1].link.mass = m2;
  joints[1].link.com = kin::Vector3(L2 / 2, 0, 0);
  kin::Pose tool;
  tool.p = kin::Vector3(L2, 0, 0);
  kin::RobotModel m("planar", joints, tool, kin::Vector3(0, 0, -g));
  // Link 1 drawn as a 20 mm square bar along its length.
  kin::Visual v;
  v.link = 0;
  v.geometry.shape = kin::Geometry::Shape::box;
  v.geometry.size = kin::Vector3(L1, 0.02, 0.02);
  v.geometry.origin.p = kin::Vector3(L1 / 2, 0, 0);
  m.visuals().push_back(v);
  return m;
}

kin::Pose pose_at(double q1, double q2) {
  return kin::forward_kinematics(planar(), (kin::JointVector(2) << q1, q2).finished());
}

json pose_json(const std::string& name, const kin::Pose& p) {
  const kin::Vector3 rpy = p.rpy();
  return {{"name", name},
          {"xyz", {p.p.x(), p.p.y(), p.p.z()}},
          {"rpy", {rpy.x(), rpy.y(), rpy.z()}},
          {"position_tolerance", 1e-10},
          {"orientation_tolerance", 1e-10}};
}

// An evaluator needs a search space; the planar arm is evaluated as a model, so any inventory.
struct Fixture {
  Task task;
  Inventory inventory;
  std::unique_ptr<SearchSpace> space;
  std::unique_ptr<Evaluator> ev;
  explicit Fixture(const json& t) : task(Task::from_json(t, "planar-task")) {
    inventory = Inventory::load_file(std::filesystem::path(CELLVISOR_SOURCE_DIR) /
                                     "cells/inventories/table4.json");
    space = std::make_unique<SearchSpace>(inventory, task);
    ev = std::make_unique<Evaluator>(task, *space);
  }
};

json task_with(json poses) {
  return {{"task", "planar"},
          {"poses", std::move(poses)},
          {"payload", {{"mass", mp}, {"com", {0, 0, 0}}}}};
}

}  // namespace

TEST(DesignEvaluate, PlanarArmReachesItsPosesAndHoldsTheHandComputedTorques) {
  // A: link 1 level, link 2 hanging down: tool at (L1, 0, -L2). Joint 2 carries nothing (all
  // weight below it); joint 1 carries link 1 at L1/2 and link 2 and the payload at L1.
  // B: link 1 straight up, link 2 level: tool at (L2, 0, L1); both joints carry link 2 at L2/2
  // and the payload at L2.
  const kin::Pose A = pose_at(0, pi / 2), B = pose_at(-pi / 2, pi / 2);
  ASSERT_NEAR((A.p - kin::Vector3(L1, 0, -L2)).norm(), 0, 1e-12);
  ASSERT_NEAR((B.p - kin::Vector3(L2, 0, L1)).norm(), 0, 1e-12);
  const double tau1_A = g * (m1 * L1 / 2 + m2 * L1 + mp * L1);
  const double tau_B = g * (m2 * L2 / 2 + mp * L2);

  Fixture f(task_with(json::array({pose_json("A", A)})));
  const std::vector<double> rated{20.0, 10.0};
  Evaluation e = f.ev->evaluate(planar(), rated, 3.0);
  ASSERT_TRUE(e.feasible) << e.reason;
  ASSERT_EQ(e.poses.size(), 1u);
  EXPECT_NEAR(e.poses[0].q[0], 0.0, 1e-6);
  EXPECT_NEAR(e.poses[0].q[1], pi / 2, 1e-6);
  EXPECT_NEAR(e.loads[0].peak, tau1_A, 1e-6);
  EXPECT_NEAR(e.loads[1].peak, 0.0, 1e-6);
  EXPECT_NEAR(e.torque_ratio, tau1_A / 20.0, 1e-6);
  // J^T J of the tool-point Jacobian (w; v) at A: det = L1^2 (1 + L2^2).
  EXPECT_NEAR(e.min_manipulability, L1 * std::sqrt(1 + L2 * L2), 1e-6);
  EXPECT_EQ(e.actuators, 2);
  EXPECT_DOUBLE_EQ(e.term_actuators, 2000.0);
  EXPECT_DOUBLE_EQ(e.term_mass, 3.0);
  EXPECT_NEAR(e.term_dexterity, 10.0 / (1 + 100 * e.min_manipulability), 1e-9);
  EXPECT_NEAR(e.term_torque, 10.0 * tau1_A / 20.0, 1e-6);
  EXPECT_NEAR(e.cost, e.term_actuators + e.term_mass + e.term_dexterity + e.term_torque, 1e-9);

  Fixture fb(task_with(json::array({pose_json("B", B)})));
  e = fb.ev->evaluate(planar(), rated, 3.0);
  ASSERT_TRUE(e.feasible) << e.reason;
  EXPECT_NEAR(e.loads[0].peak, tau_B, 1e-6);
  EXPECT_NEAR(e.loads[1].peak, tau_B, 1e-6);

  // A rated effort below the load: infeasible, and the reason names the joint and the pose.
  e = f.ev->evaluate(planar(), {12.0, 10.0}, 3.0);
  EXPECT_FALSE(e.feasible);
  EXPECT_EQ(e.reason, "joint q1 holds 12.3 against a rated 12.0 at pose \"A\"");
  EXPECT_GE(e.cost, kInfeasible);

  // A tool wrench (on the tool, in the tool frame): at A the tool frame is turned by pi/2 about
  // y, its x axis points down, so a force along +x pushes the tool down at L1 from joint 1.
  json t = task_with(json::array({pose_json("A", A)}));
  t["tool_wrench"] = {{"force", {mp * g, 0, 0}}};
  Fixture fw(t);
  e = fw.ev->evaluate(planar(), rated, 3.0);
  ASSERT_TRUE(e.feasible) << e.reason;
  EXPECT_NEAR(e.loads[0].peak, tau1_A + mp * g * L1, 1e-6);
}

TEST(DesignEvaluate, ReachBoundAndUnreachablePoses) {
  // 0.9 m away: beyond L1 + L2 = 0.8 m, refused by the bound without a solve.
  json far = {{"name", "far"}, {"xyz", {0.9, 0, 0}}, {"position_only", true}};
  Fixture f(task_with(json::array({far})));
  Evaluation e = f.ev->evaluate(planar(), {100, 100}, 3.0);
  EXPECT_FALSE(e.feasible);
  EXPECT_EQ(e.reason, "pose \"far\" is beyond the arm's reach (100 mm short)");
  // Inside the bound but off the arm's plane (y = 0.1): the planar arm cannot get there.
  json off = {{"name", "off"}, {"xyz", {0.4, 0.1, 0}}, {"position_only", true}};
  Fixture fo(task_with(json::array({off})));
  e = fo.ev->evaluate(planar(), {100, 100}, 3.0);
  EXPECT_FALSE(e.feasible);
  EXPECT_EQ(e.reason.rfind("pose \"off\" out of reach (best 100.0 mm", 0), 0u) << e.reason;
  // In the plane, position only: reached (either elbow).
  json in = {{"name", "in"}, {"xyz", {0.4, 0, 0.3}}, {"position_only", true}};
  Fixture fi(task_with(json::array({in})));
  e = fi.ev->evaluate(planar(), {100, 100}, 3.0);
  ASSERT_TRUE(e.feasible) << e.reason;
  EXPECT_LT(e.poses[0].position_error, 1e-4);
  // Each pose is solved from the previous one's solution: a far pose after reached ones counts
  // them.
  Fixture fm(task_with(json::array({in, far})));
  e = fm.ev->evaluate(planar(), {100, 100}, 3.0);
  EXPECT_FALSE(e.feasible);
  EXPECT_EQ(e.poses_reached, 1);
}

TEST(DesignEvaluate, KeepOutBoxesCatchTheLinks) {
  // At B link 1 stands straight up from the origin to (0, 0, L1); at A it lies along x.
  const kin::Pose A = pose_at(0, pi / 2), B = pose_at(-pi / 2, pi / 2);
  json t = task_with(json::array({pose_json("A", A), pose_json("B", B)}));
  t["keep_out"] =
      json::array({{{"name", "column"}, {"min", {-0.05, -0.1, 0.2}}, {"max", {0.05, 0.1, 0.3}}}});
  Fixture f(t);
  Evaluation e = f.ev->evaluate(planar(), {100, 100}, 3.0);
  EXPECT_FALSE(e.feasible);
  EXPECT_EQ(e.reason, "the link of q1 enters keep-out box \"column\" at pose \"B\"");
  EXPECT_EQ(e.poses_reached, 1);
  // Moved 30 mm clear of the bar (its half-diagonal is 14 mm): free.
  t["keep_out"][0]["min"] = {0.03, -0.1, 0.2};
  t["keep_out"][0]["max"] = {0.1, 0.1, 0.3};
  Fixture f2(t);
  e = f2.ev->evaluate(planar(), {100, 100}, 3.0);
  EXPECT_TRUE(e.feasible) << e.reason;
}

TEST(DesignEvaluate, TheShippedScaraIsEvaluatedThroughItsAssembly) {
  // scara4 from cells/assemblies through the AIM path: rated efforts come from the catalog.
  const auto aim = kin::AssemblyIncidenceMatrix::load_file(
      std::filesystem::path(CELLVISOR_SOURCE_DIR) / "cells/assemblies/scara4.json");
  const auto model = kin::generate_model(aim);
  const kin::Pose target =
      kin::forward_kinematics(model, (kin::JointVector(4) << 0.3, -0.6, 0.1, 0.2).finished());
  Fixture f(task_with(json::array({pose_json("p", target)})));
  const Evaluation e = f.ev->evaluate(aim);
  ASSERT_TRUE(e.feasible) << e.reason;
  ASSERT_EQ(e.loads.size(), 4u);
  EXPECT_EQ(e.loads[0].rated, 80.0);   // revolute-90
  EXPECT_EQ(e.loads[2].rated, 200.0);  // prismatic-70
  EXPECT_EQ(e.loads[3].rated, 30.0);   // revolute-70
  // The quill holds the weight of what hangs on it along its (vertical) axis.
  EXPECT_GT(e.loads[2].peak, 9.81 * mp);
  EXPECT_NEAR(e.mass, 13.6, 1e-9);  // every module but the base
}
