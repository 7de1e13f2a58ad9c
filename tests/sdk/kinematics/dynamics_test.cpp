// Self-consistency of kinematics and dynamics: Jacobians against finite differences of FK,
// M(q) symmetric positive definite, RNEA = M qdd + C + g - J^T F, forward dynamics inverts RNEA,
// and the Lie-group helpers.
#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>

#include "cellvisor/kinematics/dynamics.hpp"
#include "cellvisor/kinematics/kinematics.hpp"
#include "test_support.hpp"

using namespace cellvisor::kinematics;
using namespace cellvisor::kinematics::test;

namespace {

class Consistency : public ::testing::TestWithParam<std::string> {};

TEST_P(Consistency, JacobiansMatchFiniteDifferences) {
  RobotModel m = assembly_model(GetParam());
  std::mt19937_64 rng(3);
  const double h = 1e-6;
  for (int trial = 0; trial < 20; ++trial) {
    JointVector q = random_q(m, rng, 0.01);
    Pose T = forward_kinematics(m, q);
    Jacobian Jb = body_jacobian(m, q), Js = space_jacobian(m, q);
    for (int i = 0; i < m.dof(); ++i) {
      JointVector qp = q, qm = q;
      qp[i] += h;
      qm[i] -= h;
      // Body twist: log(T^-1 T(q + h e_i)) / h, central difference.
      Vector6 xb = (log_se3(T.inverse() * forward_kinematics(m, qp)) - log_se3(T.inverse() * forward_kinematics(m, qm))) / (2 * h);
      Vector6 xs = (log_se3(forward_kinematics(m, qp) * T.inverse()) - log_se3(forward_kinematics(m, qm) * T.inverse())) / (2 * h);
      EXPECT_LT((xb - Jb.col(i)).norm(), 1e-7) << "body column " << i;
      EXPECT_LT((xs - Js.col(i)).norm(), 1e-7) << "space column " << i;
    }
  }
}

TEST_P(Consistency, MassMatrixIsSymmetricPositiveDefinite) {
  RobotModel m = assembly_model(GetParam());
  std::mt19937_64 rng(4);
  for (int trial = 0; trial < 50; ++trial) {
    JointMatrix M = mass_matrix(m, random_q(m, rng));
    EXPECT_LT((M - M.transpose()).norm(), 1e-15);
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(Eigen::MatrixXd(M), Eigen::EigenvaluesOnly);
    EXPECT_GT(es.eigenvalues().minCoeff(), 0.0);
  }
}

TEST_P(Consistency, RneaEqualsMassMatrixCoriolisGravityAndToolWrench) {
  RobotModel m = assembly_model(GetParam());
  std::mt19937_64 rng(5);
  for (int trial = 0; trial < 50; ++trial) {
    JointVector q = random_q(m, rng), qd = random_vec(m.dof(), rng, 2.0), qdd = random_vec(m.dof(), rng, 4.0);
    Wrench w{Vector3(0.2, 0.1, -0.3), Vector3(-4, 2, 9)};
    JointVector tau = inverse_dynamics(m, q, qd, qdd, w);
    // J_b^T F maps the tool wrench (tool frame) to joint torques.
    JointVector jtf = body_jacobian(m, q).transpose() * w.vector();
    JointVector sum = mass_matrix(m, q) * qdd + coriolis_torques(m, q, qd) + gravity_torques(m, q) - jtf;
    EXPECT_LT((tau - sum).norm(), 1e-10 * std::max(1.0, tau.norm()));
    JointVector back = forward_dynamics(m, q, qd, tau, w);
    EXPECT_LT((back - qdd).norm(), 1e-9 * std::max(1.0, qdd.norm()));
  }
}

TEST_P(Consistency, KineticEnergyRateIsPowerOfNonConservativeTorques) {
  // d/dt (1/2 qd^T M qd) = qd^T (tau - g) along any motion: checks C against M numerically.
  RobotModel m = assembly_model(GetParam());
  std::mt19937_64 rng(6);
  const double h = 1e-6;
  for (int trial = 0; trial < 10; ++trial) {
    JointVector q = random_q(m, rng, 0.01), qd = random_vec(m.dof(), rng, 1.0), qdd = random_vec(m.dof(), rng, 1.0);
    auto energy = [&](double t) {
      JointVector qt = q + qd * t + 0.5 * qdd * t * t, qdt = qd + qdd * t;
      return 0.5 * qdt.dot(mass_matrix(m, qt) * qdt);
    };
    double rate = (energy(h) - energy(-h)) / (2 * h);
    JointVector tau = inverse_dynamics(m, q, qd, qdd);
    EXPECT_NEAR(rate, qd.dot(tau - gravity_torques(m, q)), 1e-6 * std::max(1.0, std::abs(rate)));
  }
}

INSTANTIATE_TEST_SUITE_P(Models, Consistency, ::testing::Values("arm6", "serial7", "scara4", "stage1", "branch2"));

TEST(LieGroup, ExpAndLogAreInverse) {
  std::mt19937_64 rng(8);
  std::uniform_real_distribution<double> u(-1, 1);
  for (int k = 0; k < 200; ++k) {
    Vector6 xi;
    for (int i = 0; i < 6; ++i) xi[i] = 2.5 * u(rng);
    if (xi.head<3>().norm() > 3.1) continue;
    EXPECT_LT((log_se3(exp_se3(xi)) - xi).norm(), 1e-12);
  }
  // Rotations near pi keep their axis.
  Vector3 w = Vector3(1, 2, -0.5).normalized() * (3.141592653589793 - 1e-9);
  EXPECT_LT((log_so3(exp_so3(w)) - w).norm(), 1e-6);
  Pose a = Pose::from_xyz_rpy({1, 2, 3}, {0.3, -1.2, 2.9});
  EXPECT_LT((a.inverse() * a).p.norm(), 1e-15);
  EXPECT_LT((Pose::from_xyz_rpy(a.p, a.rpy()).R - a.R).norm(), 1e-14);
  EXPECT_LT((slerp(Matrix3::Identity(), a.R, 1.0) - a.R).norm(), 1e-14);
}

}  // namespace
