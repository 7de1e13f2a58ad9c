// Figures of the configuration optimiser, printed, never asserted (docs/design.md, "Figures"):
//  1. full evaluations per second of random designs for the light-machining pick task, with one
//     worker and with every core;
//  2. the time exhaustive search with branch and bound takes to certify the optimum of a space
//     of about 32,000 four-joint designs (the same task on a fixed riser);
//  3. the share of 20 seeds in which GA, SA and the agents reach that optimum with at most 5 %
//     of the space evaluated;
//  4. agents against GA at equal budget: the evaluations each needed to first reach it.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <thread>

#include "cellvisor/design/optimize.hpp"

using namespace cellvisor::design;
using nlohmann::json;
namespace fs = std::filesystem;

namespace {

const fs::path kCells = fs::path(CELLVISOR_SOURCE_DIR) / "cells";

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

}  // namespace

int main() {
  const unsigned cores = std::max(1u, std::thread::hardware_concurrency());
  std::printf("cellvisor-design figures, %u cores\n\n", cores);

  // 1. Evaluations per second.
  {
    const Task task = Task::load_file(kCells / "tasks" / "light-machining-pick.json");
    const Inventory inv = Inventory::load_file(kCells / "inventories" / "table4.json");
    const SearchSpace space(inv, task);
    const Evaluator ev(task, space);
    for (int workers : {1, static_cast<int>(cores)}) {
      OptimizeOptions o;
      o.budget = 6000;
      o.seed = 11;
      o.workers = workers;
      const auto r = make_optimizer("ga")->run(ev, o);
      std::printf(
          "evaluations/s, light-machining pick task, table4 inventory, GA: %.0f with %d worker(s) "
          "(%llu in %.2f s)\n",
          r.evaluations / r.seconds, workers, static_cast<unsigned long long>(r.evaluations),
          r.seconds);
    }
    // Feasible designs cost a full solve of every pose; measure them alone too.
    OptimizeOptions o;
    o.budget = 30000;
    o.seed = 1;
    o.workers = static_cast<int>(cores);
    o.keep = 1;
    const auto best = make_optimizer("ga")->run(ev, o).best.front().design;
    const int n = 2000;
    const auto t0 = std::chrono::steady_clock::now();
    for (int i = 0; i < n; ++i) (void)ev.evaluate(best);
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::printf(
        "evaluations/s of the feasible optimum alone (8 poses solved, torques, collisions), one "
        "thread: %.0f\n\n",
        n / s);
  }

  // 2-4. A space of about 32,000 designs.
  json inv_doc = {
      {"inventory", "bench-scara"},
      {"catalog", "../modules/catalog.json"},
      {"base", "base-90"},
      {"modules",
       {{"prismatic-70", 1},
        {"revolute-70", 3},
        {"angular-70", 4},
        {"cylindrical-70-100", 1},
        {"cylindrical-70-250", 1},
        {"cylindrical-70-300", 1},
        {"tapered-90-70", 1},
        {"gripper-70", 1}}},
      {"adapters", json::array({{{"from", 90}, {"to", 70}, {"module", "tapered-90-70"}}})},
      {"rules", {{"min_joints", 4}, {"max_joints", 4}}}};
  const Inventory inv = Inventory::from_json(inv_doc, "bench-scara", kCells / "inventories");
  json task_doc = json::parse(std::ifstream(kCells / "tasks" / "light-machining-pick.json"));
  task_doc["base"] = {{"xyz", {0, 0, 0.04}}};
  const Task task = Task::from_json(task_doc, "light-machining-pick on a 40 mm riser");
  const SearchSpace space(inv, task);
  const Evaluator ev(task, space);
  const auto size = space.size();
  std::printf(
      "space: %llu four-joint designs (prismatic-70, three revolute-70, links of the 70 series)\n",
      static_cast<unsigned long long>(size));
  OptimizeOptions o;
  o.workers = static_cast<int>(cores);
  const auto exact = make_optimizer("exhaustive")->run(ev, o);
  std::printf("exhaustive, %u workers: %s in %.1f s after %llu evaluations (%.0f/s)%s\n", cores,
              exact.certified ? "optimum certified" : "NOT certified", exact.seconds,
              static_cast<unsigned long long>(exact.evaluations), exact.evaluations / exact.seconds,
              exact.best.front().evaluation.feasible ? "" : " (no feasible design)");
  const double optimum = exact.best.front().evaluation.cost;
  std::printf("  optimum: %s, cost %.3f\n\n", space.describe(exact.best.front().design).c_str(),
              optimum);

  const std::uint64_t budget = size / 20;
  std::vector<double> to_best_ga, to_best_agents;
  for (const std::string method : {"ga", "sa", "agents"}) {
    int hits = 0, feasible = 0;
    double seconds = 0;
    std::vector<double> best_costs;
    for (std::uint64_t seed = 1; seed <= 20; ++seed) {
      OptimizeOptions so;
      so.workers = static_cast<int>(cores);
      so.seed = seed;
      so.budget = budget;
      const auto r = make_optimizer(method)->run(ev, so);
      seconds += r.seconds;
      if (!r.best.empty()) {
        best_costs.push_back(r.best.front().evaluation.cost);
        feasible += r.best.front().evaluation.feasible;
      }
      if (!r.best.empty() && r.best.front().evaluation.cost <= optimum + 1e-9) {
        ++hits;
        if (method == "ga") to_best_ga.push_back(double(r.evaluations_to_best));
        if (method == "agents") to_best_agents.push_back(double(r.evaluations_to_best));
      }
    }
    std::printf(
        "%-7s reached the optimum in %2d of 20 seeds with %llu evaluations each (5 %% of the "
        "space), a feasible "
        "design in %2d, median best cost %.2f, %.1f s in all\n",
        method.c_str(), hits, static_cast<unsigned long long>(budget), feasible, median(best_costs),
        seconds);
  }
  std::printf(
      "\nagents vs GA at equal budget: reached the optimum %zu vs %zu times; median evaluations to "
      "it %.0f (agents) vs %s (GA)\n",
      to_best_agents.size(), to_best_ga.size(), median(to_best_agents),
      to_best_ga.empty() ? "never" : std::to_string(static_cast<long>(median(to_best_ga))).c_str());
  std::printf("(the paper: agents 4-6 times faster than GA at equal computing power)\n");
  return 0;
}
