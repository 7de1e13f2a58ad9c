// Catalog and Assembly Incidence Matrix loading, model generation against hand-derived frames,
// the model JSON format and URDF export.
#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>

#include "cellvisor/kinematics/assembly.hpp"
#include "cellvisor/kinematics/error.hpp"
#include "cellvisor/kinematics/kinematics.hpp"
#include "test_support.hpp"

using namespace cellvisor::kinematics;
using namespace cellvisor::kinematics::test;
using nlohmann::json;

namespace {

const ModuleCatalog& catalog() {
  static ModuleCatalog c = ModuleCatalog::load_file(cells_dir() / "modules" / "catalog.json");
  return c;
}

json read_json(const std::filesystem::path& p) {
  std::ifstream in(p);
  return json::parse(in);
}

std::string assembly_error(const json& doc) {
  try {
    AssemblyIncidenceMatrix::from_json(doc, catalog(), "test.json");
  } catch (const KinematicsError& e) {
    return e.what();
  }
  return "";
}

void expect_vec(const Vector3& a, const Vector3& b, double tol = 1e-12) {
  EXPECT_LT((a - b).norm(), tol) << a.transpose() << " vs " << b.transpose();
}

}  // namespace

TEST(ModuleCatalog, HoldsThePaperFamiliesInBothSeries) {
  const auto& c = catalog();
  for (const char* name :
       {"revolute-90", "revolute-70", "prismatic-90", "prismatic-70", "wrist-90", "wrist-70",
        "passive-rotary-70", "passive-pivot-70", "spherical-70", "gripper-70", "cylindrical-90-300",
        "tapered-90-70", "angular-70", "platform-90"})
    ASSERT_NE(c.find(name), nullptr) << name;
  const ModuleSpec& wrist = *c.find("wrist-70");
  EXPECT_EQ(wrist.joints.size(), 2u);
  EXPECT_EQ(wrist.series, 70);
  EXPECT_EQ(c.find("spherical-70")->joints.size(), 3u);
  for (const auto& [name, m] : c.modules()) {
    EXPECT_GT(m.mass(), 0.0) << name;
    for (const auto& j : m.joints) EXPECT_NEAR(j.axis.norm(), 1.0, 1e-12) << name;
  }
}

TEST(ModuleCatalog, ErrorsNameFileAndPointer) {
  json doc = read_json(cells_dir() / "modules" / "catalog.json");
  doc["modules"]["revolute-70"]["joints"]["q"]["axis"] = {0, 0, 0};
  try {
    ModuleCatalog::from_json(doc, "cat.json");
    FAIL() << "accepted a zero axis";
  } catch (const KinematicsError& e) {
    EXPECT_EQ(e.where(), "cat.json#/modules/revolute-70/joints/q/axis");
    EXPECT_NE(std::string(e.what()).find("zero length"), std::string::npos);
  }
  doc = read_json(cells_dir() / "modules" / "catalog.json");
  doc["modules"]["gripper-70"]["ports"]["tcp"]["body"] = "nothing";
  try {
    ModuleCatalog::from_json(doc, "cat.json");
    FAIL();
  } catch (const KinematicsError& e) {
    EXPECT_EQ(e.where(), "cat.json#/modules/gripper-70/ports/tcp/body");
  }
  doc = read_json(cells_dir() / "modules" / "catalog.json");
  doc["modules"]["link-x"] = {{"family", "link"},
                              {"bodies", {{"a", {{"mass", 1}, {"inertia", {1, 1, 5, 0, 0, 0}}}}}},
                              {"ports", {{"in", {{"body", "a"}}}}}};
  try {
    ModuleCatalog::from_json(doc, "cat.json");
    FAIL();
  } catch (const KinematicsError& e) {
    EXPECT_EQ(e.where(), "cat.json#/modules/link-x/bodies/a/inertia");
    EXPECT_NE(e.reason().find("triangle"), std::string::npos);
  }
}

