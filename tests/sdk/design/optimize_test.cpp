// The optimisers on a small space whose optimum exhaustive search certifies: the task is made
// from the forward kinematics of one design of the space (so some design reaches it), GA, SA
// and the agents reach the certified optimum in most of 20 seeds with a budget of a third of
// the space (the rates are printed), and exhaustive, GA and SA give the same answer for a seed
// with one worker and with three.
#include <gtest/gtest.h>

#include <cellvisor/design/optimize.hpp>
#include <cellvisor/kinematics/assembly.hpp>
#include <cellvisor/kinematics/kinematics.hpp>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

using namespace cellvisor::design;
namespace kin = cellvisor::kinematics;
using nlohmann::json;

namespace {

const std::filesystem::path kCells = std::filesystem::path(CELLVISOR_SOURCE_DIR) / "cells";

json small_inventory() {
  return {{"inventory", "small"},
          {"catalog", "../modules/catalog.json"},
          {"base", "base-90"},
          {"modules",
           {{"revolute-70", 2},
            {"prismatic-70", 1},
            {"angular-70", 2},
            {"cylindrical-70-100", 1},
            {"cylindrical-70-200", 1},
            {"cylindrical-70-300", 1},
            {"tapered-90-70", 1},
            {"gripper-70", 1}}},
          {"adapters", json::array({{{"from", 90}, {"to", 70}, {"module", "tapered-90-70"}}})},
          {"rules", {{"min_joints", 1}, {"max_joints", 3}}}};
}

struct SmallProblem {
  Inventory inventory;
  Task task;
  std::unique_ptr<SearchSpace> space;
  std::unique_ptr<Evaluator> ev;
  std::uint64_t size = 0;

  SmallProblem() {
    inventory = Inventory::from_json(small_inventory(), "small.json", kCells / "inventories");
    const SearchSpace probe(inventory);
    // The task: three tool positions of a three-joint design from the middle of the space.
    std::vector<Design> three;
    probe.enumerate(
        3, [&](const Design& d) { return three.push_back(d), true; },
        [](const Design&, int) { return false; });
    const Design source = three[three.size() / 2];
    const auto aim = kin::AssemblyIncidenceMatrix::from_json(
        probe.to_assembly(source, "src", inventory.catalog_path.string()), *inventory.catalog,
        "src");
    const auto model = kin::generate_model(aim);
    json poses = json::array();
    const double qs[3][3] = {{0.4, 0.3, 0.05}, {-0.8, 0.9, 0.1}, {1.6, -0.5, 0.12}};
    for (int k = 0; k < 3; ++k) {
      kin::JointVector q(3);
      for (int i = 0; i < 3; ++i)
        q[i] = std::clamp(qs[k][i], model.joint(i).lower + 0.01, model.joint(i).upper - 0.01);
      const kin::Pose p = kin::forward_kinematics(model, q);
      poses.push_back({{"name", "p" + std::to_string(k)},
                       {"xyz", {p.p.x(), p.p.y(), p.p.z()}},
                       {"position_only", true},
                       {"position_tolerance", 1e-4}});
    }
    task = Task::from_json({{"task", "small"}, {"poses", poses}, {"payload", {{"mass", 0.3}}}},
                           "small-task");
    space = std::make_unique<SearchSpace>(inventory, task);
    ev = std::make_unique<Evaluator>(task, *space);
    size = space->size();
  }
};

const SmallProblem& problem() {
  static const SmallProblem p;
  return p;
}

OptimizeResult run(const std::string& method, std::uint64_t seed, int workers,
                   std::uint64_t budget = 0) {
  OptimizeOptions o;
  o.seed = seed;
  o.workers = workers;
  o.budget = budget;
  return make_optimizer(method)->run(*problem().ev, o);
}

}  // namespace

