// Rigid-body dynamics by recursive Newton-Euler on se(3) (Lynch & Park, ch. 8), for serial and
// tree-shaped models. Gravity is model.gravity() in base coordinates. The tool wrench is the
// wrench the environment exerts on the tool, in the tool frame about the tool origin (a
// payload of mass m hanging from the tool: force = m * g rotated into the tool frame).
#pragma once

#include "cellvisor/kinematics/model.hpp"

namespace cellvisor::kinematics {

// tau = M(q) qdd + C(q, qd) + g(q) - J^T(q) F_tool.
JointVector inverse_dynamics(const RobotModel& model, const JointVector& q, const JointVector& qd,
                             const JointVector& qdd, const Wrench& tool_wrench = {});
JointVector gravity_torques(const RobotModel& model, const JointVector& q);
// C(q, qd): the Coriolis and centrifugal torques (already multiplied by qd).
JointVector coriolis_torques(const RobotModel& model, const JointVector& q, const JointVector& qd);
// M(q), symmetric positive definite (one unit-acceleration Newton-Euler pass per joint).
JointMatrix mass_matrix(const RobotModel& model, const JointVector& q);
// qdd = M^-1 (tau - C - g + J^T F_tool).
JointVector forward_dynamics(const RobotModel& model, const JointVector& q, const JointVector& qd,
                             const JointVector& tau, const Wrench& tool_wrench = {});

}  // namespace cellvisor::kinematics
