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

// T <- T Z(q): the motion of a z-aligned joint (rotation about or translation along z).
inline void z_motion(Pose& T, const JointKernel& k, double q) {
  if (k.revolute) {
    double s, c;
    ::sincos(q, &s, &c);
    Vector3 x = T.R.col(0), y = T.R.col(1);
    T.R.col(0) = c * x + s * y;
    T.R.col(1) = c * y - s * x;
  } else {
    T.p += T.R.col(2) * q;
  }
}

// T <- T C_i Z(q_i) along a serial chain.
inline void chain_step(Pose& T, const JointKernel& k, double q) {
  T = T * k.C;
  z_motion(T, k, q);
}

}  // namespace cellvisor::kinematics::detail