TEST(AssemblyIncidenceMatrix, LoadsTheCellAssemblies) {
  for (const char* name : {"serial7", "scara4", "stage1", "branch2", "arm6"}) {
    auto a = AssemblyIncidenceMatrix::load_file(cells_dir() / "assemblies" /
                                                (std::string(name) + ".json"));
    EXPECT_EQ(a.name(), name);
    Eigen::MatrixXi m = a.incidence();
    EXPECT_EQ(m.rows(), static_cast<Eigen::Index>(a.instances().size()));
    EXPECT_EQ(m.cols(), static_cast<Eigen::Index>(a.connections().size()));
    // Each connection column has exactly two incident instances.
    for (Eigen::Index c = 0; c < m.cols(); ++c) EXPECT_EQ((m.col(c).array() > 0).count(), 2);
  }
}

TEST(AssemblyIncidenceMatrix, RefusesBadAssembliesWithLocatedErrors) {
  json base = read_json(cells_dir() / "assemblies" / "serial7.json");
  json d = base;
  d["connections"][3]["to"] = "upper_elbow.side";
  EXPECT_EQ(assembly_error(d),
            "test.json#/connections/3/to: module \"angular-90\" (instance \"upper_elbow\") has no "
            "port \"side\"");
  d = base;
  d["connections"][1]["from"] = "base.out";
  EXPECT_EQ(assembly_error(d),
            "test.json#/connections/1/from: port \"base.out\" is already joined");
  d = base;
  d["modules"]["j9"] = "revolute-120";
  EXPECT_EQ(assembly_error(d).rfind("test.json#/modules/j9: no module \"revolute-120\"", 0), 0u);
  d = base;
  d["modules"]["extra"] = "cylindrical-70-100";
  EXPECT_EQ(assembly_error(d),
            "test.json#/modules/extra: module instance is not connected to the root \"base\"");
  d = base;
  d["connections"][1] = {{"from", "shoulder.in"}, {"to", "shoulder.out"}};
  EXPECT_EQ(assembly_error(d), "test.json#/connections/1: a module cannot be joined to itself");
  json loop = {{"assembly", "loop"},
               {"root", "p1"},
               {"modules",
                {{"p1", "platform-90"},
                 {"p2", "platform-90"},
                 {"a", "cylindrical-70-100"},
                 {"b", "cylindrical-70-100"}}},
               {"connections", json::array({{{"from", "p1.left"}, {"to", "a.in"}},
                                            {{"from", "a.out"}, {"to", "p2.left"}},
                                            {{"from", "p1.right"}, {"to", "b.in"}},
                                            {{"from", "b.out"}, {"to", "p2.right"}}})}};
  EXPECT_EQ(assembly_error(loop),
            "test.json#/connections/3: this connection closes a loop; declare \"parallel\": true "
            "for a closed-chain robot");
  d = base;
  d["connections"][1] = {{"from", "j1.out"}, {"to", "j2.in"}};
  d["connections"][2] = {{"from", "shoulder.in"}, {"to", "forearm.out"}};
  EXPECT_NE(assembly_error(d).find(
                "test.json#/connections/1: joint modules \"j1\" and \"j2\" are joined directly"),
            std::string::npos);
  d = base;
  d["tool"]["at"] = "wrist.out";
  EXPECT_EQ(assembly_error(d), "test.json#/tool/at: the tool port is joined to another module");
}

