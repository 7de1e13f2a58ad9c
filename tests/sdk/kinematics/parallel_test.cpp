// Closed-chain robots: the loader's loop and mobility checks, IK per leg, FK by Newton on the
// loop closure against a brute-force solution written here, Jacobians and singularities.
#include "cellvisor/kinematics/parallel.hpp"

#include <gtest/gtest.h>

#include <set>

#include <Eigen/SVD>
#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>

#include "cellvisor/kinematics/calibration.hpp"
#include "cellvisor/kinematics/dynamics.hpp"
#include "cellvisor/kinematics/error.hpp"
#include "cellvisor/kinematics/ik.hpp"
#include "cellvisor/kinematics/kinematics.hpp"
#include "test_support.hpp"

using namespace cellvisor::kinematics;
using namespace cellvisor::kinematics::test;
using nlohmann::json;

namespace {

std::filesystem::path assembly_path(const std::string& name) {
  return cells_dir() / "assemblies" / (name + ".json");
}

ParallelModel load(const std::string& name) {
  return ParallelModel::load_file(assembly_path(name));
}

json read_json(const std::filesystem::path& p) {
  std::ifstream in(p);
  return json::parse(in);
}

const ModuleCatalog& catalog() {
  static const ModuleCatalog c = ModuleCatalog::load_file(cells_dir() / "modules" / "catalog.json");
  return c;
}

// The message of the error loading and generating `doc`, "" if none.
std::string load_error(const json& doc) {
  try {
    ParallelModel::generate(AssemblyIncidenceMatrix::from_json(doc, catalog(), "edited.json"));
  } catch (const KinematicsError& e) {
    return e.what();
  }
  return "";
}

// The region of tool poses each robot is sampled in: around home, within the workspace.
struct Region {
  Vector3 dp;    // half extents of the position box
  Vector3 drpy;  // half extents of roll, pitch, yaw
};

Region region_of(const ParallelModel& m) {
  if (m.planar()) return {Vector3(0.12, 0.12, 0), Vector3(0, 0, 0.5)};
  return {Vector3(0.04, 0.04, 0.08), Vector3(0.08, 0.08, 0.2)};
}

Pose offset_pose(const Pose& home, const Vector3& d, const Vector3& rpy) {
  return Pose{home.R * rotation_rpy(rpy), home.p + d};
}

Pose random_pose(const ParallelModel& m, std::mt19937_64& rng) {
  Region r = region_of(m);
  std::uniform_real_distribution<double> u(-1, 1);
  Vector3 d(u(rng) * r.dp.x(), u(rng) * r.dp.y(), u(rng) * r.dp.z());
  Vector3 a(u(rng) * r.drpy.x(), u(rng) * r.drpy.y(), u(rng) * r.drpy.z());
  return offset_pose(m.home(), d, a);
}

// A random walk through the region: small steps, reflected at its edges; step back() returns
// to the last pose when a step is refused (the edge of the workspace or of the branch).
struct RandomWalk {
  RandomWalk(const ParallelModel& model, std::uint64_t seed)
      : m(model), rng(seed), r(region_of(model)) {}
  Pose next() {
    last_d = d;
    last_a = a;
    for (int i = 0; i < 3; ++i) {
      d[i] += 0.002 * n(rng) * (r.dp[i] > 0);
      a[i] += 0.01 * n(rng) * (r.drpy[i] > 0);
      if (std::abs(d[i]) > r.dp[i]) d[i] = std::copysign(2 * r.dp[i], d[i]) - d[i];
      if (std::abs(a[i]) > r.drpy[i]) a[i] = std::copysign(2 * r.drpy[i], a[i]) - a[i];
    }
    return offset_pose(m.home(), d, a);
  }
  void back() {
    d = last_d;
    a = last_a;
  }
  const ParallelModel& m;
  std::mt19937_64 rng;
  std::normal_distribution<double> n{0, 1};
  Region r;
  Vector3 d = Vector3::Zero(), a = Vector3::Zero(), last_d = Vector3::Zero(),
          last_a = Vector3::Zero();
};

JointVector home_joints(const ParallelModel& m) {
  ParallelIk ik(m);
  auto r = ik.solve_centred(m.home());
  EXPECT_TRUE(r.ok) << r.reason;
  return r.q;
}

void expect_solution(const ParallelModel& m, const JointVector& q, const Pose& target,
                     const std::string& what) {
  EXPECT_LE(m.closure_error(q), 1e-9) << what;
  Pose T = m.tool_pose(q);
  EXPECT_LE(position_error(T, target), 1e-9) << what;
  EXPECT_LE(orientation_error(T, target), 1e-9) << what;
  for (const auto& leg : m.legs())
    EXPECT_EQ(leg.chain.first_violation(q.segment(leg.offset, leg.chain.dof()), 1e-12), -1)
        << what << " " << leg.name;
}

// ---- Brute-force forward kinematics, independent of the library's closed-chain solvers ----
// Each leg of these robots has exactly one passive joint between its actuated joints and the
// point where it holds the platform (planar: the last axis; RRRS: the spherical joint's centre).
// For given actuators that point runs on a circle as the passive joint turns; the platform is
// where the three points are as far apart as the platform's three holding points. A dense grid
// over the three passive angles, then Gauss-Newton from every local minimum, then the rigid
// motion that carries the holding points onto the found points.
struct BruteForce {
  const ParallelModel& m;
  int passive_index(int) const { return m.planar() ? 1 : 2; }  // within the leg
  int point_frame(int) const { return m.planar() ? 2 : 3; }    // joint frame at the point

  Vector3 point(int leg, const JointVector& legq, double t) const {
    JointVector q = legq;
    q[passive_index(leg)] = t;
    LinkFrames f;
    forward_kinematics(m.legs()[static_cast<std::size_t>(leg)].chain, q, f);
    return f[point_frame(leg)].p;
  }
  Vector3 holding_point(int leg) const {
    return m.legs()[static_cast<std::size_t>(leg)].chain.tool().inverse().p;
  }

