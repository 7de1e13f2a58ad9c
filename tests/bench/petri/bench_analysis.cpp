// States explored per second and peak memory of the analysis on a cell with 10 identical
// workpieces sharing two robots and a stage: the full graph, the stubborn-set reduction, the
// symmetry reduction, and both.
// Each variant runs in its own process so that its peak resident size is its own.
#include <sys/wait.h>
#include <unistd.h>

#include <cellvisor/petri/analysis.hpp>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <fstream>
#include <string>
#include <utility>

using namespace cellvisor::petri;

namespace {

// Per workpiece: raw -> (robot A picks) held by A -> (A places on the stage) on stage ->
// (machining, a task) machined -> (robot B unloads, freeing the stage) held by B -> done.
Net workcell(int pieces) {
  Net net;
  auto place = [&](const std::string& name, Tokens initial, bool resource) {
    Place p;
    p.name = name;
    p.initial = initial;
    p.resource = resource;
    return net.add_place(std::move(p));
  };
  const PlaceId robot_a = place("robotA.idle", 1, true);
  const PlaceId robot_b = place("robotB.idle", 1, true);
  const PlaceId stage = place("stage.free", 1, true);
  for (int i = 0; i < pieces; ++i) {
    const std::string w = "w" + std::to_string(i);
    const PlaceId raw = place(w + ".raw", 1, false);
    const PlaceId held_a = place(w + ".heldA", 0, false);
    const PlaceId on_stage = place(w + ".on_stage", 0, false);
    const PlaceId machined = place(w + ".machined", 0, false);
    const PlaceId held_b = place(w + ".heldB", 0, false);
    const PlaceId done = place(w + ".done", 0, false);
    auto trans = [&](const std::string& name, std::vector<Arc> in, std::vector<Arc> out,
                     bool task) {
      Transition t;
      t.name = w + "." + name;
      t.in = std::move(in);
      t.out = std::move(out);
      t.task = task;
      net.add_transition(std::move(t));
    };
    trans("A_pick", {{raw, 1}, {robot_a, 1}}, {{held_a, 1}}, true);
    trans("A_place", {{held_a, 1}, {stage, 1}}, {{on_stage, 1}, {robot_a, 1}}, true);
    trans("machine", {{on_stage, 1}}, {{machined, 1}}, true);
    trans("B_pick", {{machined, 1}, {robot_b, 1}}, {{held_b, 1}, {stage, 1}}, true);
    trans("B_place", {{held_b, 1}}, {{done, 1}, {robot_b, 1}}, true);
  }
  return net;
}

long peak_rss_kib() {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("VmHWM:", 0) == 0) return std::strtol(line.c_str() + 6, nullptr, 10);
  }
  return -1;
}

void run(int pieces, bool reduction, bool symmetry) {
  const Net net = workcell(pieces);
  AnalysisOptions opt;
  opt.reduction = reduction;
  opt.symmetry = symmetry;
  opt.coverability = false;
  opt.max_states = 20'000'000;
  opt.max_seconds = 120;
  opt.max_memory_bytes = std::size_t{3} << 30;
  PartialMarking all_done;
  for (int i = 0; i < pieces; ++i) {
    all_done.tokens.emplace_back(*net.find_place("w" + std::to_string(i) + ".done"), 1);
  }
  opt.final_markings.push_back(all_done);
  const std::clock_t c0 = std::clock();
  const AnalysisReport r = analyze(net, opt);
  const double cpu = static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC;
  const double sps = r.state_space.seconds > 0 ? r.state_space.states / r.state_space.seconds : 0;
  std::printf(
      "%-18s pieces=%d places=%zu transitions=%zu states=%zu edges=%zu complete=%s "
      "graph_s=%.3f states_per_s=%.0f states_per_cpu_s=%.0f graph_MiB=%.1f peak_rss_MiB=%.1f "
      "total_s=%.3f cpu_s=%.3f "
      "deadlock_free=%s resources_safe=%s\n",
      reduction ? (symmetry ? "stubborn+symmetry" : "stubborn") : (symmetry ? "symmetry" : "full"),
      pieces, net.place_count(), net.transition_count(),
      r.state_space.states, r.state_space.edges, r.state_space.complete ? "yes" : "no",
      r.state_space.seconds, sps, cpu > 0 ? r.state_space.states / cpu : 0.0, r.state_space.memory_bytes / 1048576.0,
      peak_rss_kib() / 1024.0, r.seconds, cpu, std::string(to_string(r.deadlock_free.verdict)).c_str(),
      std::string(to_string(r.resources_safe.verdict)).c_str());
  std::fflush(stdout);
}

}  // namespace

int main(int argc, char** argv) {
  const int pieces = argc > 1 ? std::atoi(argv[1]) : 10;
  const std::pair<bool, bool> variants[] = {{false, false}, {true, false}, {false, true}, {true, true}};
  for (const auto& [reduction, symmetry] : variants) {
    const pid_t pid = fork();
    if (pid == 0) {
      run(pieces, reduction, symmetry);
      _exit(0);
    }
    int status = 0;
    waitpid(pid, &status, 0);
    if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
      std::fprintf(stderr, "variant reduction=%d symmetry=%d failed\n", reduction, symmetry);
      return 1;
    }
  }
  return 0;
}
