// cellvisor-kin run as a real process: every sub-command's output checked against the library.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iomanip>
#include <nlohmann/json.hpp>
#include <sstream>

#include "cellvisor/kinematics/calibration.hpp"
#include "cellvisor/kinematics/dynamics.hpp"
#include "cellvisor/kinematics/ik.hpp"
#include "cellvisor/kinematics/kinematics.hpp"
#include "cellvisor/kinematics/parallel.hpp"
#include "test_support.hpp"

using namespace cellvisor::kinematics;
using namespace cellvisor::kinematics::test;
using nlohmann::json;

namespace {

struct Process {
  int status;
  std::string out;
};

Process run(const std::string& args) {
  std::string cmd = std::string(CELLVISOR_KIN_EXE) + " " + args + " 2>&1";
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return {-1, ""};
  std::string out;
  std::array<char, 4096> buf{};
  std::size_t n;
  while ((n = fread(buf.data(), 1, buf.size(), p)) > 0) out.append(buf.data(), n);
  int st = pclose(p);
  return {WEXITSTATUS(st), out};
}

std::string assembly(const std::string& name) {
  return (cells_dir() / "assemblies" / (name + ".json")).string();
}

std::filesystem::path temp(const std::string& name) {
  return std::filesystem::temp_directory_path() /
         ("cellvisor_kin_cli_" + std::to_string(::getpid()) + "_" + name);
}

std::vector<std::vector<double>> csv(const std::string& text) {
  std::vector<std::vector<double>> rows;
  std::stringstream ss(text);
  std::string line;
  std::getline(ss, line);  // header
  while (std::getline(ss, line)) {
    std::vector<double> row;
    std::stringstream ls(line);
    std::string cell;
    while (std::getline(ls, cell, ',')) row.push_back(std::stod(cell));
    rows.push_back(row);
  }
  return rows;
}

}  // namespace

TEST(CellvisorKin, ModelWritesTheGeneratedModelAndUrdf) {
  Process r = run("model " + assembly("serial7"));
  ASSERT_EQ(r.status, 0) << r.out;
  EXPECT_EQ(json::parse(r.out), assembly_model("serial7").to_json());
  auto path = temp("model.json");
  r = run("model " + assembly("scara4") + " --catalog " +
          (cells_dir() / "modules" / "catalog.json").string() + " -o " + path.string());
  ASSERT_EQ(r.status, 0) << r.out;
  RobotModel back = RobotModel::load_file(path);
  EXPECT_EQ(back.dof(), 4);
  // The written model names its format and units, and a model in millimetres is refused.
  json written = json::parse(std::ifstream(path));
  EXPECT_EQ(written["format"], "cellvisor-model/1");
  EXPECT_EQ(written["units"]["length"], "m");
  written["units"]["length"] = "mm";
  std::ofstream(path) << written.dump();
  r = run("fk " + path.string() + " 0 0 0 0");
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.out.find(path.string() + "#/units/length: unsupported length unit \"mm\""),
            std::string::npos)
      << r.out;
  std::filesystem::remove(path);
  r = run("model --urdf " + assembly("stage1"));
  ASSERT_EQ(r.status, 0);
  EXPECT_NE(r.out.find("<joint name=\"slide\" type=\"prismatic\">"), std::string::npos);
}

TEST(CellvisorKin, FkAndRneaMatchTheLibrary) {
  RobotModel m = assembly_model("serial7");
  JointVector q(7);
  q << 0.1, -0.2, 0.3, 1.1, -0.5, 0.7, 0.2;
  Process r = run("fk " + assembly("serial7") + " 0.1 -0.2 0.3 1.1 -0.5 0.7 0.2 --links");
  ASSERT_EQ(r.status, 0) << r.out;
  json j = json::parse(r.out);
  Pose T = forward_kinematics(m, q);
  for (int k = 0; k < 3; ++k)
    EXPECT_NEAR(j["xyz"][static_cast<std::size_t>(k)].get<double>(), T.p[k], 1e-15);
  EXPECT_EQ(j["links"].size(), 7u);
  r = run("rnea " + assembly("serial7") +
          " --q 0.1 -0.2 0.3 1.1 -0.5 0.7 0.2 --qd 0 0 0 0 0 0 0.5 --qdd 1 0 0 0 0 0 0");
  ASSERT_EQ(r.status, 0) << r.out;
  JointVector qd = JointVector::Zero(7), qdd = JointVector::Zero(7);
  qd[6] = 0.5;
  qdd[0] = 1;
  JointVector tau = inverse_dynamics(m, q, qd, qdd);
  j = json::parse(r.out);
  for (int k = 0; k < 7; ++k)
    EXPECT_NEAR(j["tau"][static_cast<std::size_t>(k)].get<double>(), tau[k], 1e-12);
}