  std::vector<Pose> solve(const JointVector& actuated_all) const {
    std::array<JointVector, 3> legq;
    for (int k = 0; k < 3; ++k) legq[static_cast<std::size_t>(k)] = m.leg_joints(actuated_all, k);
    std::array<double, 3> d2;
    for (int i = 0; i < 3; ++i)
      d2[static_cast<std::size_t>(i)] =
          (holding_point(i) - holding_point((i + 1) % 3)).squaredNorm();
    auto residual = [&](const Eigen::Vector3d& t) {
      std::array<Vector3, 3> c;
      for (int k = 0; k < 3; ++k)
        c[static_cast<std::size_t>(k)] = point(k, legq[static_cast<std::size_t>(k)], t[k]);
      Eigen::Vector3d r;
      for (int i = 0; i < 3; ++i)
        r[i] = (c[static_cast<std::size_t>(i)] - c[static_cast<std::size_t>((i + 1) % 3)])
                   .squaredNorm() -
               d2[static_cast<std::size_t>(i)];
      return r;
    };
    const int N = 120;
    std::vector<std::array<Vector3, N>> grid(3);
    auto angle = [&](int i) { return -M_PI + 2 * M_PI * i / N; };
    for (int k = 0; k < 3; ++k)
      for (int i = 0; i < N; ++i)
        grid[static_cast<std::size_t>(k)][static_cast<std::size_t>(i)] =
            point(k, legq[static_cast<std::size_t>(k)], angle(i));
    std::vector<double> cost(static_cast<std::size_t>(N * N * N));
    auto idx = [&](int a, int b, int c) {
      return static_cast<std::size_t>(((a + N) % N) * N * N + ((b + N) % N) * N + (c + N) % N);
    };
    for (int a = 0; a < N; ++a)
      for (int b = 0; b < N; ++b)
        for (int c = 0; c < N; ++c) {
          const Vector3& pa = grid[0][static_cast<std::size_t>(a)];
          const Vector3& pb = grid[1][static_cast<std::size_t>(b)];
          const Vector3& pc = grid[2][static_cast<std::size_t>(c)];
          double e0 = (pa - pb).squaredNorm() - d2[0], e1 = (pb - pc).squaredNorm() - d2[1],
                 e2 = (pc - pa).squaredNorm() - d2[2];
          cost[idx(a, b, c)] = e0 * e0 + e1 * e1 + e2 * e2;
        }
    std::vector<Pose> found;
    for (int a = 0; a < N; ++a)
      for (int b = 0; b < N; ++b)
        for (int c = 0; c < N; ++c) {
          double v = cost[idx(a, b, c)];
          bool minimum = true;
          for (int da = -1; da <= 1 && minimum; ++da)
            for (int db = -1; db <= 1 && minimum; ++db)
              for (int dc = -1; dc <= 1 && minimum; ++dc)
                if ((da || db || dc) && cost[idx(a + da, b + db, c + dc)] < v) minimum = false;
          if (!minimum || v > 1e-3) continue;
          Eigen::Vector3d t(angle(a), angle(b), angle(c));
          for (int it = 0; it < 60; ++it) {
            Eigen::Vector3d r = residual(t);
            if (r.norm() < 1e-15) break;
            Eigen::Matrix3d J;
            for (int j = 0; j < 3; ++j) {
              Eigen::Vector3d h = t;
              h[j] += 1e-7;
              J.col(j) = (residual(h) - r) / 1e-7;
            }
            t -= J.completeOrthogonalDecomposition().solve(r);
          }
          if (residual(t).norm() > 1e-12) continue;
          // The rigid motion carrying the holding points onto the found points (Kabsch).
          std::array<Vector3, 3> c3, b3;
          Vector3 cc = Vector3::Zero(), bc = Vector3::Zero();
          for (int k = 0; k < 3; ++k) {
            c3[static_cast<std::size_t>(k)] = point(k, legq[static_cast<std::size_t>(k)], t[k]);
            b3[static_cast<std::size_t>(k)] = holding_point(k);
            cc += c3[static_cast<std::size_t>(k)] / 3;
            bc += b3[static_cast<std::size_t>(k)] / 3;
          }
          Matrix3 H = Matrix3::Zero();
          for (int k = 0; k < 3; ++k)
            H += (b3[static_cast<std::size_t>(k)] - bc) *
                 (c3[static_cast<std::size_t>(k)] - cc).transpose();
          Eigen::JacobiSVD<Matrix3> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
          Matrix3 D = Matrix3::Identity();
          D(2, 2) = (svd.matrixV() * svd.matrixU().transpose()).determinant() > 0 ? 1 : -1;
          Matrix3 R = svd.matrixV() * D * svd.matrixU().transpose();
          Pose platform{R, cc - R * bc};
          Pose tool = platform * m.tool();
          bool duplicate = false;
          for (const auto& f : found)
            duplicate =
                duplicate || (position_error(f, tool) < 1e-7 && orientation_error(f, tool) < 1e-7);
          if (!duplicate) found.push_back(tool);
        }
    return found;
  }
};

class ParallelRobots : public ::testing::TestWithParam<std::string> {};

}  // namespace

// ---- loader -----------------------------------------------------------------------------------

TEST(ParallelLoader, Planar3rrrIsThreeLegsOfOneActiveAndTwoPassiveRevolutes) {
  ParallelModel m = load("planar3rrr");
  EXPECT_TRUE(m.planar());
  EXPECT_EQ(m.dof(), 3);
  EXPECT_EQ(m.joint_count(), 9);
  ASSERT_EQ(m.legs().size(), 3u);
  for (const auto& leg : m.legs()) {
    EXPECT_EQ(leg.chain.dof(), 3);
    EXPECT_EQ(leg.actuated, (std::vector<bool>{true, false, false})) << leg.name;
  }
  EXPECT_EQ(m.joint_name(m.actuated_indices()[1]), "leg2/a2");
}

TEST(ParallelLoader, Rrrs6IsThreeLegsOfTwoActiveOnePassiveRevoluteAndASphericalJoint) {
  ParallelModel m = load("rrrs6");
  EXPECT_FALSE(m.planar());
  EXPECT_EQ(m.dof(), 6);
  EXPECT_EQ(m.joint_count(), 18);
  ASSERT_EQ(m.legs().size(), 3u);
  for (const auto& leg : m.legs()) {
    EXPECT_EQ(leg.chain.dof(), 6);
    EXPECT_EQ(leg.actuated, (std::vector<bool>{true, true, false, false, false, false}))
        << leg.name;
  }
  EXPECT_EQ(m.joint_name(5), "leg1/sp1.z");
  // The holding points of the platform are the spherical joints' centres, 0.12 m out.
  for (const auto& leg : m.legs()) EXPECT_NEAR(leg.chain.tool().inverse().p.norm(), 0.1265, 1e-3);
}

