// FK, Jacobian, RNEA torques, mass matrix, Coriolis and gravity against Orocos KDL to 1e-12 on a
// 6-DOF spherical-wrist arm, the 7-DOF arm with twisted module frames, the SCARA (prismatic
// joint), the stage and a branching robot.
#include <gtest/gtest.h>

#include <kdl/chaindynparam.hpp>
#include <kdl/chainfksolverpos_recursive.hpp>
#include <kdl/chainidsolver_recursive_newton_euler.hpp>
#include <kdl/chainjnttojacsolver.hpp>
#include <kdl/treefksolverpos_recursive.hpp>
#include <kdl/treeidsolver_recursive_newton_euler.hpp>
#include <kdl/treejnttojacsolver.hpp>

#include "cellvisor/kinematics/dynamics.hpp"
#include "cellvisor/kinematics/kinematics.hpp"
#include "kdl_chain.hpp"
#include "test_support.hpp"

using namespace cellvisor::kinematics;
using namespace cellvisor::kinematics::test;

namespace {

KDL::JntArray kdl_q(const JointVector& q) {
  KDL::JntArray a(static_cast<unsigned>(q.size()));
  for (int i = 0; i < q.size(); ++i) a(static_cast<unsigned>(i)) = q[i];
  return a;
}

double frame_diff(const KDL::Frame& f, const Pose& p) {
  double d = 0;
  for (int r = 0; r < 3; ++r) {
    d = std::max(d, std::abs(f.p(r) - p.p(r)));
    for (int c = 0; c < 3; ++c) d = std::max(d, std::abs(f.M(r, c) - p.R(r, c)));
  }
  return d;
}

class KdlCrossCheck : public ::testing::TestWithParam<std::string> {};

TEST_P(KdlCrossCheck, SerialChainsAgreeTo1e12) {
  RobotModel m = assembly_model(GetParam());
  ASSERT_TRUE(m.is_serial());
  const unsigned n = static_cast<unsigned>(m.dof());
  KDL::Chain chain = kdl_chain(m);
  KDL::ChainFkSolverPos_recursive fk(chain);
  KDL::ChainJntToJacSolver jac(chain);
  const Vector3 g = m.gravity();
  KDL::ChainIdSolver_RNE id(chain, to_kdl(g));
  KDL::ChainDynParam dyn(chain, to_kdl(g));
  std::mt19937_64 rng(42);
  for (int trial = 0; trial < 50; ++trial) {
    JointVector q = random_q(m, rng), qd = random_vec(m.dof(), rng, 1.5), qdd = random_vec(m.dof(), rng, 3.0);
    KDL::JntArray kq = kdl_q(q), kqd = kdl_q(qd), kqdd = kdl_q(qdd);

    // FK: the tool and every link frame.
    KDL::Frame kt;
    ASSERT_GE(fk.JntToCart(kq, kt), 0);
    LinkFrames frames;
    Pose tool = forward_kinematics(m, q, frames);
    EXPECT_LT(frame_diff(kt, tool), 1e-12);
    for (unsigned i = 0; i < n; ++i) {
      KDL::Frame kf;
      fk.JntToCart(kq, kf, static_cast<int>(i) + 1);
      EXPECT_LT(frame_diff(kf, frames[static_cast<int>(i)]), 1e-12) << "link " << i;
    }

    // Jacobian: KDL gives (v of the tool origin; w) in base axes.
    KDL::Jacobian kj(n);
    jac.JntToJac(kq, kj);
    Jacobian J = tool_point_jacobian(m, q);
    Jacobian Js = space_jacobian(m, q);
    for (unsigned c = 0; c < n; ++c)
      for (unsigned r = 0; r < 3; ++r) {
        EXPECT_NEAR(J(static_cast<int>(r) + 3, static_cast<int>(c)), kj(r, c), 1e-12);
        EXPECT_NEAR(J(static_cast<int>(r), static_cast<int>(c)), kj(r + 3, c), 1e-12);
        // Space Jacobian = tool-point Jacobian with the reference point moved to the base origin.
        Vector3 vs = J.col(static_cast<int>(c)).tail<3>() - J.col(static_cast<int>(c)).head<3>().cross(tool.p);
        EXPECT_NEAR(Js(static_cast<int>(r) + 3, static_cast<int>(c)), vs(static_cast<int>(r)), 1e-12);
      }

    // RNEA with an external wrench on the tool segment (KDL: force on the segment, tip frame).
    Wrench w{Vector3(0.3, -0.2, 0.5), Vector3(5.0, -3.0, 8.0)};
    KDL::Wrenches fext(chain.getNrOfSegments(), KDL::Wrench::Zero());
    fext.back() = KDL::Wrench(to_kdl(w.force), to_kdl(w.torque));
    KDL::JntArray ktau(n);
    ASSERT_GE(id.CartToJnt(kq, kqd, kqdd, fext, ktau), 0);
    JointVector tau = inverse_dynamics(m, q, qd, qdd, w);
    for (unsigned i = 0; i < n; ++i) EXPECT_NEAR(tau[static_cast<int>(i)], ktau(i), 1e-12 * std::max(1.0, std::abs(ktau(i))));

    KDL::JntSpaceInertiaMatrix kM(n);
    dyn.JntToMass(kq, kM);
    JointMatrix M = mass_matrix(m, q);
    KDL::JntArray kc(n), kg(n);
    dyn.JntToCoriolis(kq, kqd, kc);
    dyn.JntToGravity(kq, kg);
    JointVector c = coriolis_torques(m, q, qd), gt = gravity_torques(m, q);
    for (unsigned i = 0; i < n; ++i) {
      EXPECT_NEAR(c[static_cast<int>(i)], kc(i), 1e-12);
      EXPECT_NEAR(gt[static_cast<int>(i)], kg(i), 1e-12);
      for (unsigned k = 0; k < n; ++k) EXPECT_NEAR(M(static_cast<int>(i), static_cast<int>(k)), kM(i, k), 1e-12);
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Models, KdlCrossCheck, ::testing::Values("arm6", "serial7", "scara4", "stage1"));

TEST(KdlCrossCheckTree, BranchingRobotAgreesTo1e12) {
  RobotModel m = assembly_model("branch2");
  ASSERT_FALSE(m.is_serial());
  KDL::Tree tree = kdl_tree(m);
  ASSERT_EQ(tree.getNrOfJoints(), static_cast<unsigned>(m.dof()));
  // KDL numbers tree joints in its own order (q_nr); map ours onto it.
  std::vector<unsigned> index(static_cast<std::size_t>(m.dof()));
  for (int i = 0; i < m.dof(); ++i) index[static_cast<std::size_t>(i)] = tree.getSegment(m.joint(i).name + "_link")->second.q_nr;
  KDL::TreeFkSolverPos_recursive fk(tree);
  KDL::TreeJntToJacSolver jac(tree);
  KDL::TreeIdSolver_RNE id(tree, to_kdl(m.gravity()));
  std::mt19937_64 rng(7);
  for (int trial = 0; trial < 50; ++trial) {
    JointVector q = random_q(m, rng), qd = random_vec(m.dof(), rng, 1.5), qdd = random_vec(m.dof(), rng, 3.0);
    KDL::JntArray kq(tree.getNrOfJoints()), kqd(tree.getNrOfJoints()), kqdd(tree.getNrOfJoints());
    for (int i = 0; i < m.dof(); ++i) {
      kq(index[static_cast<std::size_t>(i)]) = q[i];
      kqd(index[static_cast<std::size_t>(i)]) = qd[i];
      kqdd(index[static_cast<std::size_t>(i)]) = qdd[i];
    }
    LinkFrames frames;
    Pose tool = forward_kinematics(m, q, frames);
    KDL::Frame kt;
    ASSERT_GE(fk.JntToCart(kq, kt, "tool"), 0);
    EXPECT_LT(frame_diff(kt, tool), 1e-12);
    for (int i = 0; i < m.dof(); ++i) {
      KDL::Frame kf;
      fk.JntToCart(kq, kf, m.joint(i).name + "_link");
      EXPECT_LT(frame_diff(kf, frames[i]), 1e-12) << m.joint(i).name;
    }
    // The right arm's end link: its Jacobian has zero columns for the left branch.
    int r2 = m.find_joint("r2");
    KDL::Jacobian kj(tree.getNrOfJoints());
    ASSERT_GE(jac.JntToJac(kq, kj, "r2_link"), 0);
    Jacobian Js = space_jacobian(m, q, r2);
    for (int c = 0; c < m.dof(); ++c) {
      unsigned kc = index[static_cast<std::size_t>(c)];
      // KDL's tree Jacobian refers to the segment's tip origin, base axes.
      Vector3 w = Js.col(c).head<3>();
      Vector3 v = Js.col(c).tail<3>() + w.cross(frames[r2].p);
      for (unsigned r = 0; r < 3; ++r) {
        EXPECT_NEAR(v(static_cast<int>(r)), kj(r, kc), 1e-12);
        EXPECT_NEAR(w(static_cast<int>(r)), kj(r + 3, kc), 1e-12);
      }
    }
    KDL::WrenchMap fext;
    KDL::JntArray ktau(tree.getNrOfJoints());
    ASSERT_GE(id.CartToJnt(kq, kqd, kqdd, fext, ktau), 0);
    JointVector tau = inverse_dynamics(m, q, qd, qdd);
    for (int i = 0; i < m.dof(); ++i) EXPECT_NEAR(tau[i], ktau(index[static_cast<std::size_t>(i)]), 1e-12) << m.joint(i).name;
  }
}

}  // namespace
