// FK, Jacobian, RNEA and the mass matrix per call next to Orocos KDL in the same run, on the
// same configurations (KDL built as kdl_parser builds it from a URDF: one segment per joint),
// then IK success and time per solve over random reachable targets from random seeds within
// limits. Times are wall time per call over passes through many distinct samples (no sample
// is repeated within a pass, so nothing is served from a warm cache of configurations), taken
// in chunks of 1,000 samples with ours and KDL's chunks interleaved; the median chunk is
// printed. Figures are printed, never asserted.
//   bench_kinematics [--samples N] [--rounds R] [--ik-targets N]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <kdl/chaindynparam.hpp>
#include <kdl/chainfksolverpos_recursive.hpp>
#include <kdl/chainidsolver_recursive_newton_euler.hpp>
#include <kdl/chainiksolverpos_nr_jl.hpp>
#include <kdl/chainiksolvervel_pinv.hpp>
#include <kdl/chainjnttojacsolver.hpp>
#include <random>
#include <string>
#include <vector>

#include "cellvisor/kinematics/dynamics.hpp"
#include "cellvisor/kinematics/ik.hpp"
#include "cellvisor/kinematics/kinematics.hpp"
#include "kdl_chain.hpp"
#include "test_support.hpp"

using namespace cellvisor::kinematics;
using namespace cellvisor::kinematics::test;
using Clock = std::chrono::steady_clock;