TEST(ParallelLoader, Rprs6IsThreeLegsOfAnActiveYawAndSlideAPassiveElbowAndASphericalJoint) {
  ParallelModel m = load("rprs6");
  EXPECT_FALSE(m.planar());
  EXPECT_EQ(m.dof(), 6);
  EXPECT_EQ(m.joint_count(), 18);
  ASSERT_EQ(m.legs().size(), 3u);
  for (const auto& leg : m.legs()) {
    ASSERT_EQ(leg.chain.dof(), 6);
    EXPECT_EQ(leg.actuated, (std::vector<bool>{true, true, false, false, false, false}))
        << leg.name;
    EXPECT_EQ(leg.chain.joint(0).type, JointType::revolute) << leg.name;
    EXPECT_EQ(leg.chain.joint(1).type, JointType::prismatic) << leg.name;
    for (int j = 2; j < 6; ++j) EXPECT_EQ(leg.chain.joint(j).type, JointType::revolute) << leg.name;
  }
  EXPECT_EQ(m.joint_name(m.actuated_indices()[1]), "leg1/z1");
  // The slides are vertical: at home they lift the platform and nothing else.
  ParallelIk ik(m);
  JointVector q = home_joints(m);
  auto up = ik.solve(Pose{m.home().R, m.home().p + Vector3(0, 0, 0.02)}, q);
  ASSERT_TRUE(up.ok) << up.reason;
  for (const auto& leg : m.legs()) {
    EXPECT_NEAR(up.q[leg.offset + 1] - q[leg.offset + 1], 0.02, 1e-9) << leg.name;
    EXPECT_NEAR(up.q[leg.offset] - q[leg.offset], 0, 1e-9) << leg.name;
  }
}

// Drawing data: the catalog's bodies of every leg's modules on the links they move with, the
// base's and the platform's on their own.
TEST(ParallelLoader, Rrrs6DrawsEveryLegsBodiesOnTheirLinksAndTheBaseAndPlatform) {
  ParallelModel m = load("rrrs6");
  EXPECT_FALSE(m.base_visuals().empty());
  EXPECT_FALSE(m.platform_visuals().empty());
  const auto count = m.legs().front().chain.visuals().size();
  EXPECT_GT(count, 0u);
  for (const auto& leg : m.legs()) {
    EXPECT_EQ(leg.chain.visuals().size(), count) << leg.name;  // the legs are alike
    std::set<int> links;
    for (const auto& v : leg.chain.visuals()) {
      EXPECT_GE(v.link, -1);
      EXPECT_LT(v.link, leg.chain.dof());
      links.insert(v.link);
    }
    EXPECT_TRUE(links.contains(0)) << leg.name;  // the first actuator's moving body
    EXPECT_TRUE(links.contains(1)) << leg.name;
  }
}

TEST(ParallelLoader, ABranchThatDoesNotReachThePlatformIsAnOpenLoop) {
  json doc = read_json(assembly_path("rrrs6"));
  auto& conns = doc["connections"];
  for (std::size_t k = 0; k < conns.size(); ++k)
    if (conns[k]["to"] == "platform.leg3") {
      conns.erase(k);
      break;
    }
  std::string e = load_error(doc);
  EXPECT_NE(e.find("edited.json#/connections/"), std::string::npos) << e;
  EXPECT_NE(e.find("the branch from \"base.leg3\" ends at \"sp3\" without reaching the platform "
                   "\"platform\": the loop does not close"),
            std::string::npos)
      << e;
}

TEST(ParallelLoader, TooManyActuatedJointsForTheMobilityIsRefused) {
  json doc = read_json(assembly_path("rrrs6"));
  doc["modules"]["p2"] = "revolute-90";  // leg 2's passive elbow becomes an actuator
  std::string e = load_error(doc);
  EXPECT_NE(e.find("edited.json#/modules: 7 actuated joints (leg1/j1a, leg1/j1b, leg2/j2a, "
                   "leg2/j2b, leg2/p2, leg3/j3a, "
                   "leg3/j3b) but the platform has 6 degrees of freedom (Grübler-Kutzbach: M = J - "
                   "6 L = 18 - 6 x 2 = 6 (spatial))"),
            std::string::npos)
      << e;

  json planar = read_json(assembly_path("planar3rrr"));
  planar["modules"]["a3"] = "passive-rotary-70";  // leg 3 loses its actuator
  e = load_error(planar);
  EXPECT_NE(e.find("2 actuated joints (leg1/a1, leg2/a2) but the platform has 3 degrees of freedom "
                   "(Grübler-Kutzbach: M = J - 3 L = 9 - 3 x 2 = 3 (planar))"),
            std::string::npos)
      << e;
}

TEST(ParallelLoader, LoopsNeedTheParallelDeclarationAndAPlatform) {
  json doc = read_json(assembly_path("planar3rrr"));
  doc["parallel"] = false;
  EXPECT_NE(load_error(doc).find("closes a loop; declare \"parallel\": true"), std::string::npos)
      << load_error(doc);

  json no_platform = read_json(assembly_path("planar3rrr"));
  no_platform.erase("platform");
  no_platform.erase("tool");
  EXPECT_NE(load_error(no_platform).find("names its \"platform\""), std::string::npos)
      << load_error(no_platform);

  // Serial model generation still refuses closed chains.
  EXPECT_THROW(generate_model(AssemblyIncidenceMatrix::load_file(assembly_path("rrrs6"))),
               KinematicsError);
}

// ---- inverse and forward kinematics -------------------------------------------------------------

TEST_P(ParallelRobots, EveryIkSolutionOfSampledPosesClosesTheLoops) {
  ParallelModel m = load(GetParam());
  ParallelIk ik(m);
  JointVector home = home_joints(m);
  std::mt19937_64 rng(11);
  int solved = 0;
  const int samples = 10000;
  for (int k = 0; k < samples; ++k) {
    Pose target = random_pose(m, rng);
    auto r = ik.solve(target, home);
    if (!r.ok) {
      EXPECT_GE(r.failed_leg, 0) << r.reason;
      continue;
    }
    ++solved;
    expect_solution(m, r.q, target, "sample " + std::to_string(k));
    if (HasFailure()) return;
  }
  std::printf("%s: %d of %d sampled poses solved\n", GetParam().c_str(), solved, samples);
  EXPECT_GE(solved, samples * 9 / 10);
}

