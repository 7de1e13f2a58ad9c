// device.model against the real cellvisord on the real-stack light-machining cell: the models
// the modular_robot plugin describes match the assemblies (generated again here with the SDK's
// kinematics from the same files), and applying the joint transforms to the positions
// device.status reports, as the dashboard does, lands where the device says its tool is: the
// drawing recipe of docs/api.md is the daemon's own kinematics.
#include <gtest/gtest.h>

#include <cellvisor/kinematics/assembly.hpp>
#include <cellvisor/kinematics/model.hpp>
#include <cellvisor/kinematics/parallel.hpp>
#include <cellvisor/server/api/errors.hpp>

#include <set>

#include "api_harness.hpp"

using namespace apitest;
namespace code = cellvisor::server::api::code;
namespace kin = cellvisor::kinematics;

namespace {

const fs::path kCell = fs::path(CELLVISOR_SOURCE_DIR) / "cells/light-machining-real.json";

kin::Vector3 vec3(const json& j) {
  return {j.at(0).get<double>(), j.at(1).get<double>(), j.at(2).get<double>()};
}

kin::Pose pose_of(const json& j) { return kin::Pose::from_xyz_rpy(vec3(j.at("xyz")), vec3(j.at("rpy"))); }

// What the dashboard does with a model: down each chain, T_parent,i(0) * exp([axis] q_i).
std::vector<kin::Pose> joint_frames(const json& model, const std::vector<double>& q) {
  std::vector<kin::Pose> frames;
  const json& joints = model["joints"];
  for (std::size_t i = 0; i < joints.size(); ++i) {
    const json& j = joints[i];
    const int parent = j["parent"].get<int>();
    const kin::Pose at = parent < 0 ? kin::Pose::identity() : frames.at(std::size_t(parent));
    const kin::Vector3 axis = vec3(j["axis"]);
    kin::Pose motion;
    if (j["type"] == "revolute")
      motion.R = kin::rotation_about(axis.normalized(), q.at(i));
    else
      motion.p = axis * q.at(i);
    frames.push_back(at * pose_of(j["origin"]) * motion);
  }
  return frames;
}

double distance(const kin::Pose& a, const kin::Pose& b) {
  return (a.p - b.p).norm() + (a.R - b.R).norm();
}

class ApiModel : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { daemon_ = new Daemon({"--virtual-time"}, true, true, kCell); }
  static void TearDownTestSuite() {
    delete daemon_;
    daemon_ = nullptr;
  }
  static Daemon* daemon_;
};
Daemon* ApiModel::daemon_ = nullptr;

}  // namespace

