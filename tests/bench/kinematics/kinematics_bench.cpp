// FK, Jacobian and RNEA per call next to Orocos KDL in the same run (KDL built as kdl_parser
// builds it from a URDF: one segment per joint), and IK success and time per solve over random
// reachable targets from random seeds within limits. Figures are printed, never asserted.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <ctime>
#include <random>

#include <kdl/chainfksolverpos_recursive.hpp>
#include <kdl/chainidsolver_recursive_newton_euler.hpp>
#include <kdl/chainiksolverpos_nr_jl.hpp>
#include <kdl/chainiksolvervel_pinv.hpp>
#include <kdl/chainjnttojacsolver.hpp>

#include "cellvisor/kinematics/dynamics.hpp"
#include "cellvisor/kinematics/ik.hpp"
#include "cellvisor/kinematics/kinematics.hpp"
#include "kdl_chain.hpp"
#include "test_support.hpp"

using namespace cellvisor::kinematics;
using namespace cellvisor::kinematics::test;

namespace {

const RobotModel& model(const std::string& name) {
  static std::map<std::string, RobotModel> cache;
  auto it = cache.find(name);
  if (it == cache.end()) it = cache.emplace(name, assembly_model(name)).first;
  return it->second;
}

const std::vector<JointVector>& configurations(const RobotModel& m) {
  static std::map<std::string, std::vector<JointVector>> cache;
  auto& v = cache[m.name()];
  if (v.empty()) {
    std::mt19937_64 rng(17);
    for (int k = 0; k < 1024; ++k) v.push_back(random_q(m, rng));
  }
  return v;
}

KDL::JntArray kdl_q(const JointVector& q) {
  KDL::JntArray a(static_cast<unsigned>(q.size()));
  for (int i = 0; i < q.size(); ++i) a(static_cast<unsigned>(i)) = q[i];
  return a;
}

std::vector<KDL::JntArray> kdl_configurations(const RobotModel& m) {
  std::vector<KDL::JntArray> out;
  for (const auto& q : configurations(m)) out.push_back(kdl_q(q));
  return out;
}

void Fk(benchmark::State& st, std::string name) {
  const RobotModel& m = model(name);
  const auto& qs = configurations(m);
  std::size_t k = 0;
  for (auto _ : st) benchmark::DoNotOptimize(forward_kinematics(m, qs[k++ & 1023]));
}

void FkKdl(benchmark::State& st, std::string name) {
  const RobotModel& m = model(name);
  KDL::Chain chain = kdl_chain(m);
  KDL::ChainFkSolverPos_recursive fk(chain);
  auto qs = kdl_configurations(m);
  KDL::Frame f;
  std::size_t k = 0;
  for (auto _ : st) {
    fk.JntToCart(qs[k++ & 1023], f);
    benchmark::DoNotOptimize(f);
  }
}

void Jac(benchmark::State& st, std::string name) {
  const RobotModel& m = model(name);
  const auto& qs = configurations(m);
  std::size_t k = 0;
  for (auto _ : st) benchmark::DoNotOptimize(tool_point_jacobian(m, qs[k++ & 1023]));
}

void JacKdl(benchmark::State& st, std::string name) {
  const RobotModel& m = model(name);
  KDL::Chain chain = kdl_chain(m);
  KDL::ChainJntToJacSolver jac(chain);
  auto qs = kdl_configurations(m);
  KDL::Jacobian J(chain.getNrOfJoints());
  std::size_t k = 0;
  for (auto _ : st) {
    jac.JntToJac(qs[k++ & 1023], J);
    benchmark::DoNotOptimize(J.data);
  }
}

void Rnea(benchmark::State& st, std::string name) {
  const RobotModel& m = model(name);
  const auto& qs = configurations(m);
  JointVector qd = JointVector::Constant(m.dof(), 0.3), qdd = JointVector::Constant(m.dof(), -0.2);
  std::size_t k = 0;
  for (auto _ : st) benchmark::DoNotOptimize(inverse_dynamics(m, qs[k++ & 1023], qd, qdd));
}

void RneaKdl(benchmark::State& st, std::string name) {
  const RobotModel& m = model(name);
  KDL::Chain chain = kdl_chain(m);
  KDL::ChainIdSolver_RNE id(chain, to_kdl(m.gravity()));
  auto qs = kdl_configurations(m);
  KDL::JntArray qd(chain.getNrOfJoints()), qdd(chain.getNrOfJoints()), tau(chain.getNrOfJoints());
  for (unsigned i = 0; i < chain.getNrOfJoints(); ++i) qd(i) = 0.3, qdd(i) = -0.2;
  KDL::Wrenches f(chain.getNrOfSegments(), KDL::Wrench::Zero());
  std::size_t k = 0;
  for (auto _ : st) {
    id.CartToJnt(qs[k++ & 1023], qd, qdd, f, tau);
    benchmark::DoNotOptimize(tau.data);
  }
}

double cpu_us() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) * 1e6 + static_cast<double>(ts.tv_nsec) / 1e3;
}

