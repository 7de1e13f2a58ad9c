// Joint-space synchronised moves and Cartesian straight lines, and their refusals.
#include <gtest/gtest.h>

#include "cellvisor/kinematics/kinematics.hpp"
#include "cellvisor/kinematics/trajectory.hpp"
#include "test_support.hpp"

using namespace cellvisor::kinematics;
using namespace cellvisor::kinematics::test;

namespace {

JointLimits limits7() {
  JointLimits l;
  l.max_velocity.resize(7);
  l.max_acceleration.resize(7);
  l.max_velocity << 1.5, 1.5, 2.0, 2.0, 2.0, 2.5, 3.0;
  l.max_acceleration << 3, 3, 4, 4, 4, 6, 8;
  return l;
}

class JointMove : public ::testing::TestWithParam<Profile> {};

TEST_P(JointMove, AllJointsArriveTogetherWithinTheirLimits) {
  RobotModel m = assembly_model("serial7");
  JointLimits lim = limits7();
  std::mt19937_64 rng(21);
  const double period = 0.004;
  for (int trial = 0; trial < 20; ++trial) {
    JointVector a = random_q(m, rng), b = random_q(m, rng);
    Trajectory t = plan_joint_move(m, a, b, lim, GetParam(), period);
    ASSERT_TRUE(t.ok) << t.reason;
    ASSERT_GE(t.samples.size(), 2u);
    EXPECT_EQ(t.samples.front().q, a);
    EXPECT_EQ(t.samples.back().q, b);
    EXPECT_DOUBLE_EQ(t.samples.back().t, t.duration);
    EXPECT_LT(t.samples.back().qd.norm(), 1e-9);
    double peak_ratio = 0;
    for (std::size_t k = 0; k < t.samples.size(); ++k) {
      const auto& s = t.samples[k];
      if (k + 2 < t.samples.size()) {
        EXPECT_NEAR(t.samples[k + 1].t - s.t, period, 1e-12);
      } else if (k + 1 < t.samples.size()) {
        EXPECT_LE(t.samples[k + 1].t - s.t, period + 1e-12);
      }
      for (int i = 0; i < 7; ++i) {
        EXPECT_LE(std::abs(s.qd[i]), lim.max_velocity[i] * (1 + 1e-9));
        EXPECT_LE(std::abs(s.qdd[i]), lim.max_acceleration[i] * (1 + 1e-9));
        peak_ratio = std::max({peak_ratio, std::abs(s.qd[i]) / lim.max_velocity[i], std::abs(s.qdd[i]) / lim.max_acceleration[i]});
      }
      // The path is the straight joint-space segment: (q - a) parallel to (b - a).
      JointVector d = b - a;
      double s_par = (s.q - a).dot(d) / d.squaredNorm();
      EXPECT_LT((s.q - a - s_par * d).norm(), 1e-9);
      if (k > 0 && k + 1 < t.samples.size()) {
        JointVector fd = (t.samples[k + 1].q - t.samples[k - 1].q) / (t.samples[k + 1].t - t.samples[k - 1].t);
        EXPECT_LT((fd - s.qd).norm(), 0.05 * std::max(1.0, s.qd.norm()));
      }
    }
    // The limiting joint uses its limit: the move is as fast as the slowest joint allows.
    EXPECT_GT(peak_ratio, 0.97);
  }
}

INSTANTIATE_TEST_SUITE_P(Profiles, JointMove, ::testing::Values(Profile::trapezoidal, Profile::quintic));

TEST(JointMove, RefusesBeforeMotionWithTheReason) {
  RobotModel m = assembly_model("serial7");
  JointVector a = JointVector::Zero(7), b = JointVector::Zero(7);
  b[3] = 3.5;
  Trajectory t = plan_joint_move(m, a, b, limits7(), Profile::trapezoidal, 0.004);
  EXPECT_FALSE(t.ok);
  EXPECT_TRUE(t.samples.empty());
  EXPECT_EQ(t.failed_sample, 0);
  EXPECT_EQ(t.reason.rfind("target: joint \"j4\" outside its limits", 0), 0u) << t.reason;
  JointLimits bad = limits7();
  bad.max_velocity[2] = 0;
  t = plan_joint_move(m, a, a, bad, Profile::quintic, 0.004);
  EXPECT_FALSE(t.ok);
  EXPECT_NE(t.reason.find("\"j3\""), std::string::npos);
}

TEST(CartesianLine, FollowsTheLineAndTheSlerpWithinTheSpeedLimit) {
  RobotModel m = assembly_model("serial7");
  JointVector q0(7);
  q0 << 0.2, 0.5, -0.3, 1.2, 0.4, 0.6, -0.2;
  Pose start = forward_kinematics(m, q0);
  Pose goal{start.R * exp_so3(Vector3(0.2, -0.3, 0.4)), start.p + Vector3(0.15, -0.1, 0.12)};
  CartesianLimits lim;
  lim.max_speed = 0.2;
  const double period = 0.004;
  Trajectory t = plan_cartesian_line(m, q0, goal, lim, period);
  ASSERT_TRUE(t.ok) << t.reason << " at sample " << t.failed_sample;
  Vector3 dir = (goal.p - start.p).normalized();
  double total = (goal.p - start.p).norm();
  double prev_s = 0;
  for (std::size_t k = 0; k < t.samples.size(); ++k) {
    Pose T = forward_kinematics(m, t.samples[k].q);
    Vector3 rel = T.p - start.p;
    double along = rel.dot(dir);
    EXPECT_LT((rel - along * dir).norm(), 2e-6) << "sample " << k;
    double s = along / total;
    EXPECT_GE(s, prev_s - 1e-9);
    EXPECT_LT(orientation_error(T, Pose{slerp(start.R, goal.R, s), T.p}), 1e-5);
    if (k > 0) {
      double dt = t.samples[k].t - t.samples[k - 1].t;
      EXPECT_LE((T.p - forward_kinematics(m, t.samples[k - 1].q).p).norm() / dt, lim.max_speed * 1.001 + 1e-4);
    }
    EXPECT_EQ(m.first_violation(t.samples[k].q), -1);
    prev_s = s;
  }
  Pose end = forward_kinematics(m, t.samples.back().q);
  EXPECT_LT(position_error(end, goal), 1e-6);
  EXPECT_LT(orientation_error(end, goal), 1e-6);
}

TEST(CartesianLine, RefusesAPathOutOfReachBeforeAnyMotion) {
  RobotModel m = assembly_model("serial7");
  JointVector q0(7);
  q0 << 0.2, 0.5, -0.3, 1.2, 0.4, 0.6, -0.2;
  Pose start = forward_kinematics(m, q0);
  Pose goal{start.R, start.p + Vector3(2.0, 0, 0)};
  Trajectory t = plan_cartesian_line(m, q0, goal, {}, 0.004);
  EXPECT_FALSE(t.ok);
  EXPECT_TRUE(t.samples.empty());
  EXPECT_GT(t.failed_sample, 0);
  EXPECT_TRUE(t.reason.find("out of reach") != std::string::npos || t.reason.find("singularity") != std::string::npos ||
              t.reason.find("limit") != std::string::npos)
      << t.reason;
}

TEST(CartesianLine, RefusesAPathThroughTheStretchedSingularity) {
  // The SCARA's elbow straightens at full stretch: a line out to the edge of the workspace.
  RobotModel m = assembly_model("scara4");
  JointVector q0(4);
  q0 << 0.0, 1.2, 0.05, 0.0;
  JointVector stretched(4);
  stretched << 0.0, 0.0, 0.05, 0.0;
  // The line ends exactly on the stretched arm, where the SCARA Jacobian loses rank.
  Trajectory t = plan_cartesian_line(m, q0, forward_kinematics(m, stretched), {}, 0.004);
  EXPECT_FALSE(t.ok);
  EXPECT_GT(t.failed_sample, 0);
  EXPECT_NE(t.reason.find("singularity"), std::string::npos) << t.reason;
}

TEST(CartesianLine, RefusesAJointSpeedOverItsLimit) {
  RobotModel m = assembly_model("serial7");
  JointVector q0(7);
  q0 << 0.2, 0.5, -0.3, 1.2, 0.4, 0.6, -0.2;
  Pose start = forward_kinematics(m, q0);
  CartesianLimits lim;
  lim.max_speed = 1.0;
  lim.max_acceleration = 20;
  lim.max_joint_velocity = JointVector::Constant(7, 0.2);
  Trajectory t = plan_cartesian_line(m, q0, Pose{start.R, start.p + Vector3(0, 0.2, 0)}, lim, 0.004);
  EXPECT_FALSE(t.ok);
  EXPECT_NE(t.reason.find("would move at"), std::string::npos) << t.reason;
}

}  // namespace
