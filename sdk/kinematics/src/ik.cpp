#include "cellvisor/kinematics/ik.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <bit>
#include <ctime>
#include <limits>

#include "cellvisor/kinematics/kinematics.hpp"

namespace cellvisor::kinematics {

namespace {

// Error twist that the tool point Jacobian maps to: (rotation vector in base axes; p_t - p).
Vector6 pose_error(const Pose& T, const Pose& target) {
  Vector6 e;
  e.head<3>() = log_so3(target.R * T.R.transpose());
  e.tail<3>() = target.p - T.p;
  return e;
}

std::uint64_t splitmix(std::uint64_t& s) {
  std::uint64_t z = (s += 0x9e3779b97f4a7c15ULL);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

// The restart generator's state for one solve: the option's seed mixed with every bit of the
// target pose and of the seed vector, so equal problems draw equal restarts whatever was solved
// before and on whichever thread.
std::uint64_t solve_seed(std::uint64_t seed, const Pose& target, const JointVector& q) {
  std::uint64_t h = seed;
  auto mix = [&h](double x) {
    if (x == 0.0) x = 0.0;  // -0 and +0 are the same problem
    std::uint64_t bits = std::bit_cast<std::uint64_t>(x);
    h ^= bits;
    h = splitmix(h);
  };
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) mix(target.R(r, c));
    mix(target.p[r]);
  }
  for (int i = 0; i < q.size(); ++i) mix(q[i]);
  return h;
}

// The budget counts the CPU time of this thread: on a loaded machine a preempted solve should
// not give up early, and on an idle one it is the wall time.
std::chrono::nanoseconds cpu_now() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return std::chrono::seconds(ts.tv_sec) + std::chrono::nanoseconds(ts.tv_nsec);
}

// A step larger than this (rad or m) leaves the region where the linearisation means anything.
constexpr double kMaxStep = 0.6;

}  // namespace

double position_error(const Pose& a, const Pose& b) {
  return (a.p - b.p).norm();
}
double orientation_error(const Pose& a, const Pose& b) {
  return log_so3(a.R.transpose() * b.R).norm();
}

IkSolver::IkSolver(const RobotModel& model, IkOptions options) : model_(&model), options_(options) {
  closed_form_ = ClosedFormIk::detect(model);
}

IkSolver::~IkSolver() = default;
IkSolver::IkSolver(IkSolver&&) noexcept = default;
IkSolver& IkSolver::operator=(IkSolver&&) noexcept = default;

JointVector IkSolver::random_configuration(std::uint64_t& rng_state) const {
  const int n = model_->dof();
  JointVector q(n);
  for (int i = 0; i < n; ++i) {
    double u = static_cast<double>(splitmix(rng_state) >> 11) * 0x1.0p-53;
    const Joint& j = model_->joint(i);
    q[i] = j.lower + u * (j.upper - j.lower);
  }
  return q;
}

// Levenberg-Marquardt on the pose error with the damping of Sugihara (mu ~ |e|^2, so it
// vanishes at the solution and grows where the target is out of reach or the arm singular),
// and the joint limits as a box: a joint whose step would cross its limit is placed on the
// limit and the others re-solve the remaining error, instead of clamping one step after the
// other and stalling against the limit.
bool IkSolver::attempt(const Pose& target, JointVector& q, int max_iterations, int& iterations,
                       double& pos_err, double& rot_err) const {
  const RobotModel& m = *model_;
  const int n = m.dof();
  Pose T;
  Jacobian J = tool_point_jacobian(m, q, &T);
  Vector6 e = pose_error(T, target);
  double E = e.squaredNorm();
  double scale = 1.0;
  double best = E;
  int since_best = 0;
  const double ptol = options_.position_tolerance, rtol = options_.orientation_tolerance;
  for (int it = 0;; ++it) {
    pos_err = e.tail<3>().norm();
    rot_err = e.head<3>().norm();
    if (pos_err <= ptol && rot_err <= rtol) return true;
    if (it >= max_iterations) return false;
    ++iterations;
    const double mu = scale * (0.5 * E + 1e-10);
    JointVector dq = JointVector::Zero(n);
    std::array<bool, kMaxJoints> fixed{};
    for (int pass = 0; pass <= n; ++pass) {
      // Fixed joints keep their step; the free ones take the rest of the error.
      Jacobian Jf = J;
      Vector6 er = e;
      int free_count = 0;
      for (int i = 0; i < n; ++i) {
        if (fixed[static_cast<std::size_t>(i)]) {
          er -= J.col(i) * dq[i];
          Jf.col(i).setZero();
        } else {
          ++free_count;
        }
      }
      JointVector sol;
      if (free_count >= 6) {
        // J^T (J J^T + mu)^-1 e: a 6 x 6 solve whatever the number of joints.
        Matrix6 A = Jf * Jf.transpose();
        A.diagonal().array() += mu;
        sol = Jf.transpose() * A.ldlt().solve(er);
      } else {
        JointMatrix A = Jf.transpose() * Jf;
        A.diagonal().array() += mu;
        sol = A.ldlt().solve(Jf.transpose() * er);
      }
      bool violated = false;
      for (int i = 0; i < n; ++i) {
        if (fixed[static_cast<std::size_t>(i)]) continue;
        dq[i] = sol[i];
        const Joint& j = m.joint(i);
        if (q[i] + dq[i] > j.upper) {
          dq[i] = j.upper - q[i];
          fixed[static_cast<std::size_t>(i)] = violated = true;
        } else if (q[i] + dq[i] < j.lower) {
          dq[i] = j.lower - q[i];
          fixed[static_cast<std::size_t>(i)] = violated = true;
        }
      }
      if (!violated) break;
    }
    double largest = dq.cwiseAbs().maxCoeff();
    if (largest > kMaxStep) dq *= kMaxStep / largest;
    JointVector qn = q + dq;
    for (int i = 0; i < n; ++i) qn[i] = std::clamp(qn[i], m.joint(i).lower, m.joint(i).upper);
    Pose Tn = forward_kinematics(m, qn);
    Vector6 en = pose_error(Tn, target);
    double En = en.squaredNorm();
    if (En < E) {
      q = qn;
      e = en;
      E = En;
      J = tool_point_jacobian(m, q, &T);
      scale = std::max(scale * 0.3, 1e-3);
    } else {
      scale *= 8.0;
      if (scale > 1e8) return false;
    }
    if (E < 0.98 * best) {
      best = E;
      since_best = 0;
    } else if (++since_best > 12) {
      pos_err = e.tail<3>().norm();
      rot_err = e.head<3>().norm();
      return pos_err <= ptol && rot_err <= rtol;
    }
  }
}

