// Closed-chain robots: IK (every joint of every leg for a tool pose) and FK (tool pose and
// passive joints from the actuators, Newton on the loop closure seeded by the previous sample)
// per call, along a path of distinct poses near home, each call seeded by the previous sample
// as a controller does. Wall time per call, in chunks of 1,000 samples; the median chunk is
// printed, with the spread. Figures are printed, never asserted.
//   bench_parallel [--samples N] [--rounds R]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "cellvisor/kinematics/parallel.hpp"

using namespace cellvisor::kinematics;
using Clock = std::chrono::steady_clock;

namespace {

double load_average() {
  double l[1] = {0};
  return getloadavg(l, 1) == 1 ? l[0] : -1;
}

// A smooth path near home: 2 mm and 0.01 rad random steps, kept inside a box.
std::vector<Pose> make_path(const ParallelModel& m, std::size_t count) {
  std::mt19937_64 rng(7);
  std::normal_distribution<double> n(0, 1);
  Vector3 box = m.planar() ? Vector3(0.1, 0.1, 0) : Vector3(0.03, 0.03, 0.06);
  Vector3 abox = m.planar() ? Vector3(0, 0, 0.4) : Vector3(0.06, 0.06, 0.15);
  Vector3 d = Vector3::Zero(), a = Vector3::Zero();
  std::vector<Pose> path;
  for (std::size_t k = 0; k < count; ++k) {
    for (int i = 0; i < 3; ++i) {
      if (box[i] > 0) d[i] = std::clamp(d[i] + 0.002 * n(rng), -box[i], box[i]);
      if (abox[i] > 0) a[i] = std::clamp(a[i] + 0.01 * n(rng), -abox[i], abox[i]);
    }
    path.push_back(Pose{m.home().R * rotation_rpy(a), m.home().p + d});
  }
  return path;
}

struct Figure {
  double median, low, high;
};

// Calls f(k) for every sample, timing chunks of 1,000; median and range of the per-call times.
template <class F>
Figure time_chunks(std::size_t samples, int rounds, F&& f) {
  std::vector<double> per_call;
  for (int r = 0; r < rounds; ++r)
    for (std::size_t begin = 1; begin < samples; begin += 1000) {
      std::size_t end = std::min(samples, begin + 1000);
      auto t0 = Clock::now();
      for (std::size_t k = begin; k < end; ++k) f(k);
      double ns = std::chrono::duration<double, std::nano>(Clock::now() - t0).count();
      per_call.push_back(ns / static_cast<double>(end - begin));
    }
  std::sort(per_call.begin(), per_call.end());
  return {per_call[per_call.size() / 2], per_call.front(), per_call.back()};
}

}  // namespace

int main(int argc, char** argv) {
  std::size_t samples = 20000;
  int rounds = 5;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--samples"))
      samples = static_cast<std::size_t>(std::atol(argv[i + 1]));
    if (!std::strcmp(argv[i], "--rounds")) rounds = std::atoi(argv[i + 1]);
  }
  std::printf("closed-chain kinematics, %zu path samples, %d rounds, load average %.2f\n", samples,
              rounds, load_average());
  std::printf("%-12s %-34s %12s %22s\n", "robot", "what", "median/call", "range of chunks");
  for (const char* name : {"planar3rrr", "rrrs6"}) {
    ParallelModel m = ParallelModel::load_file(std::string(CELLVISOR_SOURCE_DIR) +
                                               "/cells/assemblies/" + name + ".json");
    ParallelIk ik(m);
    std::vector<Pose> path = make_path(m, samples);
    std::vector<JointVector> q(samples);
    std::vector<JointVector> act(samples);
    auto home = ik.solve_centred(m.home());
    JointVector seed = home.q;
    std::size_t failed = 0;
    for (std::size_t k = 0; k < samples; ++k) {
      auto r = ik.solve(path[k], seed);
      if (!r.ok) ++failed;
      q[k] = r.ok ? r.q : seed;
      act[k] = m.actuated(q[k]);
      seed = q[k];
    }
    volatile double sink = 0;
    auto row = [&](const char* what, Figure f) {
      std::printf("%-12s %-34s %9.2f us %9.2f .. %7.2f us\n", name, what, f.median / 1000,
                  f.low / 1000, f.high / 1000);
    };
    row("IK, seeded by the last sample", time_chunks(samples, rounds, [&](std::size_t k) {
          sink = sink + ik.solve(path[k], q[k - 1]).q[0];
        }));
    ParallelOptions bounded;
    bounded.max_condition = 1e3;
    ParallelIk ikb(m, bounded);
    row("IK + singularity check", time_chunks(samples, rounds, [&](std::size_t k) {
          sink = sink + ikb.solve(path[k], q[k - 1]).q[0];
        }));
    row("FK, seeded by the last sample", time_chunks(samples, rounds, [&](std::size_t k) {
          sink = sink + forward_kinematics(m, act[k], q[k - 1]).q[0];
        }));
    row("singularity measure", time_chunks(samples, rounds, [&](std::size_t k) {
          sink = sink + singularity_measure(m, q[k]);
        }));
    if (failed)
      std::printf("%-12s (%zu of %zu path samples unreachable, timed from the last good one)\n",
                  name, failed, samples);
    // Dynamics along the same path: efforts against gravity and a milling wrench, and inverse
    // dynamics with the actuators' rates (differences along the path at 1 kHz).
    Wrench cut{Vector3::Zero(), Vector3(20, 0, -50)};
    row("statics (gravity + tool wrench)", time_chunks(samples, rounds, [&](std::size_t k) {
          sink = sink + actuator_statics(m, q[k], cut)[0];
        }));
    row("inverse dynamics", time_chunks(samples / 4, rounds, [&](std::size_t k) {
          JointVector v = (act[k] - act[k - 1]) * 1e3;
          sink = sink + actuator_inverse_dynamics(m, q[k], v, JointVector::Zero(m.dof()), cut)[0];
        }));
  }

  // The paper's point about reconfiguration: the same links driven at other joints have another
  // usable workspace (within a singularity bound), with the platform turned by 0.35 rad (where
  // neither is singular at home) on a 5 mm grid.
  std::printf("\n%-18s %-10s %16s %26s\n", "3-RRR actuated at", "assembly", "reachable area",
              "area within condition 10");
  for (const char* file : {"planar3rrr", "planar3rrr-elbow"}) {
    ParallelModel m = ParallelModel::load_file(std::string(CELLVISOR_SOURCE_DIR) + "/cells/assemblies/" +
                                               file + ".json");
    WorkspaceOptions o;
    o.step = 0.005;
    o.home_orientation = false;
    o.rpy = Vector3(0, 0, 0.35);
    double free_area = reachable_workspace(m, o).measure;
    o.max_condition = 10;
    double bounded = reachable_workspace(m, o).measure;
    std::printf("%-18s %-10s %13.4f m2 %23.4f m2\n",
                std::string(file).find("elbow") != std::string::npos ? "the elbows" : "the base",
                file, free_area, bounded);
  }
  return 0;
}
