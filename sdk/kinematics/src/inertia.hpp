// Lumping rigid bodies into one link (model generation of serial and closed-chain robots).
#pragma once

#include "cellvisor/kinematics/catalog.hpp"
#include "cellvisor/kinematics/pose.hpp"

namespace cellvisor::kinematics::detail {

// Adds the inertia `in` (about its own com, in the axes of frame F) placed by `F_in_link`.
inline void accumulate(Inertia& acc, const Inertia& in, const Pose& F_in_link) {
  if (in.mass <= 0) return;
  Vector3 c = F_in_link * in.com;
  Matrix3 I = F_in_link.R * in.about_com * F_in_link.R.transpose();
  double m = acc.mass + in.mass;
  Vector3 com = (acc.mass * acc.com + in.mass * c) / m;
  auto shift = [](double mass, const Vector3& d) {
    return mass * (d.squaredNorm() * Matrix3::Identity() - d * d.transpose());
  };
  acc.about_com = acc.about_com + shift(acc.mass, acc.com - com) + I + shift(in.mass, c - com);
  acc.mass = m;
  acc.com = com;
}

}  // namespace cellvisor::kinematics::detail