TEST_F(ApiModel, SerialRobotsModelIsItsAssemblysAndPlacesTheToolWhereTheDeviceSays) {
  auto c = daemon_->client(kObserverToken);
  const json r = c.call("device.model", {{"device", "robotA"}});
  EXPECT_EQ(r["device"], "robotA");
  EXPECT_EQ(r["type"], "modular_robot");
  const json& m = r["model"];
  EXPECT_EQ(m["format"], "cellvisor-drawing/1");
  EXPECT_EQ(m["kind"], "serial");
  EXPECT_EQ(m["positions"], "q");

  const auto aim = kin::AssemblyIncidenceMatrix::load_file(fs::path(CELLVISOR_SOURCE_DIR) / "cells/assemblies/serial7.json");
  const kin::RobotModel ref = kin::generate_model(aim);
  ASSERT_EQ(m["joints"].size(), std::size_t(ref.dof()));
  for (int i = 0; i < ref.dof(); ++i) {
    const json& j = m["joints"][std::size_t(i)];
    const kin::Joint& rj = ref.joint(i);
    EXPECT_EQ(j["name"], rj.name);
    EXPECT_EQ(j["parent"], rj.parent);
    EXPECT_EQ(j["type"], rj.type == kin::JointType::revolute ? "revolute" : "prismatic");
    EXPECT_LT(distance(pose_of(j["origin"]), rj.origin), 1e-9) << rj.name;
    EXPECT_LT((vec3(j["axis"]) - rj.axis).norm(), 1e-12) << rj.name;
    EXPECT_EQ(j["limits"], json::array({rj.lower, rj.upper})) << rj.name;
    EXPECT_EQ(j["actuated"], true);
  }
  // The catalog's bodies, each on a link of the model (or the base).
  ASSERT_EQ(m["visuals"].size(), ref.visuals().size());
  for (const json& v : m["visuals"]) {
    EXPECT_TRUE(v["shape"] == "box" || v["shape"] == "cylinder") << v;
    EXPECT_GE(v["link"].get<int>(), -1);
    EXPECT_LT(v["link"].get<int>(), ref.dof());
  }

  // The base pose from the cell file; the joint transforms at the reported positions end at the
  // tool pose the device reports.
  const json cell = json::parse(slurp(kCell));
  EXPECT_LT(distance(pose_of(m["base"]), pose_of(cell["devices"]["robotA"]["base"])), 1e-12);
  // The drives report their positions once their first feedback has come: until then, ask again.
  const auto initial = cell["devices"]["robotA"]["initial_q"].get<std::vector<double>>();
  json st;
  std::vector<double> q;
  const auto at_initial = [&] {
    if (q.size() != initial.size()) return false;
    for (std::size_t i = 0; i < q.size(); ++i)
      if (std::abs(q[i] - initial[i]) > 1e-3) return false;
    return true;
  };
  for (int tries = 0; tries < 400 && !at_initial(); ++tries) {
    if (tries > 0) std::this_thread::sleep_for(std::chrono::milliseconds(25));
    st = c.call("device.status", {{"device", "robotA"}})["status"];
    q = st.value("q", json::array()).get<std::vector<double>>();
  }
  ASSERT_EQ(q.size(), initial.size());
  for (std::size_t i = 0; i < q.size(); ++i) EXPECT_NEAR(q[i], initial[i], 1e-3);
  const auto frames = joint_frames(m, q);
  const int tp = m["tool"]["parent"].get<int>();
  const kin::Pose tool = pose_of(m["base"]) * (tp < 0 ? kin::Pose::identity() : frames.at(std::size_t(tp))) *
                         pose_of(m["tool"]["origin"]);
  EXPECT_LT(distance(tool, pose_of(st["tool"])), 1e-6);
}

TEST_F(ApiModel, ParallelRobotsModelHasEveryLegAndItsPlatformWhereTheDeviceSays) {
  auto c = daemon_->client(kObserverToken);
  const json m = c.call("device.model", {{"device", "robotB"}})["model"];
  EXPECT_EQ(m["kind"], "parallel");
  EXPECT_EQ(m["positions"], "all_joints");
  const auto ref = kin::ParallelModel::load_file(fs::path(CELLVISOR_SOURCE_DIR) / "cells/assemblies/rrrs6.json");
  ASSERT_EQ(m["joints"].size(), std::size_t(ref.joint_count()));
  ASSERT_EQ(m["legs"].size(), ref.legs().size());
  int actuated = 0;
  for (std::size_t l = 0; l < ref.legs().size(); ++l) {
    const auto& leg = ref.legs()[l];
    const json& ml = m["legs"][l];
    EXPECT_EQ(ml["name"], leg.name);
    EXPECT_EQ(ml["first_joint"], leg.offset);
    ASSERT_EQ(ml["joints"], leg.chain.dof());
    for (int i = 0; i < leg.chain.dof(); ++i) {
      const json& j = m["joints"][std::size_t(leg.offset + i)];
      EXPECT_EQ(j["name"], ref.joint_name(leg.offset + i));
      EXPECT_EQ(j["parent"], i == 0 ? -1 : leg.offset + i - 1);
      EXPECT_LT(distance(pose_of(j["origin"]), leg.chain.joint(i).origin), 1e-9);
      EXPECT_EQ(j["actuated"], bool(leg.actuated[std::size_t(i)]));
      actuated += leg.actuated[std::size_t(i)] ? 1 : 0;
    }
  }
  EXPECT_EQ(actuated, ref.dof());
  // Every leg's modules and the platform's are drawn.
  int on_platform = 0;
  std::set<int> links;
  for (const json& v : m["visuals"]) {
    if (v["link"] == "platform") ++on_platform;
    else links.insert(v["link"].get<int>());
  }
  EXPECT_GT(on_platform, 0);
  for (const auto& leg : ref.legs()) EXPECT_TRUE(links.contains(leg.offset + leg.chain.dof() - 1)) << leg.name;

  // Every leg, at the positions device.status reports, reaches the platform the device reports.
  const json st = c.call("device.status", {{"device", "robotB"}})["status"];
  std::vector<double> q;
  for (const json& j : st["all_joints"]) q.push_back(j["q"].get<double>());
  ASSERT_EQ(q.size(), m["joints"].size());
  const auto frames = joint_frames(m, q);
  const kin::Pose base = pose_of(m["base"]);
  const json cell = json::parse(slurp(kCell));
  EXPECT_LT(distance(base, pose_of(cell["devices"]["robotB"]["base"])), 1e-9);
  for (const json& leg : m["legs"]) {
    const kin::Pose platform = base * frames.at(leg["platform"]["parent"].get<std::size_t>()) *
                               pose_of(leg["platform"]["origin"]);
    EXPECT_LT(distance(platform, pose_of(st["platform"])), 1e-5) << leg["name"];
  }
  const kin::Pose platform = base * frames.at(m["platform"]["parent"].get<std::size_t>()) * pose_of(m["platform"]["origin"]);
  EXPECT_LT(distance(platform * pose_of(m["tool"]["origin"]), pose_of(st["tool"])), 1e-5);
}