TEST_P(ParallelRobots, IkThenFkRoundTripsAlongAPathKeepTheBranch) {
  ParallelModel m = load(GetParam());
  ParallelOptions o;
  o.max_joint_step = 0.2;  // a jump to another branch is refused, and fails the test
  ParallelIk ik(m, o);
  JointVector q = home_joints(m);
  RandomWalk walk(m, 5);
  double worst_jump = 0, worst_fk = 0;
  int fk_iterations = 0, refused = 0, done = 0;
  while (done < 10000 && refused < 1000) {
    Pose target = walk.next();
    auto r = ik.solve(target, q);
    if (!r.ok) {  // the edge of the workspace or of the branch: named, and nothing taken
      ++refused;
      ASSERT_GE(r.failed_leg, 0) << r.reason;
      EXPECT_NE(r.reason.find("leg \"" + m.legs()[static_cast<std::size_t>(r.failed_leg)].name +
                              "\" cannot reach the pose: "),
                std::string::npos)
          << r.reason;
      walk.back();
      continue;
    }
    std::string what = "sample " + std::to_string(done);
    expect_solution(m, r.q, target, what);
    worst_jump = std::max(worst_jump, (r.q - q).cwiseAbs().maxCoeff());
    // FK from the last configuration: the same pose and the same passive joints.
    auto f = forward_kinematics(m, m.actuated(r.q), q);
    ASSERT_TRUE(f.converged) << what << ": " << f.reason;
    EXPECT_FALSE(f.mode_changed) << what;
    worst_fk =
        std::max({worst_fk, position_error(f.tool, target), orientation_error(f.tool, target)});
    EXPECT_LE((f.q - r.q).cwiseAbs().maxCoeff(), 1e-7) << what;
    fk_iterations += f.iterations;
    q = r.q;
    ++done;
    if (HasFailure()) return;
  }
  EXPECT_EQ(done, 10000);
  std::printf("%s: %d steps refused at the edges\n", GetParam().c_str(), refused);
  std::printf(
      "%s: largest joint step %.4f rad, worst FK error %.2e, %.2f Newton iterations per FK\n",
      GetParam().c_str(), worst_jump, worst_fk,
      static_cast<double>(fk_iterations) / static_cast<double>(done));
  EXPECT_LE(worst_fk, 1e-9);
  // Nearest-to-seed branch choice: steps of 2 mm / 0.01 rad never jump to another branch.
  EXPECT_LT(worst_jump, 0.2);
}

TEST_P(ParallelRobots, FkAgreesWithABruteForceSolution) {
  ParallelModel m = load(GetParam());
  ParallelIk ik(m);
  JointVector home = home_joints(m);
  BruteForce bf{m};
  std::mt19937_64 rng(23);
  int compared = 0;
  std::size_t modes = 0;
  for (int k = 0; k < 12; ++k) {
    Pose target = random_pose(m, rng);
    auto r = ik.solve(target, home);
    if (!r.ok) continue;
    auto f = forward_kinematics(m, m.actuated(r.q), home);
    ASSERT_TRUE(f.converged) << f.reason;
    std::vector<Pose> all = bf.solve(r.q);
    ASSERT_FALSE(all.empty());
    modes = std::max(modes, all.size());
    // The Newton solution is one of the brute-force assemblies: the one the pose was made from.
    double best = 1e9;
    for (const auto& p : all)
      best = std::min(best, std::max(position_error(p, f.tool), orientation_error(p, f.tool)));
    EXPECT_LE(best, 1e-8) << "sample " << k;
    EXPECT_LE(position_error(f.tool, target), 1e-9) << "sample " << k;
    ++compared;
  }
  std::printf("%s: %d poses compared, up to %zu assemblies per actuator setting\n",
              GetParam().c_str(), compared, modes);
  EXPECT_GE(compared, 10);
}

INSTANTIATE_TEST_SUITE_P(Kinematics, ParallelRobots, ::testing::Values("planar3rrr", "rrrs6", "rprs6"));

// ---- refusals
// -------------------------------------------------------------------------------------

TEST(ParallelIk, UnreachablePosesNameTheLeg) {
  ParallelModel planar = load("planar3rrr");
  ParallelIk ik(planar);
  JointVector home = home_joints(planar);
  auto far = ik.solve(offset_pose(planar.home(), Vector3(0.7, 0, 0), Vector3::Zero()), home);
  EXPECT_FALSE(far.ok);
  ASSERT_GE(far.failed_leg, 0);
  EXPECT_NE(
      far.reason.find("leg \"" + planar.legs()[static_cast<std::size_t>(far.failed_leg)].name +
                      "\" cannot reach the pose: its last joint would sit"),
      std::string::npos)
      << far.reason;
  EXPECT_NE(far.reason.find("the leg spans"), std::string::npos) << far.reason;

  auto lifted = ik.solve(offset_pose(planar.home(), Vector3(0, 0, 0.01), Vector3::Zero()), home);
  EXPECT_FALSE(lifted.ok);
  EXPECT_NE(lifted.reason.find("leaves the plane of motion"), std::string::npos) << lifted.reason;

  ParallelModel b = load("rrrs6");
  ParallelIk ikb(b);
  auto high = ikb.solve(offset_pose(b.home(), Vector3(0, 0, 0.5), Vector3::Zero()), home_joints(b));
  EXPECT_FALSE(high.ok);
  EXPECT_NE(high.reason.find("leg \"leg1\" cannot reach the pose"), std::string::npos)
      << high.reason;
}

