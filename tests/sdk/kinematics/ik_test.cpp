// Inverse kinematics: success rate and validity of every solution on random reachable targets
// from random seeds within limits; closed-form solutions all verified; nearest-to-seed picks.
#include "cellvisor/kinematics/ik.hpp"

#include <gtest/gtest.h>

#include <thread>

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
  std::printf("[ IK       ] %s: %d/%d converged (%.2f %%)\n", c.assembly, converged, c.targets,
              100 * rate);
  EXPECT_GE(rate, c.min_success);
}

INSTANTIATE_TEST_SUITE_P(
    Models, IkSuccess,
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

// solve_near cuts branches off by their bound before computing them; its answer must still be
// the nearest of every solution solve() finds, for seeds near one branch (a path) and seeds
// anywhere (a jump), and it finds none exactly when solve() finds none.
TEST(ClosedFormIk, NearestSolutionIsTheNearestOfAllSolutions) {
  RobotModel m = assembly_model("arm6");
  auto ik = ClosedFormIk::detect(m);
  ASSERT_NE(ik, nullptr);
  std::mt19937_64 rng(41);
  int compared = 0, none = 0;
  for (int k = 0; k < 3000; ++k) {
    JointVector qt = random_q(m, rng);
    // Every third target out of reach of some branch or of all: far poses.
    Pose target = forward_kinematics(m, qt);
    if (k % 3 == 2) target.p *= 1.0 + 0.6 * std::uniform_real_distribution<double>(0, 1)(rng);
    JointVector seed = k % 2 ? JointVector(qt + random_vec(m.dof(), rng, 0.05)) : random_q(m, rng);
    auto sols = ik->solve(target);
    JointVector near;
    const bool found = ik->solve_near(target, seed, near);
    ASSERT_EQ(found, !sols.empty()) << "case " << k;
    if (!found) {
      ++none;
      continue;
    }
    double best = 1e300;
    for (const auto& s : sols) best = std::min(best, (s - seed).squaredNorm());
    EXPECT_NEAR((near - seed).squaredNorm(), best, 1e-12) << "case " << k;
    Pose got = forward_kinematics(m, near);
    EXPECT_LE(position_error(got, target), 1e-9);
    EXPECT_LE(orientation_error(got, target), 1e-9);
    EXPECT_EQ(m.first_violation(near, 0.0), -1);
    ++compared;
  }
  EXPECT_GT(compared, 2000);
  EXPECT_GT(none, 50);  // the far targets did test the "no solution" answer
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

namespace {

struct Problem {
  Pose target;
  JointVector seed;
};

// Random reachable targets from random seeds: many need restarts, which is where the order of
// calls could leak into the answers.
std::vector<Problem> problems(const RobotModel& m, int count, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<Problem> out;
  for (int k = 0; k < count; ++k) {
    Pose target = forward_kinematics(m, random_q(m, rng));
    out.push_back({target, random_q(m, rng)});
  }
  return out;
}

IkOptions attempt_bounded() {
  IkOptions o;
  o.use_closed_form = false;
  o.time_budget = std::chrono::seconds(60);  // the attempt cap bounds every solve
  return o;
}

void expect_same(const IkResult& a, const IkResult& b, std::size_t k) {
  EXPECT_EQ(a.converged, b.converged) << "case " << k;
  EXPECT_EQ(a.attempts, b.attempts) << "case " << k;
  EXPECT_EQ(a.iterations, b.iterations) << "case " << k;
  ASSERT_EQ(a.q.size(), b.q.size());
  for (int i = 0; i < a.q.size(); ++i) EXPECT_EQ(a.q[i], b.q[i]) << "case " << k << " joint " << i;
}

}  // namespace

TEST(IkSolver, ASolveIsTheSameWhateverWasSolvedBefore) {
  RobotModel m = assembly_model("serial7");
  const auto cases = problems(m, 150, 31);
  const IkSolver forward(m, attempt_bounded()), backward(m, attempt_bounded());
  std::vector<IkResult> in_order;
  for (const auto& c : cases) in_order.push_back(forward.solve(c.target, c.seed));
  std::vector<IkResult> reversed(cases.size());
  for (std::size_t k = cases.size(); k-- > 0;)
    reversed[k] = backward.solve(cases[k].target, cases[k].seed);
  int restarted = 0;
  for (std::size_t k = 0; k < cases.size(); ++k) {
    expect_same(in_order[k], reversed[k], k);
    // A fresh solver and a second call on the used one agree too.
    expect_same(in_order[k], IkSolver(m, attempt_bounded()).solve(cases[k].target, cases[k].seed),
                k);
    expect_same(in_order[k], forward.solve(cases[k].target, cases[k].seed), k);
    restarted += in_order[k].attempts > 1;
  }
  // The comparison means something only if restarts were drawn.
  EXPECT_GT(restarted, 10);
  // The option's seed is what the restarts depend on: another seed draws other restarts.
  IkOptions other = attempt_bounded();
  other.random_seed = 12345;
  const IkSolver reseeded(m, other);
  int differ = 0;
  for (std::size_t k = 0; k < cases.size(); ++k)
    if (in_order[k].attempts > 1)
      differ += (reseeded.solve(cases[k].target, cases[k].seed).q - in_order[k].q).norm() > 1e-9;
  EXPECT_GT(differ, 0);
}

TEST(IkSolver, ConcurrentSolvesOnOneSolverAgreeWithSerialOnes) {
  RobotModel m = assembly_model("serial7");
  const auto cases = problems(m, 120, 77);
  const IkSolver solver(m, attempt_bounded());
  std::vector<IkResult> serial;
  for (const auto& c : cases) serial.push_back(solver.solve(c.target, c.seed));
  constexpr int kThreads = 4;
  std::vector<std::vector<IkResult>> got(kThreads, std::vector<IkResult>(cases.size()));
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t)
    threads.emplace_back([&, t] {
      // Each thread walks the cases from a different starting point, so the calls interleave.
      for (std::size_t j = 0; j < cases.size(); ++j) {
        std::size_t k = (j + static_cast<std::size_t>(t) * cases.size() / kThreads) % cases.size();
        got[static_cast<std::size_t>(t)][k] = solver.solve(cases[k].target, cases[k].seed);
      }
    });
  for (auto& th : threads) th.join();
  for (int t = 0; t < kThreads; ++t)
    for (std::size_t k = 0; k < cases.size(); ++k)
      expect_same(serial[k], got[static_cast<std::size_t>(t)][k], k);
}
