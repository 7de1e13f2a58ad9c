// The per-joint Local POE transform and the trigonometry under it, inlined into every recursion.
#pragma once

#include <cmath>
#include <cstdint>

#include "cellvisor/kinematics/model.hpp"

namespace cellvisor::kinematics::detail {

// sin and cos of x to about one unit in the last place, without a call into libm: the angle is
// reduced by multiples of pi/2 (pi/2 split in three parts, the first two short enough that k
// times them is exact for |k| < 2^20), and the Taylor series of sin and cos, whose terms past
// r^15 and r^16 are below 5e-17 on |r| <= pi/4, are summed by Horner's rule. Being inline and
// free of branches that depend on the data, a loop over the joints overlaps the evaluations.
inline void sin_cos(double x, double& s, double& c) {
  if (!(std::abs(x) < 1.0e6)) {  // also NaN and infinities
    ::sincos(x, &s, &c);
    return;
  }
  constexpr double kTwoOverPi = 0x1.45f306dc9c883p-1;
  constexpr double kPio2a = 0x1.921fb544p+0, kPio2b = 0x1.0b4611a6p-34,
                   kPio2c = 0x1.3198a2e037073p-69;
  constexpr double kRound = 0x1.8p52;  // adding and subtracting it rounds to the nearest integer
  const double k = (x * kTwoOverPi + kRound) - kRound;
  const double r = ((x - k * kPio2a) - k * kPio2b) - k * kPio2c;
  const double z = r * r;
  const double sr =
      r + r * z *
              (-1.0 / 6 +
               z * (1.0 / 120 + z * (-1.0 / 5040 +
                                     z * (1.0 / 362880 + z * (-1.0 / 39916800 +
                                                              z * (1.0 / 6227020800 +
                                                                   z * (-1.0 / 1307674368000)))))));
  const double cr =
      1.0 +
      z * (-0.5 + z * (1.0 / 24 +
                       z * (-1.0 / 720 +
                            z * (1.0 / 40320 +
                                 z * (-1.0 / 3628800 +
                                      z * (1.0 / 479001600 + z * (-1.0 / 87178291200 +
                                                                  z * (1.0 / 20922789888000))))))));
  // Quadrant q: (sin, cos) = (sr, cr), (cr, -sr), (-sr, -cr), (-cr, sr).
  const auto q = static_cast<unsigned>(static_cast<std::int64_t>(k)) & 3u;
  const double pick[2] = {sr, cr};
  constexpr double sign[2] = {1.0, -1.0};
  s = sign[q >> 1] * pick[q & 1u];
  c = sign[((q + 1u) >> 1) & 1u] * pick[(q & 1u) ^ 1u];
}

// T_{parent,i}(q) = T_{parent,i}(0) exp([s_i] q).
inline Pose joint_transform(const JointKernel& k, double q) {
  if (k.revolute) {
    double s, c;
    sin_cos(q, s, c);
    return {k.R0 + s * k.A + (1.0 - c) * k.B, k.p0};
  }
  return {k.R0, k.p0 + k.d * q};
}

inline Pose joint_transform(const RobotModel& m, int i, double q) {
  return joint_transform(m.kernel(i), q);
}

// T <- T Z: the motion of a z-aligned joint given its sine and cosine (revolute) or travel.
inline void z_rotate(Matrix3& R, double s, double c) {
  Vector3 x = R.col(0), y = R.col(1);
  R.col(0) = c * x + s * y;
  R.col(1) = c * y - s * x;
}

inline void z_motion(Pose& T, const JointKernel& k, double q) {
  if (k.revolute) {
    double s, c;
    sin_cos(q, s, c);
    z_rotate(T.R, s, c);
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
