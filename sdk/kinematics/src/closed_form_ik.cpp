// Closed-form inverse kinematics by the Paden-Kahan subproblems, on the space-frame POE
// T(q) = exp([S1] q1) ... exp([S6] q6) M obtained from the Local POE model at q = 0.
#include <array>
#include <cmath>
#include <limits>

#include "cellvisor/kinematics/ik.hpp"
#include "cellvisor/kinematics/kinematics.hpp"
#include "joint_transform.hpp"
#include "subproblems.hpp"

namespace cellvisor::kinematics {

using namespace detail;

namespace {

// exp([S] t) of a revolute screw (unit axis w through r): the rotation by t about w, and the
// translation (I - R) r that keeps the axis in place.
Pose turn(const Vector3& w, const Vector3& r, double t) {
  double s, c;
  sin_cos(t, s, c);
  const double v = 1.0 - c;
  const double xs = w.x() * s, ys = w.y() * s, zs = w.z() * s;
  const double xv = w.x() * v, yv = w.y() * v, zv = w.z() * v;
  Matrix3 R;
  R << w.x() * xv + c, w.y() * xv - zs, w.z() * xv + ys,  //
      w.x() * yv + zs, w.y() * yv + c, w.z() * yv - xs,    //
      w.x() * zv - ys, w.y() * zv + xs, w.z() * zv + c;
  return {R, r - R * r};
}

constexpr double kNone = std::numeric_limits<double>::infinity();

}  // namespace

// One search over the branches: every solution (no seed), or the nearest to the seed by
// branch-and-bound (the squared distance of the joints fixed so far bounds every solution
// below; a branch that cannot beat the best found is not computed).
struct ClosedFormIk::Search {
  const Pose* target = nullptr;
  const JointVector* seed = nullptr;
  double tolerance = 1e-9;
  ClosedFormSolutions* all = nullptr;
  JointVector best;
  double best_d = kNone;
};

ClosedFormIk::ClosedFormIk(const RobotModel& model) : model_(&model) {
  LinkFrames f;
  home_inverse_ = forward_kinematics(model, JointVector::Zero(model.dof()), f).inverse();
  for (int i = 0; i < 6; ++i) {
    const auto k = static_cast<std::size_t>(i);
    axis_[k] = (f[i].R * model.joint(i).axis).normalized();
    point_[k] = f[i].p;
  }
}

std::unique_ptr<ClosedFormIk> ClosedFormIk::detect(const RobotModel& model, std::string* why) {
  auto no = [&](const char* reason) {
    if (why) *why = reason;
    return std::unique_ptr<ClosedFormIk>();
  };
  if (model.dof() != 6 || !model.is_serial()) return no("not a serial arm with 6 joints");
  for (const auto& j : model.joints())
    if (j.type != JointType::revolute) return no("not all joints are revolute");
  LinkFrames f;
  forward_kinematics(model, JointVector::Zero(6), f);
  std::array<Line, 6> axes;
  for (int i = 0; i < 6; ++i)
    axes[static_cast<std::size_t>(i)] = {f[i].p, f[i].R * model.joint(i).axis};
  const double tol = 1e-9;
  auto wrist = intersection(axes[3], axes[4], tol);
  if (!wrist || distance_to_line(*wrist, axes[5]) > tol)
    return no("the last three axes do not meet in one point");
  if (axes[5].dir.cross(axes[4].dir).norm() < 1e-6) return no("wrist axes 5 and 6 are parallel");
  auto shoulder = intersection(axes[0], axes[1], tol);
  if (!shoulder) return no("the first two axes do not meet");
  if (distance_to_line(*wrist, axes[2]) < 1e-6) return no("the wrist centre lies on axis 3");
  auto ik = std::make_unique<ClosedFormIk>(model);
  ik->shoulder_ = *shoulder;
  ik->wrist_ = *wrist;
  if (why) why->clear();
  return ik;
}

std::vector<JointVector> ClosedFormIk::solve(const Pose& target, double tolerance) const {
  ClosedFormSolutions s;
  solve(target, s, tolerance);
  return {s.q.begin(), s.q.begin() + s.count};
}

void ClosedFormIk::solve(const Pose& target, ClosedFormSolutions& out, double tolerance) const {
  out.count = 0;
  Search s;
  s.target = &target;
  s.tolerance = tolerance;
  s.all = &out;
  search(s);
}

bool ClosedFormIk::solve_near(const Pose& target, const JointVector& seed, JointVector& q,
                              double tolerance) const {
  Search s;
  s.target = &target;
  s.seed = &seed;
  s.tolerance = tolerance;
  search(s);
  if (s.best_d == kNone) return false;
  q = s.best;
  return true;
}

void ClosedFormIk::search(Search& s) const {
  const RobotModel& m = *model_;
  const Pose& target = *s.target;
  const Pose g1 = target * home_inverse_;
  const Vector3 pw_target = g1 * wrist_;
  const Vector3 p6 = wrist_ + axis_[5];
  const Vector3 off = wrist_ + axis_[5].unitOrthogonal();  // a point off axis 6 fixes its angle

  JointVector q(6);
  // Joint i at angle a (wrapped into its limits) on top of the partial distance d; the new
  // partial distance, or kNone when the branch is outside the limits or cannot win.
  auto fix = [&](int i, double a, double d) {
    if (!wrap_into(a, m.joint(i))) return kNone;
    q[i] = a;
    if (!s.seed) return 0.0;
    const double e = a - (*s.seed)[i];
    const double dd = d + e * e;
    return dd < s.best_d ? dd : kNone;
  };
  // Two branches in the order of their bounds (kNone last, and not taken).
  auto order = [](std::array<double, 2>& d, std::array<int, 2>& idx, int count) {
    idx = {0, 1};
    if (count == 2 && d[1] < d[0]) idx = {1, 0};
  };

  auto leaf = [&](double d) {
    const Pose T = forward_kinematics(m, q);
    if (position_error(T, target) > s.tolerance || orientation_error(T, target) > s.tolerance)
      return;
    if (s.all) {
      for (int k = 0; k < s.all->count; ++k)
        if ((s.all->q[static_cast<std::size_t>(k)] - q).norm() < 1e-9) return;
      s.all->q[static_cast<std::size_t>(s.all->count++)] = q;
      return;
    }
    if (d < s.best_d) s.best_d = d, s.best = q;
  };

  // Wrist: (t4, t5) by subproblem 2 on g2 = e4 e5 e6, then t6.
  auto wrist = [&](const Pose& e123, double d) {
    const Pose g2 = e123.inverse() * g1;
    const auto t45 = subproblem2(axis_[3], axis_[4], wrist_, p6, g2 * p6);
    std::array<double, 2> dd{kNone, kNone};
    std::array<Eigen::Vector2d, 2> t{};
    for (int b = 0; b < t45.count; ++b) {
      const auto [t4, t5] = t45.v[static_cast<std::size_t>(b)];
      double x = fix(3, t4, d);
      if (x != kNone) x = fix(4, t5, x);
      dd[static_cast<std::size_t>(b)] = x;
      t[static_cast<std::size_t>(b)] = {q[3], q[4]};
    }
    std::array<int, 2> idx;
    order(dd, idx, t45.count);
    for (int b : idx) {
      if (b >= t45.count || !(dd[static_cast<std::size_t>(b)] < s.best_d)) continue;
      q[3] = t[static_cast<std::size_t>(b)][0];
      q[4] = t[static_cast<std::size_t>(b)][1];
      const Pose e45 = turn(axis_[3], point_[3], q[3]) * turn(axis_[4], point_[4], q[4]);
      const double t6 = subproblem1(axis_[5], wrist_, off, e45.inverse() * (g2 * off));
      const double x = fix(5, t6, dd[static_cast<std::size_t>(b)]);
      if (x != kNone) leaf(x);
    }
  };

  // Elbow: t3 by subproblem 3 (the wrist centre's distance from the shoulder), then the
  // shoulder's (t1, t2) by subproblem 2.
  const auto t3s = subproblem3(axis_[2], point_[2], wrist_, shoulder_, (pw_target - shoulder_).norm());
  std::array<double, 2> d3{kNone, kNone};
  std::array<double, 2> a3{};
  for (int b = 0; b < t3s.count; ++b) {
    d3[static_cast<std::size_t>(b)] = fix(2, t3s.v[static_cast<std::size_t>(b)], 0.0);
    a3[static_cast<std::size_t>(b)] = q[2];
  }
  std::array<int, 2> i3;
  order(d3, i3, t3s.count);
  for (int b3 : i3) {
    if (b3 >= t3s.count || !(d3[static_cast<std::size_t>(b3)] < s.best_d)) continue;
    q[2] = a3[static_cast<std::size_t>(b3)];
    const Pose e3 = turn(axis_[2], point_[2], q[2]);
    const auto t12 = subproblem2(axis_[0], axis_[1], shoulder_, e3 * wrist_, pw_target);
    std::array<double, 2> d12{kNone, kNone};
    std::array<Eigen::Vector2d, 2> t{};
    for (int b = 0; b < t12.count; ++b) {
      const auto [t1, t2] = t12.v[static_cast<std::size_t>(b)];
      double x = fix(0, t1, d3[static_cast<std::size_t>(b3)]);
      if (x != kNone) x = fix(1, t2, x);
      d12[static_cast<std::size_t>(b)] = x;
      t[static_cast<std::size_t>(b)] = {q[0], q[1]};
    }
    std::array<int, 2> i12;
    order(d12, i12, t12.count);
    for (int b : i12) {
      if (b >= t12.count || !(d12[static_cast<std::size_t>(b)] < s.best_d)) continue;
      q[0] = t[static_cast<std::size_t>(b)][0];
      q[1] = t[static_cast<std::size_t>(b)][1];
      wrist(turn(axis_[0], point_[0], q[0]) * turn(axis_[1], point_[1], q[1]) * e3,
            d12[static_cast<std::size_t>(b)]);
    }
  }
}

}  // namespace cellvisor::kinematics