TEST(DesignOptimize, ExhaustiveCertifiesTheOptimumWhateverTheWorkers) {
  const auto& p = problem();
  const OptimizeResult one = run("exhaustive", 1, 1), three = run("exhaustive", 1, 3);
  std::printf("space of %llu designs; exhaustive evaluated %llu (the rest pruned by the bound)\n",
              static_cast<unsigned long long>(p.size),
              static_cast<unsigned long long>(one.evaluations));
  ASSERT_TRUE(one.certified);
  ASSERT_FALSE(one.best.empty());
  const Evaluation& best = one.best.front().evaluation;
  ASSERT_TRUE(best.feasible) << best.reason;
  EXPECT_LE(one.evaluations, p.size);
  EXPECT_EQ(p.space->key(one.best.front().design), p.space->key(three.best.front().design));
  EXPECT_EQ(one.evaluations, three.evaluations);
  // The certificate: no design in the space is cheaper (checked by evaluating every one).
  double cheapest = 1e300;
  for (int n = 1; n <= 3; ++n)
    p.space->enumerate(
        n,
        [&](const Design& d) {
          return cheapest = std::min(cheapest, p.ev->evaluate(d).cost), true;
        },
        [](const Design&, int) { return false; });
  EXPECT_DOUBLE_EQ(cheapest, best.cost);
  std::printf("optimum: %s, cost %.3f\n", p.space->describe(one.best.front().design).c_str(),
              best.cost);
}

TEST(DesignOptimize, GaSaAndAgentsReachTheOptimumInMostSeeds) {
  const auto& p = problem();
  const OptimizeResult exact = run("exhaustive", 1, 2);
  ASSERT_TRUE(exact.certified);
  const double optimum = exact.best.front().evaluation.cost;
  const std::uint64_t budget = p.size / 3;
  for (const std::string method : {"ga", "sa", "agents"}) {
    int hits = 0;
    for (std::uint64_t seed = 1; seed <= 20; ++seed) {
      const OptimizeResult r = run(method, seed, 2, budget);
      EXPECT_LE(r.evaluations, budget + 64)
          << method;  // a generation or a batch past the budget at most
      if (!r.best.empty() && r.best.front().evaluation.cost <= optimum + 1e-9) ++hits;
    }
    std::printf(
        "%-7s reached the optimum in %2d of 20 seeds with %llu evaluations (%.0f %% of the "
        "space)\n",
        method.c_str(), hits, static_cast<unsigned long long>(budget),
        100.0 * double(budget) / double(p.size));
    EXPECT_GE(hits, 8) << method;  // a random pick of a third of the space: about 7 in 20
  }
}

TEST(DesignOptimize, GaAndSaAreDeterministicForASeedWhateverTheWorkers) {
  const auto& p = problem();
  for (const std::string method : {"ga", "sa"}) {
    const OptimizeResult a = run(method, 7, 1, 200), b = run(method, 7, 3, 200);
    ASSERT_FALSE(a.best.empty());
    EXPECT_EQ(a.evaluations, b.evaluations) << method;
    ASSERT_EQ(a.best.size(), b.best.size()) << method;
    for (std::size_t i = 0; i < a.best.size(); ++i) {
      EXPECT_EQ(p.space->key(a.best[i].design), p.space->key(b.best[i].design))
          << method << " #" << i;
      EXPECT_EQ(a.best[i].evaluation.cost, b.best[i].evaluation.cost) << method;
    }
  }
  EXPECT_THROW(make_optimizer("tabu"), std::invalid_argument);
}

TEST(DesignOptimize, ATightInventoryStillGivesRandomDesigns) {
  // Four joints from four joint modules and four bends: most designs drawn whole break the
  // inventory; the GA draws immigrants stage by stage then (seed 15 once ran out of tries).
  json inv = small_inventory();
  inv["modules"]["revolute-70"] = 3;
  inv["modules"]["angular-70"] = 4;
  inv["modules"].erase("cylindrical-70-200");
  inv["modules"]["cylindrical-70-250"] = 1;
  inv["rules"] = {{"min_joints", 4}, {"max_joints", 4}};
  const Inventory inventory = Inventory::from_json(inv, "tight.json", kCells / "inventories");
  json t = json::parse(std::ifstream(kCells / "tasks" / "light-machining-pick.json"));
  t["base"] = {{"xyz", {0, 0, 0.04}}};
  const Task task = Task::from_json(t, "tight-task");
  const SearchSpace space(inventory, task);
  const Evaluator ev(task, space);
  OptimizeOptions o;
  o.seed = 15;
  o.budget = 1823;
  o.workers = 2;
  OptimizeResult r;
  ASSERT_NO_THROW(r = make_optimizer("ga")->run(ev, o));
  EXPECT_GE(r.evaluations, o.budget);
}