TEST_F(ApiModel, AStageIsOneSlideAlongItsStrokeAndAnUnknownDeviceIsRefused) {
  auto c = daemon_->client(kObserverToken);
  const json stage = c.call("device.model", {{"device", "stage"}});
  EXPECT_EQ(stage["type"], "linear_stage");
  const json& m = stage["model"];
  const json cell = json::parse(slurp(kCell));
  EXPECT_EQ(m["kind"], "linear");
  EXPECT_EQ(m["base"], cell["devices"]["stage"]["base"]);
  ASSERT_EQ(m["joints"].size(), 1u);
  EXPECT_EQ(m["joints"][0]["type"], "prismatic");
  EXPECT_EQ(m["joints"][0]["limits"],
            json::array({0, cell["devices"]["stage"]["stroke_mm"].get<double>() / 1000}));
  const json st = c.call("device.status", {{"device", "stage"}})["status"];
  EXPECT_DOUBLE_EQ(st["q"][0].get<double>(), st["position_mm"].get<double>() / 1000);

  const json unknown = c.request("device.model", {{"device", "robotC"}});
  EXPECT_EQ(unknown["error"]["code"], code::kUnknownDevice);
  EXPECT_EQ(unknown["error"]["data"]["pointer"], "/params/device");
  EXPECT_EQ(c.request("device.model", {{"device", 3}})["error"]["code"], code::kInvalidParams);
  // An observer's read, like device.status: nothing without a token.
  auto anonymous = daemon_->client();
  EXPECT_EQ(anonymous.request("device.model", {{"device", "robotA"}})["error"]["code"], code::kNotAuthenticated);
}

// Told to stop, the daemon of the demo's cell (every drive on a virtual CAN bus, made by the
// plugins it loaded) exits cleanly: nothing of an unloaded plugin is left for the exit.
TEST(ApiModelDaemon, TheDemoCellsDaemonExitsCleanlyWhenTold) {
  Daemon d({"--virtual-time"}, true, true, kCell);
  auto c = d.client(kObserverToken);
  EXPECT_TRUE(c.call("device.list", json::object()).is_array());
  ASSERT_EQ(::kill(d.pid(), SIGTERM), 0);
  const auto code = d.wait_exit(std::chrono::seconds(20));
  ASSERT_TRUE(code.has_value()) << "still running 20 s after SIGTERM";
  EXPECT_EQ(*code, 0) << d.stderr_text();
}
