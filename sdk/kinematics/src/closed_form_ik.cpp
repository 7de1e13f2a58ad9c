// Closed-form inverse kinematics by the Paden-Kahan subproblems, on the space-frame POE
// T(q) = exp([S1] q1) ... exp([S6] q6) M obtained from the Local POE model at q = 0.
#include <array>
#include <cmath>
#include <numbers>

#include "cellvisor/kinematics/ik.hpp"
#include "cellvisor/kinematics/kinematics.hpp"
#include "subproblems.hpp"

namespace cellvisor::kinematics {

namespace {

using namespace detail;

Pose screw_exp(const Twist& s, double t) {
  return exp_se3(s, t);
}

}  // namespace

ClosedFormIk::ClosedFormIk(const RobotModel& model) : model_(&model) {
  LinkFrames f;
  home_ = forward_kinematics(model, JointVector::Zero(model.dof()), f);
  for (int i = 0; i < 6; ++i)
    screws_[static_cast<std::size_t>(i)] = f[i].transform(model.joint(i).screw());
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
  const RobotModel& m = *model_;
  const Pose g1 = target * home_.inverse();
  auto axis = [&](int i) { return screws_[static_cast<std::size_t>(i)].angular; };
  const Vector3 pw_target = g1 * wrist_;

  // A point on axis 3 (the screw (w; v) with v = -w x r has r = w x v for unit w).
  const Vector3 r3 = axis(2).cross(screws_[2].linear);
  for (double t3 : subproblem3(axis(2), r3, wrist_, shoulder_, (pw_target - shoulder_).norm())) {
    Vector3 p3 = screw_exp(screws_[2], t3) * wrist_;
    for (auto [t1, t2] : subproblem2(axis(0), axis(1), shoulder_, p3, pw_target)) {
      Pose e123 = screw_exp(screws_[0], t1) * screw_exp(screws_[1], t2) * screw_exp(screws_[2], t3);
      Pose g2 = e123.inverse() * g1;  // = e4 e5 e6
      Vector3 p6 = wrist_ + axis(5);
      for (auto [t4, t5] : subproblem2(axis(3), axis(4), wrist_, p6, g2 * p6)) {
        Pose e45 = screw_exp(screws_[3], t4) * screw_exp(screws_[4], t5);
        // A point off axis 6 fixes its angle.
        Vector3 off = axis(5).unitOrthogonal();
        Vector3 p = wrist_ + off;
        double t6 = subproblem1(axis(5), wrist_, p, e45.inverse() * g2 * p);
        JointVector q(6);
        q << t1, t2, t3, t4, t5, t6;
        bool inside = true;
        for (int i = 0; i < 6 && inside; ++i) {
          double a = std::remainder(q[i], 2 * std::numbers::pi);
          const Joint& j = m.joint(i);
          if (a < j.lower) a += 2 * std::numbers::pi;
          if (a > j.upper) a -= 2 * std::numbers::pi;
          inside = j.within_limits(a);
          q[i] = a;
        }
        if (!inside) continue;
        Pose T = forward_kinematics(m, q);
        if (position_error(T, target) > tolerance || orientation_error(T, target) > tolerance)
          continue;
        bool duplicate = false;
        for (int k = 0; k < out.count; ++k)
          duplicate = duplicate || (out.q[static_cast<std::size_t>(k)] - q).norm() < 1e-9;
        if (!duplicate) out.q[static_cast<std::size_t>(out.count++)] = q;
      }
    }
  }
}

}  // namespace cellvisor::kinematics