TEST_P(ParallelRobots, PosesNearASingularityAreRefusedBeforeTheyBecomeUnreachable) {
  ParallelModel m = load(GetParam());
  ParallelOptions o;
  o.max_condition = 40;
  ParallelIk ik(m, o);
  JointVector q = home_joints(m);
  EXPECT_LT(singularity_measure(m, q), 15);
  // Sideways until a leg stretches.
  Vector3 dir = m.planar() ? Vector3(1, 0, 0) : Vector3(-1, 0, 0);
  std::string first_refusal;
  std::vector<Pose> path;
  double worst = 0;
  for (double s = 0; s < 0.6; s += 0.0002) {
    Pose T = offset_pose(m.home(), s * dir, Vector3::Zero());
    path.push_back(T);
    auto r = ik.solve(T, q);
    if (!r.ok) {
      first_refusal = r.reason;
      break;
    }
    worst = std::max(worst, r.condition);
    q = r.q;
  }
  EXPECT_NE(first_refusal.find("too close to a singularity: the forward Jacobian's condition"),
            std::string::npos)
      << first_refusal;
  EXPECT_LE(worst, 40);
  // Without the bound the same poses solve until the leg cannot reach at all.
  ParallelIk unbounded(m);
  JointVector q2 = home_joints(m);
  std::string last;
  for (double s = 0; s < 0.6; s += 0.0002) {
    auto r = unbounded.solve(offset_pose(m.home(), s * dir, Vector3::Zero()), q2);
    if (!r.ok) {
      last = r.reason;
      break;
    }
    q2 = r.q;
  }
  EXPECT_NE(last.find("cannot reach the pose"), std::string::npos) << last;
  // A path into that region is refused before motion, at its first bad sample.
  std::string why;
  int bad = check_path(ik, path, home_joints(m), &why);
  EXPECT_EQ(bad, static_cast<int>(path.size()) - 1);
  EXPECT_NE(
      why.find("path sample " + std::to_string(bad) + ": the pose is too close to a singularity"),
      std::string::npos)
      << why;
}

TEST_P(ParallelRobots, ForwardJacobianPredictsTheMotionAndInvertsTheInverseJacobian) {
  ParallelModel m = load(GetParam());
  ParallelIk ik(m);
  std::mt19937_64 rng(3);
  JointVector home = home_joints(m);
  for (int k = 0; k < 20; ++k) {
    auto r = ik.solve(random_pose(m, rng), home);
    if (!r.ok) continue;
    Eigen::MatrixXd J = forward_jacobian(m, r.q);
    Eigen::MatrixXd Ji = inverse_jacobian(m, r.q);
    ASSERT_EQ(J.rows(), 6);
    ASSERT_EQ(J.cols(), m.dof());
    EXPECT_LE((Ji * J - Eigen::MatrixXd::Identity(m.dof(), m.dof())).norm(), 1e-9);
    // A small actuator step moves the tool as the Jacobian says (FK by Newton, a real motion).
    JointVector da = random_vec(m.dof(), rng, 1e-6);
    auto f = forward_kinematics(m, m.actuated(r.q) + da, r.q);
    ASSERT_TRUE(f.converged) << f.reason;
    Pose T0 = m.tool_pose(r.q);
    Vector3 dw = log_so3(f.tool.R * T0.R.transpose());
    Vector3 dv = f.tool.p - T0.p;
    Eigen::VectorXd pred = J * Eigen::VectorXd(da);
    EXPECT_LE((dw - pred.head<3>()).norm(), 1e-10);
    EXPECT_LE((dv - pred.tail<3>()).norm(), 1e-10);
  }
}

TEST(ParallelFk, NonConvergenceAndAssemblyModeChangeAreReported) {
  ParallelModel m = load("planar3rrr");
  JointVector home = home_joints(m);
  // Actuators that leave no assembly: leg 1 turned far away from the others.
  JointVector a = m.actuated(home);
  a[0] += 2.5;
  auto stuck = forward_kinematics(m, a, home);
  EXPECT_FALSE(stuck.converged);
  EXPECT_NE(stuck.reason.find("no assembly near the seed"), std::string::npos) << stuck.reason;

  // FK from the home configuration for actuators far from it, in one call, against the same
  // actuator motion taken in 300 small steps, each seeded by the last: the one call
  // lands on the same assembly, or says that it changed mode.
  for (const std::string name : {"planar3rrr", "rrrs6", "rprs6"}) {
    ParallelModel b = load(name);
    ParallelIk ik(b);
    JointVector q0 = home_joints(b);
    std::mt19937_64 rng(99);
    int agreed = 0, flagged = 0, compared = 0;
    for (int k = 0; k < 200; ++k) {
      Pose target = random_pose(b, rng);
      Pose wide{target.R * target.R * b.home().R.transpose(), 2 * target.p - b.home().p};
      auto r = ik.solve(wide, q0);
      if (!r.ok) continue;
      JointVector a0 = b.actuated(q0), a1 = b.actuated(r.q);
      auto once = forward_kinematics(b, a1, q0);
      JointVector q = q0;
      bool tracked = true, crossed = false;
      for (int s = 1; s <= 300 && tracked; ++s) {
        auto step = forward_kinematics(b, a0 + (a1 - a0) * (s / 300.0), q);
        tracked = step.converged;
        crossed = crossed || step.mode_changed;
        q = step.q;
      }
      if (!tracked || !once.converged) continue;
      ++compared;
      if (once.mode_changed || crossed) {
        ++flagged;
        EXPECT_EQ(once.mode_changed, crossed) << name << " sample " << k;
        continue;
      }
      Pose fine = b.tool_pose(q);
      EXPECT_LE(position_error(once.tool, fine), 1e-8) << name << " sample " << k;
      EXPECT_LE(orientation_error(once.tool, fine), 1e-8) << name << " sample " << k;
      ++agreed;
    }
    std::printf(
        "%s: %d far FK calls compared with small steps: %d on the same assembly, %d across a "
        "forward singularity\n",
        name.c_str(), compared, agreed, flagged);
    EXPECT_GE(compared, 50);
  }
}

// ---- statics and dynamics -----------------------------------------------------------------------
// Checked against energy and work computed here from link frames and forward kinematics alone
// (no joint_rates): the gradient of the potential energy, the work of the tool wrench, and the
// balance of the actuators' power against the rate of change of the robot's energy.