TEST(AssemblyIncidenceMatrix, ParallelAssembliesAreTracedIntoBranchesButAreNoSerialModel) {
  json d = {{"assembly", "loop"},
            {"root", "base"},
            {"parallel", true},
            {"platform", "top"},
            {"modules",
             {{"base", "platform-90"},
              {"a", "passive-rotary-70"},
              {"b", "passive-rotary-70"},
              {"top", "platform-90"}}},
            {"connections", json::array({{{"from", "base.left"}, {"to", "a.in"}},
                                         {{"from", "base.right"}, {"to", "b.in"}},
                                         {{"from", "a.out"}, {"to", "top.left"}},
                                         {{"from", "b.out"}, {"to", "top.right"}}})}};
  auto a = AssemblyIncidenceMatrix::from_json(d, catalog(), "loop.json");
  EXPECT_TRUE(a.parallel());
  EXPECT_EQ(a.platform(), a.find_instance("top"));
  ASSERT_EQ(a.branches().size(), 2u);
  EXPECT_EQ(a.branches()[0].base_port, "left");
  ASSERT_EQ(a.branches()[0].steps.size(), 1u);
  EXPECT_EQ(a.branches()[0].steps[0].instance, a.find_instance("a"));
  EXPECT_EQ(a.branches()[1].platform_port, "right");
  // Closed chains are modelled by ParallelModel (parallel_test.cpp), not as a serial model.
  EXPECT_THROW(generate_model(a), KinematicsError);
}

TEST(ModelGeneration, Stage1IsOnePrismaticJointDrivenByTheRotaryModule) {
  auto a = AssemblyIncidenceMatrix::load_file(cells_dir() / "assemblies" / "stage1.json");
  ASSERT_EQ(a.couplings().size(), 1u);
  EXPECT_NEAR(a.couplings()[0].ratio * 2 * 3.141592653589793, 0.2, 1e-12);
  RobotModel m = generate_model(a);
  ASSERT_EQ(m.dof(), 1);
  const Joint& s = m.joint(0);
  EXPECT_EQ(s.name, "slide");
  EXPECT_EQ(s.type, JointType::prismatic);
  // Hand-derived: the carriage joint frame sits 80 mm above the rail datum, the axis along the
  // rail.
  expect_vec(s.origin.p, {0, 0, 0.08});
  EXPECT_LT((s.origin.R - Matrix3::Identity()).norm(), 1e-12);
  expect_vec(s.axis, {1, 0, 0});
  EXPECT_DOUBLE_EQ(s.lower, 0.0);
  EXPECT_DOUBLE_EQ(s.upper, 1.5);
  // Carriage (1.2 kg) and gripper-90 (1.2 kg) move; rail and drive do not.
  EXPECT_NEAR(s.link.mass, 2.4, 1e-12);
  // Tool: carriage port at 0.12, gripper 0.14 long, so 0.18 above the joint frame.
  expect_vec(m.tool().p, {0, 0, 0.18});
  JointVector q(1);
  q << 0.7;
  expect_vec(forward_kinematics(m, q).p, {0.7, 0, 0.26});
}

TEST(ModelGeneration, Scara4MatchesHandDerivedFrames) {
  RobotModel m = assembly_model("scara4");
  ASSERT_EQ(m.dof(), 4);
  LinkFrames f;
  Pose tool = forward_kinematics(m, JointVector::Zero(4), f);
  // Sums of catalog lengths: base plate 20 mm, revolute-90 housing 110 + flange 20, angular-90
  // 75 x 75, cylindrical 300, tapered 60, cylindrical-70 250, angular-70 60 x 60, prismatic-70
  // housing 220 + carriage 20, cylindrical-70 100, revolute-70 housing 90 + flange 15, gripper 120.
  expect_vec(f[0].p, {0, 0, 0.13});
  expect_vec(f[1].p, {0.45, 0, 0.41});
  expect_vec(f[2].p, {0.895, 0, 0.225});
  expect_vec(f[3].p, {0.895, 0, 0.015});
  expect_vec(tool.p, {0.895, 0, -0.12});
  expect_vec(f[0].R * m.joint(0).axis, {0, 0, 1});
  expect_vec(f[1].R * m.joint(1).axis, {0, 0, 1});
  expect_vec(f[2].R * m.joint(2).axis, {0, 0, -1}, 1e-12);
  EXPECT_EQ(m.joint(2).type, JointType::prismatic);
  expect_vec(f[3].R * m.joint(3).axis, {0, 0, -1}, 1e-12);
}

