#include "cellvisor/kinematics/trajectory.hpp"

#include <cmath>
#include <cstdio>
#include <limits>

#include "cellvisor/kinematics/kinematics.hpp"

namespace cellvisor::kinematics {

namespace {

// A time law s(t) from 0 to 1 with ds/dt and d2s/dt2 limited.
struct TimeLaw {
  Profile profile = Profile::trapezoidal;
  double duration = 0, ta = 0, v = 0, a = 0;

  static TimeLaw make(Profile p, double vmax, double amax) {
    TimeLaw law;
    law.profile = p;
    if (p == Profile::quintic) {
      // s = 10 u^3 - 15 u^4 + 6 u^5 peaks at ds/dt = 1.875 / T and d2s/dt2 = (10 / sqrt 3) / T^2.
      law.duration = std::max(1.875 / vmax, std::sqrt(10.0 / std::sqrt(3.0) / amax));
      return law;
    }
    law.a = amax;
    if (vmax * vmax / amax >= 1.0) {  // never reaches the cruise speed: a triangle
      law.ta = std::sqrt(1.0 / amax);
      law.v = amax * law.ta;
      law.duration = 2 * law.ta;
    } else {
      law.v = vmax;
      law.ta = vmax / amax;
      law.duration = law.ta + 1.0 / vmax;
    }
    return law;
  }