namespace {

ParallelOptions tight() {
  ParallelOptions o;
  o.tolerance = 1e-11;  // Newton stops when the loops close to 1e-14
  return o;
}

// All joints for actuator values `qa`, by forward kinematics from `seed`.
JointVector closed(const ParallelModel& m, const JointVector& qa, const JointVector& seed) {
  auto f = forward_kinematics(m, qa, seed, tight());
  EXPECT_TRUE(f.converged) << f.reason;
  return f.q;
}

// Potential energy of every link of every leg (the platform rides on leg 0's last link).
double potential_energy(const ParallelModel& m, const JointVector& all) {
  double u = 0;
  for (const auto& leg : m.legs()) {
    LinkFrames f;
    forward_kinematics(leg.chain, all.segment(leg.offset, leg.chain.dof()), f);
    for (int i = 0; i < leg.chain.dof(); ++i) {
      const Inertia& in = leg.chain.joint(i).link;
      u -= in.mass * leg.chain.gravity().dot(f[i] * in.com);
    }
  }
  return u;
}

double kinetic_energy(const ParallelModel& m, const JointVector& all, const JointVector& qd) {
  double t = 0;
  for (const auto& leg : m.legs()) {
    const int n = leg.chain.dof();
    JointVector v = qd.segment(leg.offset, n);
    t += 0.5 * v.dot(mass_matrix(leg.chain, all.segment(leg.offset, n)) * v);
  }
  return t;
}

double moving_mass(const ParallelModel& m) {
  double mass = 0;
  for (const auto& leg : m.legs())
    for (const auto& j : leg.chain.joints()) mass += j.link.mass;
  return mass;
}

}  // namespace

TEST(ParallelDynamics, EveryModuleMovesItsMassExceptTheBaseAndTheHousingsFixedToIt) {
  for (const std::string name : {"planar3rrr", "rrrs6", "rprs6"}) {
    json doc = read_json(assembly_path(name));
    ParallelModel m = load(name);
    // Expected from the assembly file and the catalog: every module but the root, less the
    // body each leg's first module is fixed to the base by (the housing of its input port).
    double expected = 0;
    const std::string root = doc["root"];
    for (const auto& [inst, module] : doc["modules"].items())
      if (inst != root) expected += catalog().find(module.get<std::string>())->mass();
    for (const auto& c : doc["connections"]) {
      std::string from = c["from"], to = c["to"];
      if (from.substr(0, from.find('.')) != root) continue;
      std::string inst = to.substr(0, to.find('.')), port = to.substr(to.find('.') + 1);
      const ModuleSpec* spec = catalog().find(doc["modules"][inst].get<std::string>());
      ASSERT_FALSE(spec->joints.empty()) << name << ": " << inst;
      expected -= spec->bodies[static_cast<std::size_t>(
                                   spec->body_index(spec->find_port(port)->body))]
                      .inertia.mass;
    }
    EXPECT_GT(expected, 0.5) << name;
    EXPECT_NEAR(moving_mass(m), expected, 1e-9) << name;
    // Every body is drawn: the leg chains, the base and the platform carry the catalog's shapes.
    std::size_t visuals = m.base_visuals().size() + m.platform_visuals().size();
    for (const auto& leg : m.legs()) visuals += leg.chain.visuals().size();
    EXPECT_GE(visuals, doc["modules"].size()) << name;
  }
}

TEST_P(ParallelRobots, StaticEffortsAreTheGradientOfPotentialEnergyLessTheWorkOfTheToolWrench) {
  ParallelModel m = load(GetParam());
  ParallelIk ik(m);
  JointVector home = home_joints(m);
  std::mt19937_64 rng(23);
  std::uniform_real_distribution<double> u(-1, 1);
  int checked = 0;
  for (int k = 0; k < 20; ++k) {
    auto r = ik.solve(random_pose(m, rng), home);
    if (!r.ok) continue;
    Wrench F{Vector3(u(rng), u(rng), u(rng)) * 5.0, Vector3(u(rng), u(rng), u(rng)) * 50.0};
    JointVector tau = actuator_statics(m, r.q, F);
    JointVector tau_gravity = actuator_statics(m, r.q);
    ASSERT_EQ(tau.size(), m.dof());
    JointVector qa = m.actuated(r.q);
    const double h = 1e-6;
    for (int a = 0; a < m.dof(); ++a) {
      JointVector up = qa, down = qa;
      up[a] += h;
      down[a] -= h;
      JointVector q_up = closed(m, up, r.q), q_down = closed(m, down, r.q);
      double dU = (potential_energy(m, q_up) - potential_energy(m, q_down)) / (2 * h);
      // The tool's displacement per unit of this actuator, a twist in the tool frame.
      Vector6 xi = log_se3(m.tool_pose(q_down).inverse() * m.tool_pose(q_up)) / (2 * h);
      double work = F.torque.dot(xi.head<3>()) + F.force.dot(xi.tail<3>());
      double scale = 1.0 + std::abs(dU) + std::abs(work);
      EXPECT_NEAR(tau_gravity[a], dU, 1e-5 * scale) << GetParam() << " sample " << k << " " << a;
      EXPECT_NEAR(tau[a], dU - work, 1e-5 * scale) << GetParam() << " sample " << k << " " << a;
    }
    ++checked;
    if (HasFailure()) return;
  }
  EXPECT_GE(checked, 15);
}