TEST(ModelGeneration, Serial7MatchesHandDerivedFramesAndThePaperFigures) {
  RobotModel m = assembly_model("serial7");
  ASSERT_EQ(m.dof(), 7);
  EXPECT_TRUE(m.is_serial());
  LinkFrames f;
  Pose tool = forward_kinematics(m, JointVector::Zero(7), f);
  expect_vec(f[0].p, {0, 0, 0.13});
  expect_vec(f[1].p, {0.185, 0, 0.225});
  expect_vec(f[2].p, {0.28, 0, 0.45});
  expect_vec(f[3].p, {0.28, -0.15, 0.725});
  expect_vec(f[4].p, {0.28, -0.225, 0.875});
  expect_vec(f[5].p, {0.28, -0.225, 1.16});
  expect_vec(f[6].p, {0.28, -0.225, 1.23});
  expect_vec(tool.p, {0.28, -0.225, 1.365});
  expect_vec(f[0].R * m.joint(0).axis, {0, 0, 1});
  expect_vec(f[1].R * m.joint(1).axis, {1, 0, 0});
  expect_vec(f[2].R * m.joint(2).axis, {0, 0, 1});
  expect_vec(f[3].R * m.joint(3).axis, {0, -1, 0});
  expect_vec(f[4].R * m.joint(4).axis, {0, 0, 1});
  expect_vec(f[6].R * m.joint(6).axis, {0, 0, 1});
  // The wrist is mounted turned by 30 degrees about the forearm: its pitch axis is the elbow
  // axis turned by 30 degrees about the vertical.
  Vector3 pitch = f[5].R * m.joint(5).axis;
  EXPECT_NEAR(pitch.z(), 0.0, 1e-12);
  EXPECT_NEAR(std::abs(pitch.dot(Vector3(0, -1, 0))), std::cos(3.141592653589793 / 6), 1e-12);
  double moving = 0;
  for (const auto& j : m.joints()) moving += j.link.mass;
  // Table 1: 16 kg without the base; the first housing stands on the base.
  double arm =
      moving +
      catalog()
          .find("revolute-90")
          ->bodies[static_cast<std::size_t>(catalog().find("revolute-90")->body_index("housing"))]
          .inertia.mass;
  EXPECT_NEAR(arm, 16.0, 0.5);
  // Reach from the shoulder (J2) to the tool, fully stretched: about 1.2 m.
  EXPECT_NEAR((tool.p - f[1].p).norm(), 1.2, 0.05);
}

TEST(ModelGeneration, BranchingRobotHasTwoBranchesFromTheTorso) {
  RobotModel m = assembly_model("branch2");
  EXPECT_FALSE(m.is_serial());
  ASSERT_EQ(m.dof(), 7);
  EXPECT_EQ(m.joint(m.find_joint("l1")).parent, m.find_joint("torso"));
  EXPECT_EQ(m.joint(m.find_joint("r1")).parent, m.find_joint("torso"));
  EXPECT_EQ(m.tool_parent(), m.find_joint("l_wrist.roll"));
  LinkFrames f;
  forward_kinematics(m, JointVector::Zero(7), f);
  expect_vec(f[m.find_joint("l1")].p, {0, 0.24, 0.2});
  expect_vec(f[m.find_joint("r1")].p, {0, -0.24, 0.2});
}

TEST(ModelGeneration, ReversedModuleKeepsTheDriveSense) {
  // A revolute module mounted with its flange on the base: the housing moves about the same line.
  json d = {{"assembly", "rev"},
            {"root", "base"},
            {"modules", {{"base", "base-90"}, {"j", "revolute-90"}, {"g", "gripper-90"}}},
            {"connections", json::array({{{"from", "base.out"}, {"to", "j.out"}},
                                         {{"from", "j.in"}, {"to", "g.in"}}})},
            {"tool", {{"at", "g.tcp"}}}};
  RobotModel m = generate_model(AssemblyIncidenceMatrix::from_json(d, catalog(), "rev.json"));
  ASSERT_EQ(m.dof(), 1);
  LinkFrames f;
  forward_kinematics(m, JointVector::Zero(1), f);
  expect_vec(f[0].R * m.joint(0).axis,
             {0, 0, 1});  // the flange's +z faces down: housing turns about -(-z)
  EXPECT_NEAR(m.joint(0).lower, -m.joint(0).upper, 1e-15);
}

