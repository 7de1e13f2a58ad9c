// Inverse kinematics: success rate and validity of every solution on random reachable targets
// from random seeds within limits; closed-form solutions all verified; nearest-to-seed picks.
#include <gtest/gtest.h>

#include "cellvisor/kinematics/ik.hpp"
#include "cellvisor/kinematics/kinematics.hpp"
#include "test_support.hpp"

using namespace cellvisor::kinematics;
using namespace cellvisor::kinematics::test;

namespace {

struct Case {
  const char* assembly;
  int targets;
  double min_success;
  bool closed_form;
};

class IkSuccess : public ::testing::TestWithParam<Case> {};

TEST_P(IkSuccess, RandomReachableTargetsFromRandomSeeds) {
  const Case c = GetParam();
  RobotModel m = assembly_model(c.assembly);
  IkOptions o;
  o.use_closed_form = c.closed_form;
  // The attempt cap, not the clock, bounds each solve: the outcome must not depend on the
  // speed of the build (sanitizers) or the load of the machine.
  o.time_budget = std::chrono::seconds(10);
  IkSolver solver(m, o);
  std::mt19937_64 rng(2024);
  int converged = 0;
  for (int k = 0; k < c.targets; ++k) {
    JointVector qt = random_q(m, rng), seed = random_q(m, rng);
    Pose target = forward_kinematics(m, qt);
    IkResult r = solver.solve(target, seed);
    // Whatever the outcome, the answer respects the limits exactly.
    ASSERT_EQ(m.first_violation(r.q, 0.0), -1) << "case " << k;
    Pose got = forward_kinematics(m, r.q);
    EXPECT_NEAR(r.position_error, position_error(got, target), 1e-9);
    if (!r.converged) continue;
    ++converged;
    ASSERT_LE(position_error(got, target), 1e-6) << "case " << k;
    ASSERT_LE(orientation_error(got, target), 1e-6) << "case " << k;
  }
  double rate = static_cast<double>(converged) / c.targets;
  std::printf("[ IK       ] %s: %d/%d converged (%.2f %%)\n", c.assembly, converged, c.targets, 100 * rate);
  EXPECT_GE(rate, c.min_success);
}

INSTANTIATE_TEST_SUITE_P(Models, IkSuccess,
                         ::testing::Values(Case{"serial7", 10000, 0.995, false}, Case{"arm6", 10000, 0.999, true},
                                           Case{"arm6", 2000, 0.99, false}, Case{"scara4", 2000, 0.995, false},
                                           Case{"stage1", 500, 1.0, false}),
                         [](const auto& p) {
                           return std::string(p.param.assembly) + (p.param.closed_form ? "_closed_form" : "_numerical");
                         });

TEST(ClosedFormIk, DetectedForTheSphericalWristArmOnly) {
  std::string why;
  EXPECT_NE(ClosedFormIk::detect(assembly_model("arm6"), &why), nullptr) << why;
  EXPECT_EQ(ClosedFormIk::detect(assembly_model("serial7"), &why), nullptr);
  EXPECT_EQ(why, "not a serial arm with 6 joints");
  // Break the wrist: move the last joint's origin off the wrist centre.
  RobotModel m = assembly_model("arm6");
  Pose o = m.joint(5).origin;
  o.p.x() += 0.01;
  m.set_origin(5, o);
  EXPECT_EQ(ClosedFormIk::detect(m, &why), nullptr);
  EXPECT_EQ(why, "the last three axes do not meet in one point");
}

TEST(ClosedFormIk, AllSolutionsAreVerifiedAndIncludeTheGeneratingConfiguration) {
  RobotModel m = assembly_model("arm6");
  auto ik = ClosedFormIk::detect(m);
  ASSERT_NE(ik, nullptr);
  std::mt19937_64 rng(99);
  std::size_t total = 0;
  for (int k = 0; k < 2000; ++k) {
    JointVector qt = random_q(m, rng);
    Pose target = forward_kinematics(m, qt);
    auto sols = ik->solve(target);
    ASSERT_FALSE(sols.empty()) << "case " << k;
    double nearest = 1e9;
    for (const auto& s : sols) {
      Pose got = forward_kinematics(m, s);
      EXPECT_LE(position_error(got, target), 1e-9);
      EXPECT_LE(orientation_error(got, target), 1e-9);
      EXPECT_EQ(m.first_violation(s, 0.0), -1);
      nearest = std::min(nearest, (s - qt).norm());
    }
    EXPECT_LT(nearest, 1e-6) << "case " << k;
    total += sols.size();
    EXPECT_LE(sols.size(), 8u);
  }
  // An elbow arm with a spherical wrist has up to 8 solutions; random targets average several.
  EXPECT_GT(static_cast<double>(total) / 2000, 2.0);
}

TEST(IkSolver, NearestToSeedReturnsTheBranchOfTheSeed) {
  RobotModel m = assembly_model("serial7");
  IkOptions o;
  o.pick = IkOptions::Pick::nearest_to_seed;
  IkSolver solver(m, o);
  std::mt19937_64 rng(5);
  for (int k = 0; k < 50; ++k) {
    JointVector qt = random_q(m, rng, 0.2);
    JointVector seed = qt + random_vec(m.dof(), rng, 0.05);
    IkResult r = solver.solve(forward_kinematics(m, qt), seed);
    ASSERT_TRUE(r.converged);
    // The redundant arm has a whole family of solutions; the one found is near the seed.
    EXPECT_LT((r.q - seed).norm(), (qt - seed).norm() + 0.05);
  }
}

TEST(IkSolver, UnreachableTargetIsReportedNotConverged) {
  RobotModel m = assembly_model("serial7");
  IkOptions o;
  o.time_budget = std::chrono::microseconds(2000);
  IkSolver solver(m, o);
  Pose far = Pose::from_xyz_rpy({3.0, 0, 0.5}, {0, 0, 0});
  IkResult r = solver.solve(far, JointVector::Zero(7));
  EXPECT_FALSE(r.converged);
  EXPECT_GT(r.position_error, 1.0);
  EXPECT_GT(r.attempts, 1);
  EXPECT_EQ(m.first_violation(r.q, 0.0), -1);
}

TEST(IkSolver, TargetOnTheLimitIsSolvedWithoutLeavingIt) {
  // Joint 4 at its upper limit: a clamping solver stalls there; the box step does not.
  RobotModel m = assembly_model("serial7");
  IkOptions o;
  o.time_budget = std::chrono::seconds(10);
  IkSolver solver(m, o);
  std::mt19937_64 rng(12);
  int ok = 0;
  for (int k = 0; k < 200; ++k) {
    JointVector qt = random_q(m, rng);
    qt[3] = m.joint(3).upper;
    qt[1] = m.joint(1).lower;
    IkResult r = solver.solve(forward_kinematics(m, qt), random_q(m, rng));
    ok += r.converged;
    EXPECT_EQ(m.first_violation(r.q, 0.0), -1);
  }
  EXPECT_GE(ok, 195);
}

}  // namespace