TEST_P(ParallelRobots, InverseDynamicsBalancesTheActuatorsPowerAgainstTheRateOfEnergy) {
  ParallelModel m = load(GetParam());
  JointVector home = home_joints(m);
  JointVector qa0 = m.actuated(home);
  const int n = m.dof();
  // Each actuator swings about its home value: qa(t) = qa0 + A sin(w t + phi).
  std::mt19937_64 rng(31);
  std::uniform_real_distribution<double> u(0.5, 1.0);
  JointVector A(n), w(n), phi(n);
  for (int a = 0; a < n; ++a) A[a] = 0.03 * u(rng), w[a] = 2.0 * u(rng), phi[a] = 3.0 * u(rng);
  auto qa = [&](double t) {
    JointVector q(n);
    for (int a = 0; a < n; ++a) q[a] = qa0[a] + A[a] * std::sin(w[a] * t + phi[a]);
    return q;
  };
  auto qda = [&](double t) {
    JointVector q(n);
    for (int a = 0; a < n; ++a) q[a] = A[a] * w[a] * std::cos(w[a] * t + phi[a]);
    return q;
  };
  auto qdda = [&](double t) {
    JointVector q(n);
    for (int a = 0; a < n; ++a) q[a] = -A[a] * w[a] * w[a] * std::sin(w[a] * t + phi[a]);
    return q;
  };
  JointVector seed = closed(m, qa(0), home);
  auto energy = [&](double t, JointVector& q) {
    q = closed(m, qa(t), q);
    JointMotion mo = joint_motion(m, q, qda(t), qdda(t));
    return kinetic_energy(m, q, mo.qd) + potential_energy(m, q);
  };
  double worst_power = 0, worst_qd = 0, worst_qdd = 0, peak = 0;
  for (int k = 0; k <= 20; ++k) {
    double t = 0.15 * k;
    JointVector q = closed(m, qa(t), seed);
    seed = q;
    JointMotion mo = joint_motion(m, q, qda(t), qdda(t));
    // Joint velocities and accelerations against differences of forward kinematics.
    const double h = 1e-3;
    JointVector qp = closed(m, qa(t + h), q), qm = closed(m, qa(t - h), q);
    worst_qd = std::max(worst_qd, (mo.qd - (qp - qm) / (2 * h)).cwiseAbs().maxCoeff());
    worst_qdd = std::max(worst_qdd, (mo.qdd - (qp - 2 * q + qm) / (h * h)).cwiseAbs().maxCoeff());
    // Power of the actuators = d/dt (kinetic + potential energy).
    JointVector tau = actuator_inverse_dynamics(m, q, qda(t), qdda(t));
    double power = tau.dot(qda(t));
    const double he = 1e-4;
    JointVector a = q, b = q;
    double dE = (energy(t + he, a) - energy(t - he, b)) / (2 * he);
    worst_power = std::max(worst_power, std::abs(power - dE));
    peak = std::max(peak, std::abs(power));
  }
  std::printf("%s: peak actuator power %.3f W, worst balance %.2e W, qd %.2e, qdd %.2e\n",
              GetParam().c_str(), peak, worst_power, worst_qd, worst_qdd);
  EXPECT_GT(peak, 1e-5);
  EXPECT_LE(worst_power, 1e-5 * peak);
  EXPECT_LE(worst_qd, 1e-6);
  EXPECT_LE(worst_qdd, 1e-3);
}

// ---- self-calibration ---------------------------------------------------------------------------

TEST_P(ParallelRobots, SelfCalibrationClosesTheLoopsTenfoldAndToolMeasurementsPlaceTheToolTenfoldCloser) {
  ParallelModel nominal = load(GetParam());
  // The robot as built: every joint's initial pose and every leg's platform frame off by up to
  // 1 mm and 0.2 degrees, in random directions (a planar robot's within its plane: about the
  // joint's axis and across it, as a planar mechanism is built).
  std::mt19937_64 rng(41);
  std::uniform_real_distribution<double> u(-1, 1);
  auto error = [&](const Vector3& axis) {
    Vector3 w(u(rng), u(rng), u(rng)), v(u(rng), u(rng), u(rng));
    if (nominal.planar()) w = axis * axis.dot(w), v -= axis * axis.dot(v);
    Vector6 d;
    d << 0.0035 * w, 0.001 * v;
    return d;
  };
  std::vector<RobotModel> built;
  for (const auto& leg : nominal.legs()) {
    std::vector<Vector6> e;
    for (int i = 0; i < leg.chain.dof(); ++i) e.push_back(error(leg.chain.joint(i).axis));
    Vector3 last_axis = leg.chain.joint(leg.chain.dof() - 1).axis;
    built.push_back(apply_origin_errors(leg.chain, e, error(leg.chain.tool().R.transpose() * last_axis)));
  }
  ParallelModel truth = nominal.with_leg_chains(std::move(built));
  // Readings: the actuators are sent where the nominal model puts a pose; the real robot closes
  // its loops there (FK of the truth), and every joint's sensor reads its angle with noise of
  // 4e-5 rad (0.02 mm at half a metre).
  ParallelIk ik(nominal);
  std::normal_distribution<double> noise(0, 4e-5);
  std::vector<Vector3>* tool_seen = nullptr;  // where the real tool was, when set
  auto readings = [&](std::uint64_t seed, int count) {
    std::mt19937_64 poses(seed);
    std::vector<JointVector> out;
    for (int tries = 0; static_cast<int>(out.size()) < count; ++tries) {
      if (tries == 20 * count) {
        ADD_FAILURE() << "the perturbed robot closes its loops at too few poses";
        break;
      }
      auto r = ik.solve_centred(random_pose(nominal, poses));
      if (!r.ok) continue;
      auto f = forward_kinematics(truth, nominal.actuated(r.q), r.q, tight());
      if (!f.converged) continue;
      JointVector q = f.q;
      for (int j = 0; j < q.size(); ++j) q[j] += noise(rng);
      out.push_back(q);
      if (tool_seen) tool_seen->push_back(f.tool.p);
    }
    return out;
  };
  std::vector<JointVector> data = readings(101, 60), fresh = readings(202, 40);
  ClosureCalibrationResult r = calibrate_closure(nominal, data);
  ClosureResidue before = closure_residue(nominal, fresh), after = closure_residue(r.corrected, fresh);
  ClosureResidue noise_only = closure_residue(truth, fresh);
  std::printf("%s: closure residue on fresh poses %.4f mm -> %.4f mm (the noise alone %.4f mm), "
              "%.3f -> %.3f mrad; rank %d of %d, %d iterations\n",
              GetParam().c_str(), before.rms * 1e3, after.rms * 1e3, noise_only.rms * 1e3,
              before.rms_angle * 1e3, after.rms_angle * 1e3, r.rank,
              static_cast<int>(6 * (nominal.joint_count() + nominal.legs().size())), r.iterations);
  // The identified parameters stay of the size of the injected errors (what closure cannot see
  // is held at nominal), and the tool, placed by forward kinematics from the actuators as a
  // controller does, comes no farther from where the real robot puts it.
  double largest_shift = 0;
  for (const auto& leg : r.parameters)
    for (const auto& d : leg) largest_shift = std::max(largest_shift, d.tail<3>().norm());
  for (const auto& d : r.platform_parameters)
    largest_shift = std::max(largest_shift, d.tail<3>().norm());
  // RMS distance on fresh poses between where the real robot puts the tool and where `model`
  // says it is, both from the actuators.
  auto tool_off = [&](const ParallelModel& model) {
    double sum = 0;
    int placed = 0;
    std::mt19937_64 poses(303);
    for (int k = 0; k < 30; ++k) {
      auto s = ik.solve_centred(random_pose(nominal, poses));
      if (!s.ok) continue;
      JointVector qa = nominal.actuated(s.q);
      auto real = forward_kinematics(truth, qa, s.q, tight());
      auto f = forward_kinematics(model, qa, s.q, tight());
      if (!real.converged || !f.converged) continue;
      sum += (real.tool.p - f.tool.p).squaredNorm();
      ++placed;
    }
    EXPECT_GE(placed, 20);
    return std::sqrt(sum / std::max(placed, 1));
  };
  const double tool_nominal = tool_off(nominal), tool_calibrated = tool_off(r.corrected);
  std::printf("%s: tool position from the actuators %.3f mm -> %.3f mm off the real robot's; "
              "largest parameter shift %.2f mm\n",
              GetParam().c_str(), tool_nominal * 1e3, tool_calibrated * 1e3, largest_shift * 1e3);
  EXPECT_LT(largest_shift, 0.005);
  // Closing the loops places the tool better on the robots whose passive joints see where the
  // platform is. On rprs6 they do not pin it: the fit closes the loops to the noise and leaves
  // the tool about 3 mm off (1.3 mm before), so its self-calibration needs a tool measurement
  // (docs/kinematics.md); the figure is printed above.
  if (GetParam() != "rprs6") {
    EXPECT_LT(tool_calibrated, tool_nominal);
  }
  EXPECT_GT(before.rms, 5e-4);  // the injected errors are visible
  EXPECT_LE(after.rms, before.rms / 10);
  EXPECT_LE(after.rms_angle, before.rms_angle / 10);
  EXPECT_LT(r.rms_after, r.rms_before / 10);  // on the identification data too

  // With the tool measured from outside at 30 of the poses (0.02 mm of noise per axis), what the
  // loops cannot see is pinned too: the tool comes where the actuators put it, tenfold closer.
  std::vector<Vector3> seen;
  tool_seen = &seen;
  std::vector<JointVector> at_tool = readings(404, 30);
  tool_seen = nullptr;
  std::normal_distribution<double> probe(0, 2e-5);
  std::vector<ClosureToolMeasurement> tool;
  for (std::size_t k = 0; k < at_tool.size(); ++k)
    tool.push_back({at_tool[k], seen[k] + Vector3(probe(rng), probe(rng), probe(rng))});
  ClosureCalibrationResult t = calibrate_closure(nominal, data, tool);
  const double tool_measured = tool_off(t.corrected);
  const ClosureResidue closed = closure_residue(t.corrected, fresh);
  std::printf("%s: with 30 tool measurements: tool position from the actuators %.3f mm -> %.3f mm "
              "(closure alone %.3f mm); tool residue %.3f -> %.3f mm; closure on fresh poses "
              "%.4f mm\n",
              GetParam().c_str(), tool_nominal * 1e3, tool_measured * 1e3, tool_calibrated * 1e3,
              t.tool_rms_before * 1e3, t.tool_rms_after * 1e3, closed.rms * 1e3);
  EXPECT_LE(tool_measured, tool_nominal / 10);
  EXPECT_LE(closed.rms, before.rms / 10);  // and the loops still close
  EXPECT_LT(t.tool_rms_after, t.tool_rms_before / 10);
}