TEST(ModelJson, RoundTripsExactlyAndIsTheDocumentedFormat) {
  RobotModel m = assembly_model("serial7");
  json j = m.to_json();
  ASSERT_TRUE(j.contains("name") && j.contains("gravity") && j.contains("joints") &&
              j.contains("tool"));
  EXPECT_EQ(j["joints"].size(), 7u);
  const json& j0 = j["joints"][0];
  for (const char* k : {"name", "type", "origin", "axis", "limits", "mass", "com", "inertia"})
    EXPECT_TRUE(j0.contains(k)) << k;
  EXPECT_FALSE(j0.contains("parent"));  // serial: implied
  EXPECT_EQ(j0["inertia"].size(), 6u);
  auto path = std::filesystem::temp_directory_path() / "cellvisor_kin_model_test.json";
  m.save_file(path);
  RobotModel back = RobotModel::load_file(path);
  std::filesystem::remove(path);
  ASSERT_EQ(back.dof(), m.dof());
  std::mt19937_64 rng(1);
  for (int k = 0; k < 20; ++k) {
    JointVector q = random_q(m, rng);
    Pose a = forward_kinematics(m, q), b = forward_kinematics(back, q);
    EXPECT_LT((a.p - b.p).norm(), 1e-14);
    EXPECT_LT((a.R - b.R).norm(), 1e-14);
  }
  for (int i = 0; i < m.dof(); ++i) {
    EXPECT_EQ(back.joint(i).name, m.joint(i).name);
    EXPECT_EQ(back.joint(i).link.mass, m.joint(i).link.mass);
    EXPECT_LT((back.joint(i).link.about_com - m.joint(i).link.about_com).norm(), 1e-17);
  }
  // The branching robot keeps its parents.
  RobotModel tree = assembly_model("branch2");
  json tj = tree.to_json();
  EXPECT_EQ(tj["joints"][tree.find_joint("r1")]["parent"], "torso");
  RobotModel tree_back = RobotModel::from_json(tj, "tree");
  EXPECT_EQ(tree_back.joint(tree.find_joint("r1")).parent, tree.find_joint("torso"));
  EXPECT_EQ(tree_back.tool_parent(), tree.tool_parent());
}

TEST(ModelJson, HandWrittenModelLoadsWithTheUrdfRpyConvention) {
  json doc = json::parse(R"({"name": "hand", "gravity": [0, 0, -9.81],
    "joints": [{"name": "a", "type": "revolute", "origin": {"xyz": [0.1, 0.2, 0.3], "rpy": [0.1, 0.2, 0.3]},
                "axis": [0, 0, 1], "limits": [-1, 1], "mass": 1.0, "com": [0, 0, 0.1], "inertia": [0.01, 0.01, 0.01, 0, 0, 0]}],
    "tool": {"xyz": [0, 0, 0.2], "rpy": [0, 0, 0]}})");
  RobotModel m = RobotModel::from_json(doc, "hand.json");
  Matrix3 R = m.joint(0).origin.R;
  Matrix3 expected =
      (Eigen::AngleAxisd(0.3, Vector3::UnitZ()) * Eigen::AngleAxisd(0.2, Vector3::UnitY()) *
       Eigen::AngleAxisd(0.1, Vector3::UnitX()))
          .toRotationMatrix();
  EXPECT_LT((R - expected).norm(), 1e-15);
  EXPECT_LT((m.joint(0).origin.rpy() - Vector3(0.1, 0.2, 0.3)).norm(), 1e-14);
  doc["joints"][0]["limits"] = {1, -1};
  try {
    RobotModel::from_json(doc, "hand.json");
    FAIL();
  } catch (const KinematicsError& e) {
    EXPECT_EQ(std::string(e.what()),
              "hand.json#/joints/0/limits: lower limit must be below the upper limit");
  }
  doc["joints"][0]["limits"] = {-1, 1};
  doc["joints"][0]["type"] = "spherical";
  EXPECT_THROW(RobotModel::from_json(doc, "hand.json"), KinematicsError);
}

