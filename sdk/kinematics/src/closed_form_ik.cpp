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
  home_ = forward_kinematics(model, JointVector::Zero(model.dof()), f);
  home_inverse_ = home_.inverse();
  for (int i = 0; i < 6; ++i) {
    const auto k = static_cast<std::size_t>(i);
    axis_[k] = (f[i].R * model.joint(i).axis).normalized();
    point_[k] = f[i].p;
    screw_[k] = RevoluteScrew(axis_[k], point_[k]);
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
  std::array<Angle, 6> at;  // each joint's angle as solved, with its sine and cosine
  // Joint i at angle a (wrapped into its limits) on top of the partial distance d; the new
  // partial distance, or kNone when the branch is outside the limits or cannot win.
  auto fix = [&](int i, Angle a, double d) {
    if (!wrap_into(a.t, m.joint(i))) return kNone;  // whole turns: the same sine and cosine
    q[i] = a.t;
    at[static_cast<std::size_t>(i)] = a;
    if (!s.seed) return 0.0;
    const double e = a.t - (*s.seed)[i];
    const double dd = d + e * e;
    return dd < s.best_d ? dd : kNone;
  };
  auto turn = [&](int i) {
    const Angle& a = at[static_cast<std::size_t>(i)];
    return screw_[static_cast<std::size_t>(i)].exp(a.s, a.c);
  };
  // Two branches in the order of their bounds (kNone last, and not taken).
  auto order = [](std::array<double, 2>& d, std::array<int, 2>& idx, int count) {
    idx = {0, 1};
    if (count == 2 && d[1] < d[0]) idx = {1, 0};
  };

  // The rotation angle between R and R_target is within tol exactly when
  // |R - R_target|_F^2 = 8 sin^2(angle / 2) is within 8 sin^2(tol / 2): no logarithm needed.
  const double half = 0.5 * s.tolerance, rotation_bound = 8 * half * half;  // sin x = x here
  // A candidate is checked by the product of exponentials it was solved from, T = e1 ... e6 M
  // (equal to the Local POE forward kinematics to rounding): the subproblems return the nearest
  // angles also where no exact answer exists (a clamped cosine, a point off the sphere), and
  // then T misses the target.
  auto leaf = [&](double d, const Pose& T) {
    if (position_error(T, target) > s.tolerance ||
        (T.R - target.R).squaredNorm() > rotation_bound)
      return;
    if (s.all) {
      for (int k = 0; k < s.all->count; ++k)
        if ((s.all->q[static_cast<std::size_t>(k)] - q).norm() < 1e-9) return;
      s.all->q[static_cast<std::size_t>(s.all->count++)] = q;
      return;
    }
    if (d < s.best_d) s.best_d = d, s.best = q;
  };

  // A pair of joints (first, first + 1) from subproblem 2's branches, the nearer first: calls
  // next(d) with the pair fixed, for every branch that can still win.
  auto pairs = [&](int first, const Two<std::pair<Angle, Angle>>& branches, double d,
                   const auto& next) {
    std::array<double, 2> dd{kNone, kNone};
    std::array<std::pair<Angle, Angle>, 2> fixed{};
    for (int b = 0; b < branches.count; ++b) {
      const auto& [a, c] = branches.v[static_cast<std::size_t>(b)];
      double x = fix(first, a, d);
      if (x != kNone) x = fix(first + 1, c, x);
      dd[static_cast<std::size_t>(b)] = x;
      fixed[static_cast<std::size_t>(b)] = {at[static_cast<std::size_t>(first)],
                                            at[static_cast<std::size_t>(first + 1)]};
    }
    std::array<int, 2> idx;
    order(dd, idx, branches.count);
    for (int b : idx) {
      if (b >= branches.count || !(dd[static_cast<std::size_t>(b)] < s.best_d)) continue;
      const auto& [a, c] = fixed[static_cast<std::size_t>(b)];
      at[static_cast<std::size_t>(first)] = a;
      at[static_cast<std::size_t>(first + 1)] = c;
      q[first] = a.t;
      q[first + 1] = c.t;
      next(dd[static_cast<std::size_t>(b)]);
    }
  };

  // Elbow: t3 by subproblem 3 (the wrist centre's distance from the shoulder), then the
  // shoulder's (t1, t2) by subproblem 2, the wrist's (t4, t5) by subproblem 2 on
  // g2 = e4 e5 e6, and t6 by subproblem 1.
  const auto t3s =
      subproblem3_angles(axis_[2], point_[2], wrist_, shoulder_, (pw_target - shoulder_).norm());
  std::array<double, 2> d3{kNone, kNone};
  std::array<Angle, 2> a3{};
  for (int b = 0; b < t3s.count; ++b) {
    d3[static_cast<std::size_t>(b)] = fix(2, t3s.v[static_cast<std::size_t>(b)], 0.0);
    a3[static_cast<std::size_t>(b)] = at[2];
  }
  std::array<int, 2> i3;
  order(d3, i3, t3s.count);
  for (int b3 : i3) {
    if (b3 >= t3s.count || !(d3[static_cast<std::size_t>(b3)] < s.best_d)) continue;
    at[2] = a3[static_cast<std::size_t>(b3)];
    q[2] = at[2].t;
    const Pose e3 = turn(2);
    const auto t12 = subproblem2(axis_[0], axis_[1], shoulder_, e3 * wrist_, pw_target);
    pairs(0, t12, d3[static_cast<std::size_t>(b3)], [&](double d12) {
      const Pose e123 = turn(0) * turn(1) * e3;
      const Pose g2 = e123.inverse() * g1;
      const auto t45 = subproblem2(axis_[3], axis_[4], wrist_, p6, g2 * p6);
      pairs(3, t45, d12, [&](double d45) {
        const Pose e45 = turn(3) * turn(4);
        const Angle t6 = subproblem1_angle(axis_[5], wrist_, off, e45.inverse() * (g2 * off));
        const double d6 = fix(5, t6, d45);
        if (d6 != kNone) leaf(d6, e123 * e45 * turn(5) * home_);
      });
    });
  }
}

}  // namespace cellvisor::kinematics