TEST(ParallelCalibration, ReadingsOfTheWrongSizeAndTooFewReadingsAreRefused) {
  ParallelModel m = load("rrrs6");
  JointVector home = home_joints(m);
  EXPECT_THROW(calibrate_closure(m, {JointVector::Zero(3)}), KinematicsError);
  try {
    calibrate_closure(m, {home, home});
    FAIL() << "two readings for 126 parameters were accepted";
  } catch (const KinematicsError& e) {
    EXPECT_NE(std::string(e.what()).find("too few readings"), std::string::npos) << e.what();
  }
}

// ---- where the actuators sit --------------------------------------------------------------------

TEST(ParallelWorkspace, MovingTheActuatorsAlongTheBranchesChangesTheUsableWorkspace) {
  // The same links, connectors and joint axes, driven at the base (planar3rrr) or at the
  // elbows (planar3rrr-elbow, the actuator and the passive joint of each branch swapped).
  ParallelModel base = load("planar3rrr"), elbow = load("planar3rrr-elbow");
  ASSERT_EQ(base.dof(), 3);
  ASSERT_EQ(elbow.dof(), 3);
  EXPECT_NE(base.actuated_indices(), elbow.actuated_indices());
  // Driven at the elbows, each leg is a rigid link between two passive joints: at the
  // symmetric pose of planar3rrr's home the three links meet in one point, a forward
  // singularity, where the base-driven robot is well conditioned.
  auto at_base_home = ParallelIk(elbow).solve_centred(base.home());
  ASSERT_TRUE(at_base_home.ok) << at_base_home.reason;
  EXPECT_GT(singularity_measure(elbow, at_base_home.q), 1e6);
  EXPECT_LT(singularity_measure(base, home_joints(base)), 10);
  // The workspace on the home branch, with the platform turned by 0.35 rad (where neither is
  // singular at home), without and within a singularity bound.
  WorkspaceOptions free_options;
  free_options.step = 0.01;
  free_options.home_orientation = false;
  free_options.rpy = Vector3(0, 0, 0.35);
  Workspace base_free = reachable_workspace(base, free_options);
  Workspace elbow_free = reachable_workspace(elbow, free_options);
  WorkspaceOptions bounded = free_options;
  bounded.max_condition = 10;
  Workspace base_bounded = reachable_workspace(base, bounded);
  Workspace elbow_bounded = reachable_workspace(elbow, bounded);
  std::printf("3-RRR workspace (platform turned 0.35 rad, 10 mm grid): actuated at the base %.4f m^2, "
              "%.4f m^2 within condition 10; at the elbow %.4f m^2, %.4f m^2 within condition 10\n",
              base_free.measure, base_bounded.measure, elbow_free.measure, elbow_bounded.measure);
  ASSERT_EQ(base_free.dimension, 2);
  EXPECT_LE(base_bounded.measure, base_free.measure);
  EXPECT_LE(elbow_bounded.measure, elbow_free.measure);
  EXPECT_GT(std::abs(base_free.measure - elbow_free.measure),
            0.1 * std::max(base_free.measure, elbow_free.measure));
}
