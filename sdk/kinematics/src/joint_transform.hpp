// The per-joint Local POE transform, inlined into every recursion.
#pragma once

#include <cmath>

#include "cellvisor/kinematics/model.hpp"

namespace cellvisor::kinematics::detail {

// T_{parent,i}(q) = T_{parent,i}(0) exp([s_i] q).
inline Pose joint_transform(const JointKernel& k, double q) {
  if (k.revolute) {
    double s, c;
    ::sincos(q, &s, &c);
    return {k.R0 + s * k.A + (1.0 - c) * k.B, k.p0};
  }
  return {k.R0, k.p0 + k.d * q};
}

inline Pose joint_transform(const RobotModel& m, int i, double q) { return joint_transform(m.kernel(i), q); }

}  // namespace cellvisor::kinematics::detail