namespace {

KDL::JntArray kdl_q(const JointVector& q) {
  KDL::JntArray a(static_cast<unsigned>(q.size()));
  for (int i = 0; i < q.size(); ++i) a(static_cast<unsigned>(i)) = q[i];
  return a;
}

double load_average() {
  double l[1] = {0};
  return getloadavg(l, 1) == 1 ? l[0] : -1;
}

struct Samples {
  std::vector<JointVector> q, qd, qdd;
  std::vector<KDL::JntArray> kq, kqd, kqdd;
};

Samples make_samples(const RobotModel& m, std::size_t count) {
  std::mt19937_64 rng(17);
  Samples s;
  for (std::size_t k = 0; k < count; ++k) {
    s.q.push_back(random_q(m, rng));
    s.qd.push_back(random_vec(m.dof(), rng, 1.5));
    s.qdd.push_back(random_vec(m.dof(), rng, 3.0));
    s.kq.push_back(kdl_q(s.q.back()));
    s.kqd.push_back(kdl_q(s.qd.back()));
    s.kqdd.push_back(kdl_q(s.qdd.back()));
  }
  return s;
}

volatile double g_sink = 0;

// ns per call over samples [begin, end), each used once.
template <class F>
double pass(std::size_t begin, std::size_t end, F&& call) {
  double acc = 0;
  auto t0 = Clock::now();
  for (std::size_t k = begin; k < end; ++k) acc += call(k);
  auto t1 = Clock::now();
  g_sink = g_sink + acc;
  return std::chrono::duration<double, std::nano>(t1 - t0).count() /
         static_cast<double>(end - begin);
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

// Ours and KDL's alternately, chunk by chunk of 1,000 distinct samples (about a millisecond, so
// that on a shared machine most chunks run without being preempted; the median of all chunks
// of all passes is printed), and one row.
template <class A, class B>
void row(const char* model, int dof, const char* what, std::size_t count, int rounds, A&& ours,
         B&& kdl, double max_diff) {
  constexpr std::size_t kChunk = 1000;
  std::vector<double> a, b;
  pass(0, count, ours);  // warm-up of code and data
  pass(0, count, kdl);
  for (int r = 0; r < rounds; ++r)
    for (std::size_t k = 0; k < count; k += kChunk) {
      const std::size_t e = std::min(count, k + kChunk);
      a.push_back(pass(k, e, ours));
      b.push_back(pass(k, e, kdl));
    }
  double ma = median(a), mb = median(b);
  std::printf("%-8s %3d  %-12s %10.1f %10.1f %8.2fx %12.2g\n", model, dof, what, ma, mb, mb / ma,
              max_diff);
}

double frame_diff(const KDL::Frame& f, const Pose& p) {
  double d = 0;
  for (int r = 0; r < 3; ++r) {
    d = std::max(d, std::abs(f.p(r) - p.p(r)));
    for (int c = 0; c < 3; ++c) d = std::max(d, std::abs(f.M(r, c) - p.R(r, c)));
  }
  return d;
}

void compare(const std::string& name, std::size_t count, int rounds) {
  RobotModel m = assembly_model(name);
  const unsigned n = static_cast<unsigned>(m.dof());
  Samples s = make_samples(m, count);
  KDL::Chain chain = kdl_chain(m);
  KDL::ChainFkSolverPos_recursive fk(chain);
  KDL::ChainJntToJacSolver jac(chain);
  KDL::ChainIdSolver_RNE id(chain, to_kdl(m.gravity()));
  KDL::ChainDynParam dyn(chain, to_kdl(m.gravity()));
  KDL::Frame f;
  KDL::Jacobian J(n);
  KDL::JntArray tau(n);
  KDL::JntSpaceInertiaMatrix M(n);
  KDL::Wrenches fext(chain.getNrOfSegments(), KDL::Wrench::Zero());

  // Agreement on the same samples (a subset), printed beside the times.
  double dfk = 0, djac = 0, drnea = 0, dmass = 0;
  for (std::size_t k = 0; k < std::min<std::size_t>(count, 2000); ++k) {
    fk.JntToCart(s.kq[k], f);
    dfk = std::max(dfk, frame_diff(f, forward_kinematics(m, s.q[k])));
    jac.JntToJac(s.kq[k], J);
    Jacobian ours = tool_point_jacobian(m, s.q[k]);
    for (unsigned c = 0; c < n; ++c)
      for (unsigned r = 0; r < 3; ++r) {
        djac =
            std::max(djac, std::abs(ours(static_cast<int>(r) + 3, static_cast<int>(c)) - J(r, c)));
        djac =
            std::max(djac, std::abs(ours(static_cast<int>(r), static_cast<int>(c)) - J(r + 3, c)));
      }
    id.CartToJnt(s.kq[k], s.kqd[k], s.kqdd[k], fext, tau);
    JointVector t = inverse_dynamics(m, s.q[k], s.qd[k], s.qdd[k]);
    for (unsigned i = 0; i < n; ++i)
      drnea = std::max(drnea, std::abs(t[static_cast<int>(i)] - tau(i)));
    dyn.JntToMass(s.kq[k], M);
    JointMatrix mm = mass_matrix(m, s.q[k]);
    for (unsigned i = 0; i < n; ++i)
      for (unsigned j = 0; j < n; ++j)
        dmass = std::max(dmass, std::abs(mm(static_cast<int>(i), static_cast<int>(j)) - M(i, j)));
  }

  const char* mn = name.c_str();
  const int dof = m.dof();
  row(
      mn, dof, "fk", count, rounds,
      [&](std::size_t k) { return forward_kinematics(m, s.q[k]).p.x(); },
      [&](std::size_t k) {
        fk.JntToCart(s.kq[k], f);
        return f.p.x();
      },
      dfk);
  row(
      mn, dof, "jacobian", count, rounds,
      [&](std::size_t k) { return tool_point_jacobian(m, s.q[k])(0, 0); },
      [&](std::size_t k) {
        jac.JntToJac(s.kq[k], J);
        return J(0, 0);
      },
      djac);
  row(
      mn, dof, "rnea", count, rounds,
      [&](std::size_t k) { return inverse_dynamics(m, s.q[k], s.qd[k], s.qdd[k])[0]; },
      [&](std::size_t k) {
        id.CartToJnt(s.kq[k], s.kqd[k], s.kqdd[k], fext, tau);
        return tau(0);
      },
      drnea);
  row(
      mn, dof, "mass_matrix", count, rounds,
      [&](std::size_t k) { return mass_matrix(m, s.q[k])(0, 0); },
      [&](std::size_t k) {
        dyn.JntToMass(s.kq[k], M);
        return M(0, 0);
      },
      dmass);
}

struct IkFigures {
  double success = 0, mean_us = 0, median_us = 0, p99_us = 0;
};

IkFigures figures(int ok, std::vector<double>& us) {
  std::sort(us.begin(), us.end());
  IkFigures f;
  for (double u : us) f.mean_us += u;
  f.mean_us /= static_cast<double>(us.size());
  f.success = 100.0 * ok / static_cast<double>(us.size());
  f.median_us = us[us.size() / 2];
  f.p99_us = us[us.size() * 99 / 100];
  return f;
}

void print_ik(const char* model, const char* solver, int targets, const IkFigures& f) {
  std::printf("%-8s %-24s %7d %9.2f %10.1f %10.1f %10.1f\n", model, solver, targets, f.success,
              f.mean_us, f.median_us, f.p99_us);
}

double us_since(Clock::time_point t0) {
  return std::chrono::duration<double, std::micro>(Clock::now() - t0).count();
}

// Success counts converged, FK-verified, in-limit answers (tolerance 1e-6 m and 1e-6 rad).
void ik(const std::string& name, int targets, bool closed_form, const char* label) {
  RobotModel m = assembly_model(name);
  IkOptions o;
  o.use_closed_form = closed_form;
  const IkSolver solver(m, o);
  std::mt19937_64 rng(1234);
  int ok = 0;
  std::vector<double> us;
  for (int k = 0; k < targets; ++k) {
    Pose target = forward_kinematics(m, random_q(m, rng));
    JointVector seed = random_q(m, rng);
    auto t0 = Clock::now();
    IkResult r = solver.solve(target, seed);
    us.push_back(us_since(t0));
    Pose got = forward_kinematics(m, r.q);
    ok += r.converged && position_error(got, target) <= 1e-6 &&
          orientation_error(got, target) <= 1e-6 && m.first_violation(r.q, 0.0) < 0;
  }
  print_ik(name.c_str(), label, targets, figures(ok, us));
}

// KDL's joint-limited Newton-Raphson with its defaults (100 iterations, eps 1e-6), limits given.
void ik_kdl(const std::string& name, int targets) {
  RobotModel m = assembly_model(name);
  KDL::Chain chain = kdl_chain(m);
  KDL::JntArray lo = kdl_q(m.lower_limits()), hi = kdl_q(m.upper_limits());
  KDL::ChainFkSolverPos_recursive fk(chain);
  KDL::ChainIkSolverVel_pinv vel(chain);
  KDL::ChainIkSolverPos_NR_JL solver(chain, lo, hi, fk, vel, 100, 1e-6);
  std::mt19937_64 rng(1234);
  int ok = 0;
  std::vector<double> us;
  for (int k = 0; k < targets; ++k) {
    Pose target = forward_kinematics(m, random_q(m, rng));
    JointVector seed = random_q(m, rng);
    KDL::JntArray out(chain.getNrOfJoints());
    KDL::JntArray ks = kdl_q(seed);
    KDL::Frame kt = to_kdl(target);
    auto t0 = Clock::now();
    int rc = solver.CartToJnt(ks, kt, out);
    us.push_back(us_since(t0));
    JointVector q(m.dof());
    for (int i = 0; i < m.dof(); ++i) q[i] = out(static_cast<unsigned>(i));
    Pose got = forward_kinematics(m, q);
    ok += rc >= 0 && position_error(got, target) <= 1e-6 &&
          orientation_error(got, target) <= 1e-6 && m.first_violation(q, 1e-12) < 0;
  }
  print_ik(name.c_str(), "KDL NR_JL", targets, figures(ok, us));
}

}  // namespace

int main(int argc, char** argv) {
  std::size_t samples = 100000;
  int rounds = 7, targets = 10000;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--samples"))
      samples = std::strtoul(argv[i + 1], nullptr, 10);
    else if (!std::strcmp(argv[i], "--rounds"))
      rounds = std::atoi(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--ik-targets"))
      targets = std::atoi(argv[i + 1]);
    else {
      std::fprintf(stderr, "usage: bench_kinematics [--samples N] [--rounds R] [--ik-targets N]\n");
      return 2;
    }
  }
  if (samples < 1 || rounds < 1 || targets < 100) {
    std::fprintf(stderr,
                 "bench_kinematics: need --samples >= 1, --rounds >= 1, --ik-targets >= 100\n");
    return 2;
  }
  std::printf(
      "# cellvisor kinematics vs Orocos KDL (same process, same configurations): wall time per "
      "call over %zu\n"
      "# distinct samples x %d passes, the median of 1,000-sample chunks, ours and KDL's chunks "
      "interleaved;\n# load average %.2f at the start\n",
      samples, rounds, load_average());
  std::printf("%-8s %3s  %-12s %10s %10s %9s %12s\n", "model", "dof", "what", "ours_ns", "kdl_ns",
              "kdl/ours", "max_diff");
  for (const char* name : {"serial7", "arm6", "scara4"}) compare(name, samples, rounds);

  std::printf(
      "\n# IK: random reachable targets from random seeds within limits, wall time per solve\n");
  std::printf("%-8s %-24s %7s %9s %10s %10s %10s\n", "model", "solver", "targets", "success%",
              "mean_us", "median_us", "p99_us");
  ik("serial7", targets, false, "cellvisor numerical");
  ik_kdl("serial7", targets / 10);
  ik("arm6", targets, true, "cellvisor closed form");
  ik("arm6", targets, false, "cellvisor numerical");
  ik_kdl("arm6", targets / 10);
  ik("scara4", targets, false, "cellvisor numerical");
  std::printf("# load average %.2f at the end\n", load_average());
  return 0;
}