void report(benchmark::State& st, int ok, std::vector<double>& us) {
  std::sort(us.begin(), us.end());
  double mean = 0;
  for (double u : us) mean += u;
  mean /= static_cast<double>(us.size());
  st.counters["success_pct"] = 100.0 * ok / static_cast<double>(us.size());
  st.counters["mean_us"] = mean;
  st.counters["median_us"] = us[us.size() / 2];
  st.counters["p99_us"] = us[us.size() * 99 / 100];
  st.counters["targets"] = static_cast<double>(us.size());
}

// One iteration = the whole set of targets; success counts converged, FK-verified, in-limit.
void Ik(benchmark::State& st, std::string name, bool closed_form) {
  const RobotModel& m = model(name);
  const int targets = static_cast<int>(st.range(0));
  for (auto _ : st) {
    IkOptions o;
    o.use_closed_form = closed_form;
    IkSolver solver(m, o);
    std::mt19937_64 rng(1234);
    int ok = 0;
    std::vector<double> us;
    for (int k = 0; k < targets; ++k) {
      Pose target = forward_kinematics(m, random_q(m, rng));
      JointVector seed = random_q(m, rng);
      double t0 = cpu_us();
      IkResult r = solver.solve(target, seed);
      us.push_back(cpu_us() - t0);
      Pose got = forward_kinematics(m, r.q);
      ok += r.converged && position_error(got, target) <= 1e-6 && orientation_error(got, target) <= 1e-6 &&
            m.first_violation(r.q, 0.0) < 0;
    }
    report(st, ok, us);
  }
}

// KDL's joint-limited Newton-Raphson with its defaults (100 iterations, eps 1e-6), limits given.
void IkKdl(benchmark::State& st, std::string name) {
  const RobotModel& m = model(name);
  const int targets = static_cast<int>(st.range(0));
  KDL::Chain chain = kdl_chain(m);
  KDL::JntArray lo = kdl_q(m.lower_limits()), hi = kdl_q(m.upper_limits());
  KDL::ChainFkSolverPos_recursive fk(chain);
  KDL::ChainIkSolverVel_pinv vel(chain);
  KDL::ChainIkSolverPos_NR_JL ik(chain, lo, hi, fk, vel, 100, 1e-6);
  for (auto _ : st) {
    std::mt19937_64 rng(1234);
    int ok = 0;
    std::vector<double> us;
    for (int k = 0; k < targets; ++k) {
      Pose target = forward_kinematics(m, random_q(m, rng));
      JointVector seed = random_q(m, rng);
      KDL::JntArray out(chain.getNrOfJoints());
      double t0 = cpu_us();
      int rc = ik.CartToJnt(kdl_q(seed), to_kdl(target), out);
      us.push_back(cpu_us() - t0);
      JointVector q(m.dof());
      for (int i = 0; i < m.dof(); ++i) q[i] = out(static_cast<unsigned>(i));
      Pose got = forward_kinematics(m, q);
      ok += rc >= 0 && position_error(got, target) <= 1e-6 && orientation_error(got, target) <= 1e-6 &&
            m.first_violation(q, 1e-12) < 0;
    }
    report(st, ok, us);
  }
}

}  // namespace

BENCHMARK_CAPTURE(Fk, serial7, std::string("serial7"));
BENCHMARK_CAPTURE(FkKdl, serial7, std::string("serial7"));
BENCHMARK_CAPTURE(Jac, serial7, std::string("serial7"));
BENCHMARK_CAPTURE(JacKdl, serial7, std::string("serial7"));
BENCHMARK_CAPTURE(Rnea, serial7, std::string("serial7"));
BENCHMARK_CAPTURE(RneaKdl, serial7, std::string("serial7"));
BENCHMARK_CAPTURE(Fk, arm6, std::string("arm6"));
BENCHMARK_CAPTURE(FkKdl, arm6, std::string("arm6"));
BENCHMARK_CAPTURE(Rnea, arm6, std::string("arm6"));
BENCHMARK_CAPTURE(RneaKdl, arm6, std::string("arm6"));
BENCHMARK_CAPTURE(Ik, serial7, std::string("serial7"), false)->Arg(10000)->Iterations(1)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(IkKdl, serial7, std::string("serial7"))->Arg(1000)->Iterations(1)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(Ik, arm6_closed_form, std::string("arm6"), true)->Arg(10000)->Iterations(1)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(Ik, arm6_numerical, std::string("arm6"), false)->Arg(10000)->Iterations(1)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(IkKdl, arm6, std::string("arm6"))->Arg(1000)->Iterations(1)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(Ik, scara4, std::string("scara4"), false)->Arg(10000)->Iterations(1)->Unit(benchmark::kMillisecond);

BENCHMARK_MAIN();
