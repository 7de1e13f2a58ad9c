// The per-joint Local POE transform, inlined into every recursion.
#pragma once

#include "cellvisor/kinematics/model.hpp"

namespace cellvisor::kinematics::detail {

// T_{parent,i}(q) = T_{parent,i}(0) exp([s_i] q).
inline Pose joint_transform(const Joint& j, double q) {
  if (j.type == JointType::revolute) return {j.origin.R * rotation_about(j.axis, q), j.origin.p};
  return {j.origin.R, j.origin.p + j.origin.R * (j.axis * q)};
}

}  // namespace cellvisor::kinematics::detail