TEST(Urdf, ExportsEveryJointLinkAndTheTool) {
  RobotModel m = assembly_model("serial7");
  std::string u = to_urdf(m);
  EXPECT_EQ(u.rfind("<?xml", 0), 0u);
  std::size_t joints = 0, pos = 0;
  while ((pos = u.find("<joint ", pos)) != std::string::npos) ++joints, ++pos;
  EXPECT_EQ(joints, 8u);  // 7 + fixed tool
  EXPECT_NE(u.find("<joint name=\"wrist.pitch\" type=\"revolute\">"), std::string::npos);
  EXPECT_NE(u.find("<parent link=\"wrist.roll_link\"/><child link=\"tool\"/>"), std::string::npos);
  EXPECT_NE(u.find("<cylinder radius=\"0.035\""), std::string::npos);
  EXPECT_NE(u.find("<inertia ixx="), std::string::npos);
}

namespace {

std::string load_error(const json& doc) {
  try {
    RobotModel::from_json(doc, "units.json");
  } catch (const KinematicsError& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST(ModelJson, WritesItsFormatAndUnitsAndRefusesOthers) {
  RobotModel m = assembly_model("scara4");
  json j = m.to_json();
  EXPECT_EQ(j["format"], "cellvisor-model/1");
  EXPECT_EQ(j["units"], json({{"length", "m"}, {"angle", "rad"}, {"mass", "kg"}, {"time", "s"}}));
  EXPECT_EQ(load_error(j), "");
  // The SI spelled as one word, and a file without either field, load as before.
  json si = j;
  si["units"] = "SI";
  EXPECT_EQ(load_error(si), "");
  json bare = j;
  bare.erase("units");
  bare.erase("format");
  EXPECT_EQ(load_error(bare), "");

  // Millimetres would otherwise be read as metres: the robot a thousand times too large.
  json mm = j;
  mm["units"]["length"] = "mm";
  EXPECT_EQ(
      load_error(mm),
      "units.json#/units/length: unsupported length unit \"mm\"; model files are in SI (\"m\")");
  json deg = j;
  deg["units"] = {{"angle", "deg"}};
  EXPECT_EQ(
      load_error(deg),
      "units.json#/units/angle: unsupported angle unit \"deg\"; model files are in SI (\"rad\")");
  json unknown = j;
  unknown["units"]["force"] = "N";
  EXPECT_EQ(
      load_error(unknown),
      "units.json#/units/force: unknown quantity \"force\" (known: length, angle, mass, time)");
  json word = j;
  word["units"] = "imperial";
  EXPECT_EQ(load_error(word).rfind("units.json#/units: unsupported units \"imperial\"", 0), 0u)
      << load_error(word);
  json number = j;
  number["units"]["mass"] = 1000;
  EXPECT_EQ(load_error(number), "units.json#/units/mass: expected a string");

  json v2 = j;
  v2["format"] = "cellvisor-model/2";
  EXPECT_EQ(load_error(v2),
            "units.json#/format: unsupported format \"cellvisor-model/2\" (a different version of "
            "the model "
            "format); this version reads \"cellvisor-model/1\"");
  json urdf = j;
  urdf["format"] = "urdf";
  EXPECT_EQ(
      load_error(urdf),
      "units.json#/format: unsupported format \"urdf\"; this version reads \"cellvisor-model/1\"");
}
