#include "cellvisor/design/evaluate.hpp"

#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>

#include "cellvisor/kinematics/dynamics.hpp"
#include "cellvisor/kinematics/error.hpp"
#include "cellvisor/kinematics/ik.hpp"
#include "cellvisor/kinematics/kinematics.hpp"

namespace cellvisor::design {

namespace {

struct Segment {
  int link;
  kin::Vector3 a, b;  // in the link frame
  double radius;
};

std::vector<Segment> segments(const kin::RobotModel& model) {
  std::vector<Segment> out;
  for (const auto& v : model.visuals()) {
    const auto& g = v.geometry;
    kin::Vector3 half = kin::Vector3::Zero();
    double r = 0;
    if (g.shape == kin::Geometry::Shape::cylinder) {
      half = kin::Vector3(0, 0, g.size.y() / 2);
      r = g.size.x();
    } else if (g.shape == kin::Geometry::Shape::box) {
      int k = 0;
      g.size.maxCoeff(&k);
      half[k] = g.size[k] / 2;
      kin::Vector3 rest = g.size / 2;
      rest[k] = 0;
      r = rest.norm();
    } else {
      continue;
    }
    out.push_back({v.link, g.origin * (-half), g.origin * half, r});
  }
  return out;
}

// Does the segment a-b come within r of the box (the box grown by r: a slight overestimate at
// its edges, on the safe side)?
bool hits(const kin::Vector3& a, const kin::Vector3& b, double r, const KeepOutBox& box) {
  double t0 = 0, t1 = 1;
  const kin::Vector3 d = b - a;
  for (int k = 0; k < 3; ++k) {
    const double lo = box.min[k] - r, hi = box.max[k] + r;
    if (std::abs(d[k]) < 1e-15) {
      if (a[k] < lo || a[k] > hi) return false;
      continue;
    }
    double ta = (lo - a[k]) / d[k], tb = (hi - a[k]) / d[k];
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
    if (t0 > t1) return false;
  }
  return true;
}

double manipulability_of(const kin::Jacobian& J, bool position_only) {
  const int n = static_cast<int>(J.cols());
  const int rows = position_only ? 3 : 6;
  const auto Jr = J.bottomRows(rows);
  if (n <= rows) {
    kin::JointMatrix JtJ = Jr.transpose() * Jr;
    return std::sqrt(std::max(0.0, JtJ.determinant()));
  }
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, 6, 6> JJt = Jr * Jr.transpose();
  return std::sqrt(std::max(0.0, JJt.determinant()));
}

// Damped least squares on the tool position alone, restarts drawn from a fixed generator.
bool position_ik(const kin::RobotModel& model, const kin::Vector3& target, double tol, int attempts,
                 kin::JointVector& q, double& err) {
  std::uint64_t rng = 0x9e3779b97f4a7c15ULL;
  auto uniform = [&rng] {
    rng = rng * 6364136223846793005ULL + 1442695040888963407ULL;
    return double(rng >> 11) / double(1ULL << 53);
  };
  const int n = model.dof();
  kin::JointVector best = q;
  double best_err = 1e300;
  for (int a = 0; a < attempts; ++a) {
    if (a > 0)
      for (int i = 0; i < n; ++i)
        q[i] = model.joint(i).lower + uniform() * (model.joint(i).upper - model.joint(i).lower);
    for (int it = 0; it < 60; ++it) {
      kin::Pose T;
      const kin::Jacobian J = kin::tool_point_jacobian(model, q, &T);
      const kin::Vector3 e = target - T.p;
      err = e.norm();
      if (err < best_err) best_err = err, best = q;
      if (err <= tol) return true;
      const auto Jv = J.bottomRows(3);
      const Eigen::Matrix3d A = Jv * Jv.transpose() + 1e-4 * Eigen::Matrix3d::Identity();
      const kin::JointVector dq = Jv.transpose() * A.ldlt().solve(e);
      q += dq;
      for (int i = 0; i < n; ++i)
        q[i] = std::clamp(q[i], model.joint(i).lower, model.joint(i).upper);
    }
  }
  q = best;
  err = best_err;
  return false;
}

}  // namespace

Evaluator::Evaluator(const Task& task, const SearchSpace& space) : task_(&task), space_(&space) {
  const kin::Pose inv = task.base.inverse();
  for (const auto& p : task.poses) targets_.push_back(inv * p.pose);
}

double Evaluator::lower_bound(int joints, double mass) const {
  return task_->objective.actuators * joints + task_->objective.mass * mass;
}

Evaluation Evaluator::evaluate(const Design& design) const {
  const Composition c = space_->check(design);
  if (!c.ok) {
    Evaluation e;
    e.reason = c.reason;
    e.cost = 10 * kInfeasible;
    return e;
  }
  const auto doc =
      space_->to_assembly(design, "candidate", space_->inventory().catalog_path.string());
  return evaluate(
      kin::AssemblyIncidenceMatrix::from_json(doc, *space_->inventory().catalog, "candidate"));
}

Evaluation Evaluator::evaluate(const kin::AssemblyIncidenceMatrix& aim) const {
  Evaluation e;
  kin::RobotModel model;
  try {
    model = kin::generate_model(aim);
  } catch (const kin::KinematicsError& err) {
    e.reason = std::string("model generation: ") + err.what();
    e.cost = 10 * kInfeasible;
    return e;
  }
  double mass = 0;
  for (std::size_t i = 0; i < aim.instances().size(); ++i)
    if (static_cast<int>(i) != aim.root()) mass += aim.instances()[i].spec->mass();
  std::vector<double> rated;
  for (const auto& j : model.joints()) {
    const auto dot = j.name.find('.');
    const std::string inst = j.name.substr(0, dot);
    const int k = aim.find_instance(inst);
    double effort = 0;
    if (k >= 0)
      for (const auto& js : aim.instances()[static_cast<std::size_t>(k)].spec->joints)
        if (dot == std::string::npos || js.name == j.name.substr(dot + 1)) effort = js.max_effort;
    rated.push_back(effort);
  }
  return evaluate(model, rated, mass);
}

Evaluation Evaluator::evaluate(const kin::RobotModel& model_in, const std::vector<double>& rated,
                               double mass) const {
  Evaluation e;
  kin::RobotModel model = model_in;
  model.set_gravity(task_->base.R.transpose() * kin::Vector3(0, 0, -9.81));
  const Task& task = *task_;
  const Objective& w = task.objective;
  const int n = model.dof();
  e.actuators = n;
  e.mass = mass;
  for (int i = 0; i < n; ++i)
    e.loads.push_back({model.joint(i).name, 0.0, rated[static_cast<std::size_t>(i)]});
  auto infeasible = [&](std::string why) {
    e.feasible = false;
    e.reason = std::move(why);
    // How far from feasible, not how cheap: the poses still missing, then how far the first
    // missing one is (in metres, capped at 1), so a search is drawn towards reaching them.
    const double missing = static_cast<double>(task.poses.size()) - e.poses_reached;
    const double gap = e.poses.empty() ? 1.0 : std::min(1.0, e.poses.back().position_error);
    e.cost = kInfeasible + 1e4 * missing + 1e3 * gap + 1e-3 * mass;
    return e;
  };
  if (n == 0) return infeasible("no actuated joint");

  // A bound on the reach: the lengths between successive joint frames, the prismatic strokes and
  // the tool, from the first joint's frame.
  double reach = model.tool().p.norm();
  for (int i = 0; i < n; ++i) {
    const auto& j = model.joint(i);
    if (i > 0) reach += j.origin.p.norm();
    if (j.type == kin::JointType::prismatic)
      reach += std::max(std::abs(j.lower), std::abs(j.upper));
  }
  const kin::Vector3 first = model.joint(0).origin.p;

  const auto segs = segments(model);
  kin::IkOptions opt;
  opt.max_attempts = task.ik_attempts;
  opt.max_iterations = 60;
  opt.time_budget =
      std::chrono::seconds(30);  // bounded by attempts: the same answer on any machine
  kin::IkSolver ik(model, opt);
  kin::JointVector q = kin::JointVector::Zero(n);
  for (int i = 0; i < n; ++i) q[i] = std::clamp(0.0, model.joint(i).lower, model.joint(i).upper);
  kin::LinkFrames frames;
  double min_manip = 1e300, ratio = 0;
  e.poses.reserve(task.poses.size());
  for (std::size_t k = 0; k < task.poses.size(); ++k) {
    const TaskPose& tp = task.poses[k];
    const kin::Pose& target = targets_[k];
    PoseResult pr;
    if ((target.p - first).norm() > reach + tp.position_tolerance) {
      pr.position_error = (target.p - first).norm() - reach;
      e.poses.push_back(pr);
      return infeasible("pose \"" + tp.name + "\" is beyond the arm's reach (" +
                        std::to_string(static_cast<int>(std::lround(pr.position_error * 1000))) +
                        " mm short)");
    }
    if (tp.position_only) {
      double err = 0;
      pr.reached = position_ik(model, target.p, tp.position_tolerance, task.ik_attempts, q, err);
      pr.position_error = err;
    } else {
      ik.options().position_tolerance = tp.position_tolerance;
      ik.options().orientation_tolerance = tp.orientation_tolerance;
      const kin::IkResult r = ik.solve(target, q);
      pr.reached = r.converged;
      pr.position_error = r.position_error;
      pr.orientation_error = r.orientation_error;
      if (r.converged) q = r.q;
    }
    pr.q = q;
    if (!pr.reached) {
      e.poses.push_back(pr);
      char buf[160];
      std::snprintf(
          buf, sizeof buf,
          "pose \"%s\" out of reach (best %.1f mm, %.3f rad away, within the joint limits)",
          tp.name.c_str(), pr.position_error * 1000, pr.orientation_error);
      return infeasible(buf);
    }
    // Links against the keep-out boxes.
    kin::forward_kinematics(model, q, frames);
    for (const Segment& s : segs) {
      const kin::Pose T = s.link < 0 ? task.base : task.base * frames[s.link];
      const kin::Vector3 a = T * s.a, b = T * s.b;
      for (const auto& box : task.keep_out)
        if (hits(a, b, s.radius, box)) {
          pr.collision = box.name;
          e.poses.push_back(pr);
          const std::string link =
              s.link < 0 ? std::string("the base") : "the link of " + model.joint(s.link).name;
          return infeasible(link + " enters keep-out box \"" + box.name + "\" at pose \"" +
                            tp.name + "\"");
        }
    }
    // Dexterity and static torques.
    kin::Pose T;
    const kin::Jacobian J = kin::tool_point_jacobian(model, q, &T);
    pr.manipulability = manipulability_of(J, tp.position_only);
    min_manip = std::min(min_manip, pr.manipulability);
    kin::Wrench F = task.tool_wrench;
    const kin::Vector3 f = task.payload_mass * (T.R.transpose() * model.gravity());
    F.force += f;
    F.torque += task.payload_com.cross(f);
    const kin::JointVector zero = kin::JointVector::Zero(n);
    const kin::JointVector tau = kin::inverse_dynamics(model, q, zero, zero, F);
    for (int i = 0; i < n; ++i) {
      auto& load = e.loads[static_cast<std::size_t>(i)];
      load.peak = std::max(load.peak, std::abs(tau[i]));
      if (load.rated > 0) ratio = std::max(ratio, std::abs(tau[i]) / load.rated);
    }
    e.poses.push_back(pr);
    if (ratio > 1.0) {
      for (const auto& load : e.loads)
        if (load.rated > 0 && load.peak > load.rated) {
          char buf[200];
          std::snprintf(buf, sizeof buf, "joint %s holds %.1f against a rated %.1f at pose \"%s\"",
                        load.joint.c_str(), load.peak, load.rated, tp.name.c_str());
          e.torque_ratio = ratio;
          return infeasible(buf);
        }
    }
    ++e.poses_reached;
  }
  e.feasible = true;
  e.reason = "feasible";
  e.min_manipulability = min_manip;
  e.torque_ratio = ratio;
  e.term_actuators = w.actuators * n;
  e.term_mass = w.mass * mass;
  e.term_dexterity = w.dexterity / (1.0 + 100.0 * min_manip);
  e.term_torque = w.torque * ratio;
  e.cost = e.term_actuators + e.term_mass + e.term_dexterity + e.term_torque;
  return e;
}

Evaluation Evaluator::evaluate_safely(const Design& design) const {
  try {
    return evaluate(design);
  } catch (const std::exception& e) {
    Evaluation x;
    x.reason = e.what();
    x.cost = 10 * kInfeasible;
    return x;
  }
}

}  // namespace cellvisor::design