IkResult IkSolver::refine(const Pose& target, const JointVector& seed, int max_iterations) const {
  IkResult r;
  r.q = seed;
  for (int i = 0; i < model_->dof(); ++i)
    r.q[i] = std::clamp(r.q[i], model_->joint(i).lower, model_->joint(i).upper);
  r.attempts = 1;
  r.converged =
      attempt(target, r.q, max_iterations, r.iterations, r.position_error, r.orientation_error);
  return r;
}

IkResult IkSolver::solve(const Pose& target, const JointVector& seed) const {
  const auto start = cpu_now();
  const RobotModel& m = *model_;
  const bool nearest = options_.pick == IkOptions::Pick::nearest_to_seed;
  IkResult best;
  best.q = seed;
  double best_score = std::numeric_limits<double>::infinity();
  auto consider = [&](const JointVector& q, double pe, double re, bool ok) {
    double score = ok ? (q - seed).norm() : 1e9 + pe + re;
    if (score < best_score) {
      best_score = score;
      best.q = q;
      best.converged = ok;
      best.position_error = pe;
      best.orientation_error = re;
    }
  };

  if (options_.use_closed_form && closed_form_) {
    // The closed form's solution nearest the seed, polished; all of them if that one cannot be.
    JointVector near;
    if (closed_form_->solve_near(target, seed, near, 1e-9)) {
      int it = 0;
      double pe = 0, re = 0;
      bool ok = attempt(target, near, 3, it, pe, re);
      best.iterations += it;
      if (ok) {
        consider(near, pe, re, true);
        best.closed_form = true;
        return best;
      }
    }
    ClosedFormSolutions sols;
    closed_form_->solve(target, sols, 1e-9);
    for (int k = 0; k < sols.count; ++k) {
      JointVector& s = sols.q[static_cast<std::size_t>(k)];
      // Polish to the last digits; the closed form is exact up to rounding.
      int it = 0;
      double pe = 0, re = 0;
      bool ok = attempt(target, s, 3, it, pe, re);
      best.iterations += it;
      if (ok) consider(s, pe, re, true);
    }
    if (best.converged) {
      best.closed_form = true;
      return best;
    }
  }

  std::uint64_t rng = solve_seed(options_.random_seed, target, seed);
  int solutions = 0;
  for (int a = 0; a < options_.max_attempts; ++a) {
    if (a > 0 && cpu_now() - start > options_.time_budget) break;
    JointVector q = a == 0 ? seed : random_configuration(rng);
    if (a == 0)
      for (int i = 0; i < m.dof(); ++i) q[i] = std::clamp(q[i], m.joint(i).lower, m.joint(i).upper);
    double pe = 0, re = 0;
    bool ok = attempt(target, q, options_.max_iterations, best.iterations, pe, re);
    best.attempts = a + 1;
    consider(q, pe, re, ok);
    if (ok) {
      ++solutions;
      if (!nearest || solutions >= options_.max_solutions) break;
    }
  }
  return best;
}

}  // namespace cellvisor::kinematics
