// Forward kinematics and Jacobians of a RobotModel. Allocation free: frames and Jacobians are
// fixed-capacity Eigen types on the stack.
#pragma once

#include <array>

#include "cellvisor/kinematics/model.hpp"

namespace cellvisor::kinematics {

// T_{0,i}(q) of every link frame, index i = joint i.
struct LinkFrames {
  std::array<Pose, kMaxJoints> link;
  int count = 0;
  const Pose& operator[](int i) const { return link[static_cast<std::size_t>(i)]; }
};

// Tool pose T_{0,tool}(q).
Pose forward_kinematics(const RobotModel& model, const JointVector& q);
// Every link frame; returns the tool pose as well.
Pose forward_kinematics(const RobotModel& model, const JointVector& q, LinkFrames& frames);

// Space Jacobian of the tool: column i = Ad(T_{0,i}) s_i (reference point: base origin, rows
// (w; v)); columns of joints that do not move the tool are zero.
Jacobian space_jacobian(const RobotModel& model, const JointVector& q);
// Body Jacobian of the tool: Ad(T_{0,tool}^-1) J_s (tool frame, reference point tool origin).
Jacobian body_jacobian(const RobotModel& model, const JointVector& q);
// Jacobian of the tool centre point: rows (w; v) in base axes, v = velocity of the tool origin
// (what an operator calls the Cartesian velocity; KDL's Jacobian with its halves swapped).
Jacobian tool_point_jacobian(const RobotModel& model, const JointVector& q, Pose* tool_pose = nullptr);
// Space Jacobian of link frame `link` (only its ancestors have non-zero columns).
Jacobian space_jacobian(const RobotModel& model, const JointVector& q, int link);

// sqrt(det(J J^T)) of the tool point Jacobian: zero at singularities.
double manipulability(const RobotModel& model, const JointVector& q);

}  // namespace cellvisor::kinematics
