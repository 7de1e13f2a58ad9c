// Forward kinematics and Jacobians of a RobotModel. Allocation free: frames and Jacobians are
// fixed-capacity Eigen types on the stack.
#pragma once

#include <array>
#include <memory>
#include <type_traits>

#include "cellvisor/kinematics/model.hpp"

namespace cellvisor::kinematics {

// T_{0,i}(q) of every link frame, index i = joint i. Only the model's joints are stored: the
// frames are written in place by forward_kinematics, the unused capacity is never touched.
class LinkFrames {
 public:
  LinkFrames() {}
  LinkFrames(const LinkFrames& o) : count(0) { copy(o); }
  LinkFrames& operator=(const LinkFrames& o) {
    if (this != &o) copy(o);
    return *this;
  }
  ~LinkFrames() {}

  int count = 0;
  const Pose& operator[](int i) const { return link_[i]; }
  // Sets frame i (i <= count; i == count appends).
  void set(int i, const Pose& T) {
    if (i == count) {
      std::construct_at(&link_[i], T);
      ++count;
    } else {
      link_[i] = T;
    }
  }
  void clear() { count = 0; }

 private:
  void copy(const LinkFrames& o) {
    count = 0;
    for (int i = 0; i < o.count; ++i) set(i, o[i]);
  }
  union {
    Pose link_[kMaxJoints];  // constructed one by one by set()
  };
};
static_assert(std::is_trivially_destructible_v<Pose>);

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
Jacobian tool_point_jacobian(const RobotModel& model, const JointVector& q,
                             Pose* tool_pose = nullptr);
// Space Jacobian of link frame `link` (only its ancestors have non-zero columns).
Jacobian space_jacobian(const RobotModel& model, const JointVector& q, int link);

// sqrt(det(J J^T)) of the tool point Jacobian: zero at singularities.
double manipulability(const RobotModel& model, const JointVector& q);

}  // namespace cellvisor::kinematics