TEST(CellvisorKin, IkSolvesEveryCaseOfTheCsv) {
  RobotModel m = assembly_model("serial7");
  std::mt19937_64 rng(9);
  auto path = temp("cases.csv");
  std::vector<JointVector> targets;
  {
    std::ofstream f(path);
    f << "case,target...,seed...\n";
    for (int k = 0; k < 20; ++k) {
      JointVector qt = random_q(m, rng), s = random_q(m, rng);
      targets.push_back(qt);
      f << k;
      for (int i = 0; i < 7; ++i) f << "," << std::setprecision(17) << qt[i];
      for (int i = 0; i < 7; ++i) f << "," << std::setprecision(17) << s[i];
      f << "\n";
    }
  }
  Process r = run("ik " + assembly("serial7") + " --cases " + path.string());
  std::filesystem::remove(path);
  ASSERT_EQ(r.status, 0) << r.out;
  EXPECT_EQ(r.out.rfind("case,converged,iterations,time_us,j1,", 0), 0u);
  auto rows = csv(r.out);
  ASSERT_EQ(rows.size(), 20u);
  for (std::size_t k = 0; k < rows.size(); ++k) {
    ASSERT_EQ(rows[k].size(), 4u + 7u);
    EXPECT_EQ(rows[k][0], static_cast<double>(k));
    EXPECT_EQ(rows[k][1], 1.0);
    EXPECT_GE(rows[k][3], 0.0);
    JointVector q(7);
    for (int i = 0; i < 7; ++i) q[i] = rows[k][static_cast<std::size_t>(4 + i)];
    Pose want = forward_kinematics(m, targets[k]), got = forward_kinematics(m, q);
    EXPECT_LE(position_error(got, want), 1e-6);
    EXPECT_LE(orientation_error(got, want), 1e-6);
    EXPECT_EQ(m.first_violation(q, 0.0), -1);
  }
}

TEST(CellvisorKin, CalibrateWritesTheCorrectedModel) {
  RobotModel nominal = assembly_model("arm6");
  std::mt19937_64 rng(31);
  std::vector<Vector6> err(6);
  std::normal_distribution<double> g(0, 1);
  for (auto& e : err)
    for (int k = 0; k < 6; ++k) e[k] = (k < 3 ? 0.005 : 0.001) * g(rng);
  RobotModel real = apply_origin_errors(nominal, err);
  auto data = temp("cal.csv");
  auto out = temp("cal_model.json");
  {
    std::ofstream f(data);
    for (int k = 0; k < 40; ++k) {
      JointVector q = random_q(real, rng);
      Pose T = forward_kinematics(real, q);
      for (int i = 0; i < 6; ++i) f << std::setprecision(17) << q[i] << ",";
      f << T.p.x() << "," << T.p.y() << "," << T.p.z() << "\n";
    }
  }
  Process r =
      run("calibrate " + assembly("arm6") + " --data " + data.string() + " -o " + out.string());
  ASSERT_EQ(r.status, 0) << r.out;
  json j = json::parse(r.out);
  EXPECT_GT(j["rms_before_m"].get<double>(), 1e-3);
  EXPECT_LT(j["rms_after_m"].get<double>(), 1e-8);
  RobotModel corrected = RobotModel::load_file(out);
  for (int k = 0; k < 20; ++k) {
    JointVector q = random_q(real, rng);
    EXPECT_LT((forward_kinematics(corrected, q).p - forward_kinematics(real, q).p).norm(), 1e-6);
  }
  std::filesystem::remove(data);
  std::filesystem::remove(out);
}

