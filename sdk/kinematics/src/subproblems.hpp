// Paden-Kahan subproblems and line helpers shared by the closed-form solvers.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <optional>
#include <utility>

#include "cellvisor/kinematics/model.hpp"
#include "cellvisor/kinematics/pose.hpp"

namespace cellvisor::kinematics::detail {

struct Line {
  Vector3 point;
  Vector3 dir;  // unit
};

// The point where two lines meet, if they do (to `tol`) and are not parallel.
inline std::optional<Vector3> intersection(const Line& a, const Line& b, double tol) {
  Vector3 n = a.dir.cross(b.dir);
  double nn = n.squaredNorm();
  if (nn < 1e-12) return std::nullopt;
  Vector3 d = b.point - a.point;
  if (std::abs(d.dot(n)) / std::sqrt(nn) > tol) return std::nullopt;
  double t = d.cross(b.dir).dot(n) / nn;
  return a.point + t * a.dir;
}

// Brings a revolute angle into the joint's limits by whole turns if it can (the turn nearest
// zero first); false if it cannot. A prismatic travel is only checked.
inline bool wrap_into(double& q, const Joint& j, double tolerance = 0.0) {
  if (j.type != JointType::revolute) return j.within_limits(q, tolerance);
  constexpr double kHalfTurn = 3.14159265358979323846, kTurn = 2 * kHalfTurn;
  // remainder(q, 2 pi), cheaper for the angles the subproblems return (|q| < 3 pi): there one
  // exact subtraction of the turn gives the same.
  double a = q;
  if (a > kHalfTurn) a -= kTurn;
  else if (a < -kHalfTurn) a += kTurn;
  if (std::abs(a) > kHalfTurn) a = std::remainder(q, kTurn);
  if (a < j.lower) a += kTurn;
  if (a > j.upper) a -= kTurn;
  q = a;
  return j.within_limits(a, tolerance);
}

inline double distance_to_line(const Vector3& p, const Line& l) {
  return (p - l.point).cross(l.dir).norm();
}

// An angle with its sine and cosine, which the subproblems know without computing them from
// the angle (a rotation by it then needs no trigonometry).
struct Angle {
  double t = 0.0, s = 0.0, c = 1.0;
};

// The angle of the vector (x, y).
inline Angle angle_of(double x, double y) {
  const double h = std::sqrt(x * x + y * y);
  if (!(h > 0)) return {};
  return {std::atan2(y, x), y / h, x / h};
}

// Subproblem 1: the angle that turns p onto q about the axis (w through r).
inline Angle subproblem1_angle(const Vector3& w, const Vector3& r, const Vector3& p,
                               const Vector3& q) {
  Vector3 u = p - r, v = q - r;
  Vector3 up = u - w * w.dot(u), vp = v - w * w.dot(v);
  return angle_of(up.dot(vp), w.dot(up.cross(vp)));
}
inline double subproblem1(const Vector3& w, const Vector3& r, const Vector3& p, const Vector3& q) {
  return subproblem1_angle(w, r, p, q).t;
}

// Up to two answers of a subproblem, on the stack.
template <class T>
struct Two {
  std::array<T, 2> v;
  int count = 0;
  void push(const T& x) { v[static_cast<std::size_t>(count++)] = x; }
  const T* begin() const { return v.data(); }
  const T* end() const { return v.data() + count; }
};

// Subproblem 2: exp(w1 t1) exp(w2 t2) p = q, axes meeting at r. Up to two (t1, t2).
inline Two<std::pair<Angle, Angle>> subproblem2(const Vector3& w1, const Vector3& w2,
                                                const Vector3& r, const Vector3& p,
                                                const Vector3& q) {
  Vector3 u = p - r, v = q - r;
  double c = w1.dot(w2);
  double den = c * c - 1.0;
  double alpha = (c * w2.dot(u) - w1.dot(v)) / den;
  double beta = (c * w1.dot(v) - w2.dot(u)) / den;
  Vector3 cr = w1.cross(w2);
  double g2 =
      (u.squaredNorm() - alpha * alpha - beta * beta - 2 * alpha * beta * c) / cr.squaredNorm();
  Two<std::pair<Angle, Angle>> out;
  if (g2 < -1e-9 * std::max(1.0, u.squaredNorm())) return out;
  double g = std::sqrt(std::max(g2, 0.0));
  for (double sign : {1.0, -1.0}) {
    Vector3 z = alpha * w1 + beta * w2 + sign * g * cr;
    Vector3 cpt = z + r;
    out.push({subproblem1_angle(w1, r, cpt, q), subproblem1_angle(w2, r, p, cpt)});
    if (g == 0.0) break;
  }
  return out;
}

// Subproblem 3: |exp(w t) p - q| = delta. Up to two t, with their sines and cosines.
inline Two<Angle> subproblem3_angles(const Vector3& w, const Vector3& r, const Vector3& p,
                                     const Vector3& q, double delta) {
  Vector3 u = p - r, v = q - r;
  Vector3 up = u - w * w.dot(u), vp = v - w * w.dot(v);
  double d2 = delta * delta - std::pow(w.dot(p - q), 2);
  double nu = up.norm(), nv = vp.norm();
  Two<Angle> out;
  if (nu < 1e-12 || nv < 1e-12) return out;
  const Angle theta0 = angle_of(up.dot(vp), w.dot(up.cross(vp)));
  double arg = (nu * nu + nv * nv - d2) / (2 * nu * nv);
  if (arg > 1.0 + 1e-9 || arg < -1.0 - 1e-9) return out;
  const double cp = std::clamp(arg, -1.0, 1.0), sp = std::sqrt(1.0 - cp * cp);
  const double phi = std::acos(cp);
  // theta0 +- phi, its sine and cosine by the sum formulas.
  out.push({theta0.t + phi, theta0.s * cp + theta0.c * sp, theta0.c * cp - theta0.s * sp});
  if (phi > 1e-12)
    out.push({theta0.t - phi, theta0.s * cp - theta0.c * sp, theta0.c * cp + theta0.s * sp});
  return out;
}

}  // namespace cellvisor::kinematics::detail
