// Inverse and forward kinematics, Jacobians and the singularity measure of closed-chain robots.
#include <Eigen/LU>
#include <Eigen/SVD>
#include <cmath>
#include <cstdio>
#include <deque>
#include <limits>
#include <map>
#include <numbers>
#include <tuple>

#include "cellvisor/kinematics/dynamics.hpp"
#include "cellvisor/kinematics/error.hpp"
#include "cellvisor/kinematics/ik.hpp"
#include "cellvisor/kinematics/kinematics.hpp"
#include "cellvisor/kinematics/parallel.hpp"
#include "subproblems.hpp"

namespace cellvisor::kinematics {

using namespace detail;

namespace {

// Loop-closure systems on the stack: at most six legs (30 rows) and kMaxJoints unknowns.
constexpr int kMaxRows = 30;
using ClosureMatrix =
    Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxRows, kMaxJoints>;
using ClosureVector = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxRows, 1>;
using SquareMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxRows, kMaxRows>;

std::string format(const char* fmt, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, fmt, v);
  return buf;
}

double joint_distance(const JointVector& a, const JointVector& b) {
  return (a - b).squaredNorm();
}

// Passive and actuated columns of the loop-closure Jacobian: loop k (leg k against leg 0) has
// rows 6(k-1)..6k-1, d(T_k T_0^-1) = J_k dq_k - J_0 dq_0 (space twists).
struct Closure {
  ClosureVector residual;  // log(T_k T_0^-1), stacked
  ClosureMatrix passive;   // columns: passive joints in order
  ClosureMatrix active;    // columns: actuated joints in order
  Pose platform;           // through leg 0
  double error = 0;        // max position / orientation disagreement
};

void closure(const ParallelModel& m, const JointVector& q, bool with_jacobian, Closure& c) {
  const auto& legs = m.legs();
  const int loops = static_cast<int>(legs.size()) - 1;
  const int np = m.joint_count() - m.dof();
  c.residual.resize(6 * loops);
  if (with_jacobian) {
    c.passive.setZero(6 * loops, np);
    c.active.setZero(6 * loops, m.dof());
  }
  // Column of every joint among the passive or the actuated ones.
  std::array<int, kMaxJoints> column{};
  std::array<bool, kMaxJoints> is_active{};
  {
    int ip = 0, ia = 0;
    std::size_t next = 0;
    const auto& act = m.actuated_indices();
    for (int i = 0; i < m.joint_count(); ++i) {
      bool a = next < act.size() && act[next] == i;
      if (a) ++next;
      is_active[static_cast<std::size_t>(i)] = a;
      column[static_cast<std::size_t>(i)] = a ? ia++ : ip++;
    }
  }
  Pose T0;
  Jacobian J0;
  c.error = 0;
  for (int k = 0; k <= loops; ++k) {
    const auto& leg = legs[static_cast<std::size_t>(k)];
    JointVector qk = q.segment(leg.offset, leg.chain.dof());
    Pose Tk = forward_kinematics(leg.chain, qk);
    Jacobian Jk;
    if (with_jacobian) Jk = space_jacobian(leg.chain, qk);
    if (k == 0) {
      T0 = Tk;
      J0 = Jk;
      c.platform = Tk;
      continue;
    }
    c.residual.segment<6>(6 * (k - 1)) = log_se3(Tk * T0.inverse());
    c.error = std::max({c.error, position_error(Tk, T0), orientation_error(Tk, T0)});
    if (!with_jacobian) continue;
    auto put = [&](int leg_index, const Jacobian& J, double sign) {
      const auto& l = legs[static_cast<std::size_t>(leg_index)];
      for (int j = 0; j < l.chain.dof(); ++j) {
        auto g = static_cast<std::size_t>(l.offset + j);
        auto& M = is_active[g] ? c.active : c.passive;
        M.block<6, 1>(6 * (k - 1), column[g]) += sign * J.col(j);
      }
    };
    put(k, Jk, 1.0);
    put(0, J0, -1.0);
  }
}

// The reduced square loop-closure matrix in the passive joints.
SquareMatrix reduced(const ParallelModel& m, const Closure& c) {
  return m.closure_rows() * c.passive;
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Inverse kinematics

struct ParallelIk::LegSolver {
  enum class Kind { spherical6, planar3, numerical } kind = Kind::numerical;
  std::unique_ptr<ClosedFormIk> closed;
  std::unique_ptr<IkSolver> numeric;
  // planar3: the common axis w, a point on every axis, the screws and the home platform frame.
  Vector3 w, r1, r2, r3, off;
  RevoluteScrew e1, e2;
  Pose home_inverse;
};

ParallelIk::ParallelIk(const ParallelModel& model, ParallelOptions options)
    : model_(&model), options_(options) {
  for (const auto& leg : model.legs()) {
    LegSolver s;
    const RobotModel& c = leg.chain;
    bool all_revolute = true;
    for (const auto& j : c.joints()) all_revolute = all_revolute && j.type == JointType::revolute;
    if (c.dof() == 6 && all_revolute) s.closed = ClosedFormIk::detect(c);
    if (s.closed) {
      s.kind = LegSolver::Kind::spherical6;
    } else if (c.dof() == 3 && all_revolute) {
      LinkFrames f;
      Pose H = forward_kinematics(c, JointVector::Zero(3), f);
      Vector3 w = f[0].R * c.joint(0).axis;
      bool parallel = true;
      for (int i = 1; i < 3; ++i)
        parallel = parallel && (f[i].R * c.joint(i).axis).cross(w).norm() < 1e-9;
      if (parallel) {
        s.kind = LegSolver::Kind::planar3;
        s.w = w;
        s.r1 = f[0].p;
        s.r2 = f[1].p;
        s.r3 = f[2].p;
        s.off = s.r3 + w.unitOrthogonal();
        s.e1 = RevoluteScrew(w, s.r1);
        s.e2 = RevoluteScrew(w, s.r2);
        s.home_inverse = H.inverse();
      }
    }
    if (s.kind == LegSolver::Kind::numerical) {
      IkOptions o;
      o.pick = IkOptions::Pick::nearest_to_seed;
      o.position_tolerance = o.orientation_tolerance = 1e-11;
      s.numeric = std::make_unique<IkSolver>(c, o);
    }
    solvers_.push_back(std::move(s));
  }
}

ParallelIk::~ParallelIk() = default;
ParallelIk::ParallelIk(ParallelIk&&) noexcept = default;
ParallelIk& ParallelIk::operator=(ParallelIk&&) noexcept = default;

bool ParallelIk::solve_leg(int index, const Pose& platform, const JointVector* seed_all,
                           JointVector& q_all, std::string* why) const {
  const ParallelLeg& leg = model_->legs()[static_cast<std::size_t>(index)];
  const LegSolver& s = solvers_[static_cast<std::size_t>(index)];
  const RobotModel& c = leg.chain;
  const int n = c.dof();
  JointVector seed = seed_all ? JointVector(seed_all->segment(leg.offset, n))
                              : JointVector(q_all.segment(leg.offset, n));
  const double tol = options_.tolerance;
  auto fail = [&](const std::string& reason) {
    if (why) *why = "leg \"" + leg.name + "\" cannot reach the pose: " + reason;
    return false;
  };

  JointVector best;
  double best_d = std::numeric_limits<double>::infinity();
  auto within = [&](JointVector& q) {
    for (int i = 0; i < n; ++i)
      if (!wrap_into(q[i], c.joint(i), 1e-12)) return false;
    return true;
  };
  auto reaches = [&](const JointVector& q) {
    Pose T = forward_kinematics(c, q);
    return position_error(T, platform) <= tol && orientation_error(T, platform) <= tol;
  };
  // What is minimised: the distance to the seed, or without one the smallest margin to a limit
  // as a share of the range (centred).
  auto score = [&](const JointVector& q) {
    if (seed_all) return joint_distance(q, seed);
    double d = 0;
    for (int i = 0; i < n; ++i) {
      const Joint& j = c.joint(i);
      d = std::min(d, -std::min(q[i] - j.lower, j.upper - q[i]) / (j.upper - j.lower));
    }
    return 1.0 + d;
  };
  // `verified`: the closed form has already wrapped the angles and checked the pose by FK.
  auto consider = [&](JointVector q, bool verified = false) {
    if (!verified && (!within(q) || !reaches(q))) return false;
    double d = score(q);
    if (d < best_d) best_d = d, best = q;
    return true;
  };

  switch (s.kind) {
    case LegSolver::Kind::spherical6: {
      if (seed_all) {
        JointVector q;
        if (s.closed->solve_near(platform, seed, q, tol)) consider(q, true);
      } else {
        ClosedFormSolutions sols;
        s.closed->solve(platform, sols, tol);
        for (int k = 0; k < sols.count; ++k) consider(sols.q[static_cast<std::size_t>(k)], true);
      }
      if (best_d == std::numeric_limits<double>::infinity())
        return fail(
            "the spherical joint's centre is out of reach, or every solution is beyond the joint "
            "limits");
      break;
    }
    case LegSolver::Kind::planar3: {
      Pose g = platform * s.home_inverse;  // = e1 e2 e3
      Vector3 c3 = g * s.r3;
      double reach = (c3 - s.r1).norm();
      // The two elbows' solutions within the limits, the better one checked by FK first.
      int found = 0, within_limits = 0;
      std::array<JointVector, 2> q;
      std::array<double, 2> d{};
      for (const Angle& t2 : subproblem3_angles(s.w, s.r2, s.r3, s.r1, reach)) {
        Pose e2 = s.e2.exp(t2.s, t2.c);
        const Angle t1 = subproblem1_angle(s.w, s.r1, e2 * s.r3, c3);
        Pose e12 = s.e1.exp(t1.s, t1.c) * e2;
        double t3 = subproblem1(s.w, s.r3, s.off, e12.inverse() * (g * s.off));
        ++found;
        JointVector& k = q[static_cast<std::size_t>(within_limits)];
        k.resize(3);
        k << t1.t, t2.t, t3;
        if (within(k)) d[static_cast<std::size_t>(within_limits++)] = score(k);
      }
      if (within_limits == 2 && d[1] < d[0]) std::swap(q[0], q[1]), std::swap(d[0], d[1]);
      for (int k = 0; k < within_limits; ++k)
        if (reaches(q[static_cast<std::size_t>(k)])) {
          best = q[static_cast<std::size_t>(k)];
          best_d = d[static_cast<std::size_t>(k)];
          break;
        }
      if (best_d == std::numeric_limits<double>::infinity()) {
        double a = (s.r2 - s.r1).norm(), b = (s.r3 - s.r2).norm();
        if (found == 0)
          return fail("its last joint would sit " + format("%.4f", reach) +
                      " m from its base joint, the leg spans " + format("%.4f", std::abs(a - b)) +
                      " to " + format("%.4f", a + b) + " m");
        return fail(
            "the pose leaves the plane of motion, or every solution is beyond the joint limits");
      }
      break;
    }
    case LegSolver::Kind::numerical: {
      // Along a path the seed is the last sample's solution: one damped Newton descent from it
      // stays on its branch and costs a few iterations. The full search (restarts, up to
      // max_solutions, the nearest kept) is for a pose without such a seed and for a step the
      // descent cannot take.
      if (seed_all) {
        IkResult near = s.numeric->refine(platform, seed, 30);
        if (near.converged && consider(near.q)) break;
      }
      IkResult r = s.numeric->solve(platform, seed);
      if (!r.converged || !consider(r.q)) return fail("no solution found within the joint limits");
      break;
    }
  }
  if (options_.max_joint_step > 0 && seed_all) {
    Eigen::Index j = 0;
    double step = (best - seed).cwiseAbs().maxCoeff(&j);
    if (step > options_.max_joint_step)
      return fail("its branch ends here: the nearest solution moves joint \"" +
                  c.joint(static_cast<int>(j)).name + "\" by " + format("%.3f", step) +
                  ", more than the allowed step " + format("%.3f", options_.max_joint_step));
  }
  q_all.segment(leg.offset, n) = best;
  return true;
}

ParallelIkResult ParallelIk::solve(const Pose& tool, const JointVector& seed) const {
  return solve(tool, &seed);
}

ParallelIkResult ParallelIk::solve_centred(const Pose& tool) const {
  return solve(tool, nullptr);
}

ParallelIkResult ParallelIk::solve(const Pose& tool, const JointVector* seed) const {
  ParallelIkResult r;
  r.q = seed ? *seed : JointVector(JointVector::Zero(model_->joint_count()));
  const Pose platform = tool * model_->tool().inverse();
  for (int k = 0; k < static_cast<int>(model_->legs().size()); ++k) {
    if (!solve_leg(k, platform, seed, r.q, &r.reason)) {
      r.failed_leg = k;
      return r;
    }
  }
  if (options_.max_condition > 0) {
    r.condition = singularity_measure(*model_, r.q);
    if (!(r.condition <= options_.max_condition)) {
      r.reason = "the pose is too close to a singularity: the forward Jacobian's condition " +
                 format("%.3g", r.condition) + " exceeds the bound " +
                 format("%.3g", options_.max_condition);
      return r;
    }
  }
  r.ok = true;
  return r;
}

int check_path(const ParallelIk& ik, const std::vector<Pose>& path, const JointVector& seed,
               std::string* why) {
  JointVector q = seed;
  for (std::size_t i = 0; i < path.size(); ++i) {
    ParallelIkResult r = ik.solve(path[i], q);
    if (!r.ok) {
      if (why) *why = "path sample " + std::to_string(i) + ": " + r.reason;
      return static_cast<int>(i);
    }
    q = r.q;
  }
  if (why) why->clear();
  return -1;
}

// ---------------------------------------------------------------------------------------------
// Forward kinematics

ParallelFkResult forward_kinematics(const ParallelModel& m, const JointVector& actuated,
                                    const JointVector& seed, const ParallelOptions& options) {
  ParallelFkResult r;
  r.q = seed;
  const auto& act = m.actuated_indices();
  if (actuated.size() != m.dof() || seed.size() != m.joint_count()) {
    r.reason = "expected " + std::to_string(m.dof()) + " actuated joints and a seed of " +
               std::to_string(m.joint_count());
    return r;
  }
  Closure c;
  closure(m, seed, true, c);
  const double seed_det = reduced(m, c).partialPivLu().determinant();

  std::array<int, kMaxJoints> passive{};
  int np = 0;
  for (int i = 0, next = 0; i < m.joint_count(); ++i) {
    if (next < static_cast<int>(act.size()) && act[static_cast<std::size_t>(next)] == i) {
      ++next;
      continue;
    }
    passive[static_cast<std::size_t>(np++)] = i;
  }

  // Continuation: the actuators move from the seed's to the requested values in stages no
  // longer than continuation_step, Newton closing the loops after each, so the solution stays
  // in the seed's assembly mode unless a forward singularity is crossed on the way (the sign of
  // the reduced loop-closure Jacobian's determinant flips).
  const JointVector start = m.actuated(seed);
  const double span = (actuated - start).cwiseAbs().maxCoeff();
  const int stages =
      std::max(1, static_cast<int>(std::ceil(span / std::max(options.continuation_step, 1e-6))));
  double previous_det = seed_det;
  SquareMatrix A;
  r.iterations = 0;
  for (int stage = 1; stage <= stages; ++stage) {
    const bool last = stage == stages;
    const double tolerance = last ? 1e-3 * options.tolerance : 1e-6;
    JointVector a =
        last ? actuated
             : JointVector(start + (actuated - start) * (static_cast<double>(stage) / stages));
    for (std::size_t k = 0; k < act.size(); ++k) r.q[act[k]] = a[static_cast<Eigen::Index>(k)];
    for (int it = 0;; ++it, ++r.iterations) {
      closure(m, r.q, true, c);
      r.residual = c.error;
      // Newton converges quadratically: one more step takes the closure far below the
      // tolerance, so the tool pose (the closure error amplified by the Jacobian) meets it too.
      if (c.error <= tolerance) break;
      if (it >= options.max_iterations) {
        r.reason = "no assembly near the seed: the loops stay open by " + format("%.3g", c.error) +
                   " after " + std::to_string(it) +
                   " iterations (the actuator positions have no assembly there, or a forward "
                   "singularity is near)";
        return r;
      }
      A = reduced(m, c);
      ClosureVector b = -(m.closure_rows() * c.residual);
      Eigen::PartialPivLU<SquareMatrix> lu(A);
      ClosureVector dp = lu.solve(b);
      if (!dp.allFinite()) {
        r.reason =
            "the loop-closure Jacobian is singular: the passive joints are not determined "
            "(forward singularity)";
        return r;
      }
      double big = dp.cwiseAbs().maxCoeff();
      if (big > options.max_step) dp *= options.max_step / big;
      for (int i = 0; i < np; ++i) r.q[passive[static_cast<std::size_t>(i)]] += dp[i];
    }
    double det = reduced(m, c).partialPivLu().determinant();
    if ((det > 0) != (previous_det > 0)) r.mode_changed = true;
    previous_det = det;
  }
  for (int i = 0; i < np; ++i) {
    int g = passive[static_cast<std::size_t>(i)];
    for (const auto& leg : m.legs()) {
      if (g < leg.offset || g >= leg.offset + leg.chain.dof()) continue;
      double& q = r.q[g];
      if (!wrap_into(q, leg.chain.joint(g - leg.offset), 1e-12)) {
        r.reason = "the loops close with passive joint \"" + m.joint_name(g) + "\" at " +
                   format("%.4f", q) + ", beyond its limits";
        return r;
      }
    }
  }
  r.converged = true;
  r.tool = c.platform * m.tool();
  if (r.mode_changed) {
    r.reason =
        "the solution is in another assembly mode than the seed (a forward singularity lies "
        "between them)";
  }
  return r;
}

// ---------------------------------------------------------------------------------------------
// Jacobians and singularity measure

namespace {

// G at a configuration whose loop closure `c` (with its Jacobian) is known, and the LU of the
// reduced closure matrix it was solved with (the dynamics solve with it again).
struct Rates {
  Eigen::MatrixXd G;
  Eigen::PartialPivLU<SquareMatrix> lu;
};

Rates rates_of(const ParallelModel& m, const Closure& c) {
  Rates r{Eigen::MatrixXd::Zero(m.joint_count(), m.dof()),
          Eigen::PartialPivLU<SquareMatrix>(reduced(m, c))};
  ClosureMatrix B = m.closure_rows() * c.active;
  Eigen::MatrixXd qp = -Eigen::MatrixXd(r.lu.solve(B));  // passive rates per actuator rate
  const auto& act = m.actuated_indices();
  for (int j = 0, ia = 0, ip = 0; j < m.joint_count(); ++j) {
    if (ia < static_cast<int>(act.size()) && act[static_cast<std::size_t>(ia)] == j)
      r.G(j, ia++) = 1.0;
    else
      r.G.row(j) = qp.row(ip++);
  }
  return r;
}

}  // namespace

Eigen::MatrixXd joint_rates(const ParallelModel& m, const JointVector& all) {
  Closure c;
  closure(m, all, true, c);
  return rates_of(m, c).G;
}

Eigen::MatrixXd forward_jacobian(const ParallelModel& m, const JointVector& all) {
  Eigen::MatrixXd G = joint_rates(m, all);
  const auto& leg0 = m.legs()[0];
  JointVector q0 = all.segment(leg0.offset, leg0.chain.dof());
  Jacobian J0 = space_jacobian(leg0.chain, q0);
  Eigen::MatrixXd V = J0 * G.topRows(leg0.chain.dof());
  // Space twists -> angular velocity and the velocity of the tool origin.
  Vector3 p = (forward_kinematics(leg0.chain, q0) * m.tool()).p;
  for (int k = 0; k < m.dof(); ++k) {
    Vector3 w = V.col(k).head<3>();
    V.col(k).tail<3>() += w.cross(p);
  }
  return V;
}

Eigen::MatrixXd inverse_jacobian(const ParallelModel& m, const JointVector& all) {
  return forward_jacobian(m, all).completeOrthogonalDecomposition().pseudoInverse();
}

double singularity_measure(const ParallelModel& m, const JointVector& all) {
  Eigen::MatrixXd J = forward_jacobian(m, all);
  if (!J.allFinite()) return std::numeric_limits<double>::infinity();
  J.bottomRows(3) /= m.characteristic_length();
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(J);
  const auto& s = svd.singularValues();
  double lo = s[m.dof() - 1];
  if (!(lo > 0) || !std::isfinite(s[0])) return std::numeric_limits<double>::infinity();
  double k = s[0] / lo;
  return k > 1e15 ? std::numeric_limits<double>::infinity() : k;
}

// ---------------------------------------------------------------------------------------------
// Statics and dynamics

namespace {

// The rates at `all`, refused at a forward singularity.
Rates checked_rates(const ParallelModel& m, const JointVector& all) {
  Closure here;
  closure(m, all, true, here);
  Rates r = rates_of(m, here);
  if (!r.G.allFinite() || r.G.cwiseAbs().maxCoeff() > 1e12)
    throw KinematicsError(m.name(), "the efforts are not determined at a forward singularity "
                                    "(the passive joints can move with the actuators locked)");
  return r;
}

// tau_act = G^T tau_open, the tool wrench acting on leg 0's platform frame.
JointVector project(const ParallelModel& m, const JointVector& all, const Eigen::MatrixXd& G,
                    const JointVector& qd, const JointVector& qdd, const Wrench& tool_wrench) {
  Eigen::VectorXd tau_open(m.joint_count());
  for (int l = 0; l < static_cast<int>(m.legs().size()); ++l) {
    const auto& leg = m.legs()[static_cast<std::size_t>(l)];
    const int n = leg.chain.dof();
    Wrench w = l == 0 ? m.tool().transform(tool_wrench) : Wrench{};
    JointVector q = all.segment(leg.offset, n);
    JointVector v = qd.segment(leg.offset, n), a = qdd.segment(leg.offset, n);
    tau_open.segment(leg.offset, n) = inverse_dynamics(leg.chain, q, v, a, w);
  }
  return JointVector(G.transpose() * tau_open);
}

JointMotion motion_with(const ParallelModel& m, const JointVector& all, const Rates& rates,
                        const JointVector& actuated_qd, const JointVector& actuated_qdd) {
  const Eigen::MatrixXd& G = rates.G;
  if (actuated_qd.size() != m.dof() || actuated_qdd.size() != m.dof())
    throw KinematicsError(m.name(), "expected " + std::to_string(m.dof()) +
                                        " actuator velocities and accelerations");
  JointMotion out;
  out.qd = G * actuated_qd;
  out.qdd = G * actuated_qdd;
  // The passive accelerations also carry -(d/dt of the loop-closure Jacobian) qd, taken by a
  // central difference along qd (the Jacobian is smooth in q, closed or not).
  const double speed = out.qd.cwiseAbs().maxCoeff();
  if (speed > 0) {
    const double h = 1e-5 / speed;
    Closure plus, minus;
    JointVector ahead = all + h * out.qd, behind = all - h * out.qd;
    closure(m, ahead, true, plus);
    closure(m, behind, true, minus);
    Eigen::VectorXd qd_p(m.joint_count() - m.dof());
    const auto& act = m.actuated_indices();
    for (int j = 0, ia = 0, ip = 0; j < m.joint_count(); ++j) {
      if (ia < static_cast<int>(act.size()) && act[static_cast<std::size_t>(ia)] == j) ++ia;
      else qd_p[ip++] = out.qd[j];
    }
    ClosureVector jdot_qd = ((plus.passive - minus.passive) * qd_p +
                             (plus.active - minus.active) * actuated_qd) /
                            (2 * h);
    Eigen::VectorXd extra =
        -Eigen::VectorXd(rates.lu.solve(m.closure_rows() * jdot_qd));
    for (int j = 0, ia = 0, ip = 0; j < m.joint_count(); ++j) {
      if (ia < static_cast<int>(act.size()) && act[static_cast<std::size_t>(ia)] == j) ++ia;
      else out.qdd[j] += extra[ip++];
    }
  }
  return out;
}

}  // namespace

JointMotion joint_motion(const ParallelModel& m, const JointVector& all,
                         const JointVector& actuated_qd, const JointVector& actuated_qdd) {
  return motion_with(m, all, checked_rates(m, all), actuated_qd, actuated_qdd);
}

JointVector actuator_statics(const ParallelModel& m, const JointVector& all,
                             const Wrench& tool_wrench) {
  JointVector zero = JointVector::Zero(m.joint_count());
  return project(m, all, checked_rates(m, all).G, zero, zero, tool_wrench);
}

JointVector actuator_inverse_dynamics(const ParallelModel& m, const JointVector& all,
                                      const JointVector& actuated_qd,
                                      const JointVector& actuated_qdd,
                                      const Wrench& tool_wrench) {
  Rates rates = checked_rates(m, all);
  JointMotion motion = motion_with(m, all, rates, actuated_qd, actuated_qdd);
  return project(m, all, rates.G, motion.qd, motion.qdd, tool_wrench);
}

// ---------------------------------------------------------------------------------------------
// Workspace

Workspace reachable_workspace(const ParallelModel& m, const WorkspaceOptions& options) {
  if (!(options.step > 0)) throw KinematicsError(m.name(), "workspace step must be positive");
  ParallelOptions po;
  po.max_condition = options.max_condition;
  po.max_joint_step = 0.5;  // stay on the home branch from point to point
  ParallelIk ik(m, po);
  Matrix3 R = options.home_orientation ? m.home().R : rotation_rpy(options.rpy);
  const Vector3 origin = m.home().p;
  Workspace w;
  w.dimension = m.planar() ? 2 : 3;
  Matrix3 axes = Matrix3::Identity();
  if (m.planar()) {  // the plane of motion, through home
    Vector3 n = m.legs()[0].chain.joint(0).axis;
    LinkFrames f;
    forward_kinematics(m.legs()[0].chain, JointVector::Zero(m.legs()[0].chain.dof()), f);
    n = (f[0].R * n).normalized();
    axes.col(0) = n.unitOrthogonal();
    axes.col(1) = n.cross(axes.col(0));
    axes.col(2) = n;
  }
  auto start = ik.solve_centred(Pose{R, origin});
  if (!start.ok)
    throw KinematicsError(
        m.name(), "the home position is not reachable at this orientation: " + start.reason);
  struct Cell {
    int i, j, k;
    bool operator<(const Cell& o) const { return std::tie(i, j, k) < std::tie(o.i, o.j, o.k); }
  };
  std::map<Cell, bool> seen;
  std::deque<std::pair<Cell, JointVector>> queue;
  queue.push_back({{0, 0, 0}, start.q});
  seen[{0, 0, 0}] = true;
  w.points.push_back(origin);
  const int dirs = w.dimension == 2 ? 4 : 6;
  const int di[6] = {1, -1, 0, 0, 0, 0}, dj[6] = {0, 0, 1, -1, 0, 0}, dk[6] = {0, 0, 0, 0, 1, -1};
  while (!queue.empty() && w.points.size() < options.max_points) {
    auto [c, q] = queue.front();
    queue.pop_front();
    for (int d = 0; d < dirs; ++d) {
      Cell n{c.i + di[d], c.j + dj[d], c.k + dk[d]};
      if (seen.count(n)) continue;
      seen[n] = true;
      Vector3 p =
          origin + options.step * (axes.col(0) * n.i + axes.col(1) * n.j + axes.col(2) * n.k);
      auto r = ik.solve(Pose{R, p}, q);
      if (!r.ok) continue;
      w.points.push_back(p);
      queue.push_back({n, r.q});
    }
  }
  w.measure = static_cast<double>(w.points.size()) * std::pow(options.step, w.dimension);
  return w;
}

}  // namespace cellvisor::kinematics