TEST(CellvisorKin, BenchPrintsOneJsonLine) {
  Process r = run("bench " + assembly("scara4") + " --targets 200");
  ASSERT_EQ(r.status, 0) << r.out;
  ASSERT_EQ(std::count(r.out.begin(), r.out.end(), '\n'), 1);
  json j = json::parse(r.out);
  for (const char* k :
       {"fk_ns", "jacobian_ns", "rnea_ns", "ik_success", "ik_mean_us", "ik_median_us", "ik_p99_us"})
    EXPECT_TRUE(j.contains(k)) << k;
  EXPECT_GT(j["fk_ns"].get<double>(), 0.0);
  EXPECT_GE(j["ik_success"].get<double>(), 0.99);
  EXPECT_EQ(j["ik_targets"], 200);
}

TEST(CellvisorKin, ErrorsNameTheFileAndExitNonZero) {
  auto bad = temp("bad.json");
  {
    std::ofstream f(bad);
    f << R"({"name": "x", "joints": [{"name": "a", "type": "revolute", "origin": {}, "axis": [0, 0, 2],
            "limits": [-1, 1], "mass": 1, "com": [0, 0, 0], "inertia": [1, 1, 1, 0, 0, 0]}]})";
  }
  Process r = run("fk " + bad.string() + " 0");
  std::filesystem::remove(bad);
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.out.find(bad.string() + "#/joints/0/axis: axis is not a unit vector"),
            std::string::npos)
      << r.out;
  r = run("fk " + assembly("serial7") + " 1 2");
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.out.find("expected 7 values, got 2"), std::string::npos);
}

TEST(CellvisorKin, WorkspaceCountsTheReachablePointsOfAClosedChainRobot) {
  auto points = temp("planar_ws.csv");
  Process r = run("workspace " + assembly("planar3rrr") + " --step 0.02 --points " + points.string());
  ASSERT_EQ(r.status, 0) << r.out;
  json j = json::parse(r.out);
  std::ifstream in(points);
  std::stringstream text;
  text << in.rdbuf();
  auto rows = csv(text.str());
  ASSERT_EQ(rows.size(), j["points"].get<std::size_t>());
  EXPECT_NEAR(j["area_m2"].get<double>(), static_cast<double>(rows.size()) * 0.02 * 0.02, 1e-12);
  // Inside the circle the legs span (base joints 0.40 m out, 0.64 m long) and in the plane.
  EXPECT_GT(rows.size(), 100u);
  ParallelModel m = ParallelModel::load_file(assembly("planar3rrr"));
  ParallelIk ik(m);
  for (std::size_t k = 0; k < rows.size(); k += 37) {
    ASSERT_EQ(rows[k].size(), 3u);
    EXPECT_NEAR(rows[k][2], m.home().p.z(), 1e-12);
    EXPECT_LT(std::hypot(rows[k][0], rows[k][1]), 0.40 + 0.64);
    auto s = ik.solve_centred(Pose{m.home().R, Vector3(rows[k][0], rows[k][1], rows[k][2])});
    EXPECT_TRUE(s.ok) << s.reason;
  }
  std::filesystem::remove(points);
  // Turned by a yaw the platform reaches another set of points; Robot B's is a volume.
  Process turned = run("workspace " + assembly("planar3rrr") + " --step 0.02 --orientation 0 0 1.2");
  ASSERT_EQ(turned.status, 0) << turned.out;
  EXPECT_NE(json::parse(turned.out)["points"], j["points"]);
  Process b = run("workspace " + assembly("rrrs6") + " --step 0.04");
  ASSERT_EQ(b.status, 0) << b.out;
  EXPECT_GT(json::parse(b.out)["volume_m3"].get<double>(), 0.0);
  Process serial = run("workspace " + assembly("serial7"));
  EXPECT_EQ(serial.status, 1);
  EXPECT_NE(serial.out.find("not a closed-chain assembly"), std::string::npos) << serial.out;
}