  void at(double t, double& s, double& sd, double& sdd) const {
    t = std::clamp(t, 0.0, duration);
    if (profile == Profile::quintic) {
      double T = duration, u = t / T;
      s = u * u * u * (10 - 15 * u + 6 * u * u);
      sd = 30 * u * u * (1 - 2 * u + u * u) / T;
      sdd = 60 * u * (1 - 3 * u + 2 * u * u) / (T * T);
      return;
    }
    if (t < ta) {
      s = 0.5 * a * t * t, sd = a * t, sdd = a;
    } else if (t <= duration - ta) {
      s = 0.5 * a * ta * ta + v * (t - ta), sd = v, sdd = 0;
    } else {
      double r = duration - t;
      s = 1.0 - 0.5 * a * r * r, sd = a * r, sdd = -a;
    }
  }
};

std::vector<double> sample_times(double duration, double period) {
  std::vector<double> ts;
  for (long k = 0;; ++k) {
    double t = static_cast<double>(k) * period;
    if (t >= duration - 1e-12) break;
    ts.push_back(t);
  }
  ts.push_back(duration);
  return ts;
}

Trajectory refuse(int sample, std::string reason) {
  Trajectory t;
  t.ok = false;
  t.failed_sample = sample;
  t.reason = std::move(reason);
  return t;
}

std::string fmt(const char* f, double a, double b = 0) {
  char buf[160];
  std::snprintf(buf, sizeof buf, f, a, b);
  return buf;
}

std::string check_limits(const RobotModel& m, const JointVector& q, const char* what) {
  if (q.size() != m.dof()) return std::string(what) + " has " + std::to_string(q.size()) + " joints, the model " + std::to_string(m.dof());
  int v = m.first_violation(q);
  if (v >= 0) return std::string(what) + ": joint \"" + m.joint(v).name + "\" outside its limits" + fmt(" (%.6g not in ", q[v]) + fmt("[%.6g, %.6g])", m.joint(v).lower, m.joint(v).upper);
  return {};
}

}  // namespace

Trajectory plan_joint_move(const RobotModel& model, const JointVector& from, const JointVector& to,
                           const JointLimits& limits, Profile profile, double period) {
  const int n = model.dof();
  if (!(period > 0)) return refuse(0, "the sampling period must be positive");
  if (auto e = check_limits(model, from, "start"); !e.empty()) return refuse(0, e);
  if (auto e = check_limits(model, to, "target"); !e.empty()) return refuse(0, e);
  if (limits.max_velocity.size() != n || limits.max_acceleration.size() != n)
    return refuse(0, "velocity and acceleration limits need one value per joint");
  // The common law s(t): the most constrained joint sets it, so every joint stays within its
  // own limits and all arrive together.
  double vs = std::numeric_limits<double>::infinity(), as = vs;
  JointVector d = to - from;
  for (int i = 0; i < n; ++i) {
    if (!(limits.max_velocity[i] > 0) || !(limits.max_acceleration[i] > 0))
      return refuse(0, "joint \"" + model.joint(i).name + "\": velocity and acceleration limits must be positive");
    if (std::abs(d[i]) < 1e-15) continue;
    vs = std::min(vs, limits.max_velocity[i] / std::abs(d[i]));
    as = std::min(as, limits.max_acceleration[i] / std::abs(d[i]));
  }
  Trajectory traj;
  traj.ok = true;
  if (!std::isfinite(vs)) {
    traj.samples.push_back({0.0, from, JointVector::Zero(n), JointVector::Zero(n)});
    return traj;
  }
  TimeLaw law = TimeLaw::make(profile, vs, as);
  traj.duration = law.duration;
  for (double t : sample_times(law.duration, period)) {
    double s, sd, sdd;
    law.at(t, s, sd, sdd);
    traj.samples.push_back({t, JointVector(from + d * s), JointVector(d * sd), JointVector(d * sdd)});
  }
  traj.samples.back().q = to;
  return traj;
}

Trajectory plan_cartesian_line(const RobotModel& model, const JointVector& from, const Pose& to,
                               const CartesianLimits& limits, double period) {
  const int n = model.dof();
  if (!(period > 0)) return refuse(0, "the sampling period must be positive");
  if (auto e = check_limits(model, from, "start"); !e.empty()) return refuse(0, e);
  if (!(limits.max_speed > 0 && limits.max_acceleration > 0 && limits.max_angular_speed > 0 && limits.max_angular_acceleration > 0))
    return refuse(0, "Cartesian speed and acceleration limits must be positive");
  const Pose start = forward_kinematics(model, from);
  const Vector3 dp = to.p - start.p;
  const double length = dp.norm();
  const double angle = log_so3(start.R.transpose() * to.R).norm();
  Trajectory traj;
  if (length < 1e-12 && angle < 1e-12) {
    traj.ok = true;
    traj.samples.push_back({0.0, from, JointVector::Zero(n), JointVector::Zero(n)});
    return traj;
  }
  double vs = std::numeric_limits<double>::infinity(), as = vs;
  if (length > 1e-12) vs = std::min(vs, limits.max_speed / length), as = std::min(as, limits.max_acceleration / length);
  if (angle > 1e-12)
    vs = std::min(vs, limits.max_angular_speed / angle), as = std::min(as, limits.max_angular_acceleration / angle);
  TimeLaw law = TimeLaw::make(Profile::trapezoidal, vs, as);

  IkOptions opt;
  opt.use_closed_form = false;  // follow the branch of the previous sample
  IkSolver ik(model, opt);
  const bool check_speed = limits.max_joint_velocity.size() == n;
  JointVector prev = from;
  std::vector<double> times = sample_times(law.duration, period);
  traj.samples.reserve(times.size());
  for (std::size_t k = 0; k < times.size(); ++k) {
    const int index = static_cast<int>(k);
    double s, sd, sdd;
    law.at(times[k], s, sd, sdd);
    Pose target{slerp(start.R, to.R, s), start.p + dp * s};
    IkResult r = ik.refine(target, prev, 60);
    if (!r.converged) {
      int at_limit = -1;
      for (int i = 0; i < n; ++i)
        if (std::abs(r.q[i] - model.joint(i).lower) < 1e-9 || std::abs(r.q[i] - model.joint(i).upper) < 1e-9) at_limit = i;
      std::string why = at_limit >= 0 ? "joint \"" + model.joint(at_limit).name + "\" reaches its limit"
                                      : std::string("the pose is out of reach");
      return refuse(index, why + fmt(" (residual %.3g m, %.3g rad)", r.position_error, r.orientation_error));
    }
    double w = manipulability(model, r.q);
    if (w < limits.min_manipulability)
      return refuse(index, fmt("too close to a singularity (manipulability %.3g < %.3g)", w, limits.min_manipulability));
    if (k > 0) {
      const double dt = times[k] - times[k - 1];
      for (int i = 0; i < n; ++i) {
        double speed = std::abs(r.q[i] - prev[i]) / dt;
        if (check_speed && speed > limits.max_joint_velocity[i])
          return refuse(index, "joint \"" + model.joint(i).name + "\"" + fmt(" would move at %.4g (limit %.4g)", speed, limits.max_joint_velocity[i]));
        // A jump of a large fraction of a turn in one period is a change of branch, not motion.
        if (std::abs(r.q[i] - prev[i]) > 0.5)
          return refuse(index, "joint \"" + model.joint(i).name + "\"" + fmt(" jumps by %.3g rad between samples (branch change near a singularity)", r.q[i] - prev[i]));
      }
    }
    traj.samples.push_back({times[k], r.q, JointVector::Zero(n), JointVector::Zero(n)});
    prev = r.q;
  }
  // Joint rates by differences over the samples (the path is exact at every sample).
  const std::size_t N = traj.samples.size();
  for (std::size_t k = 0; k < N && N > 1; ++k) {
    std::size_t a = k == 0 ? 0 : k - 1, b = k + 1 == N ? N - 1 : k + 1;
    traj.samples[k].qd = (traj.samples[b].q - traj.samples[a].q) / (traj.samples[b].t - traj.samples[a].t);
  }
  traj.samples.front().qd.setZero();
  traj.samples.back().qd.setZero();
  for (std::size_t k = 1; k + 1 < N; ++k)
    traj.samples[k].qdd = (traj.samples[k + 1].qd - traj.samples[k - 1].qd) / (traj.samples[k + 1].t - traj.samples[k - 1].t);
  traj.ok = true;
  traj.duration = law.duration;
  return traj;
}

}  // namespace cellvisor::kinematics
