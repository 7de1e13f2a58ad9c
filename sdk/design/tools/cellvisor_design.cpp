// cellvisor-design: task-driven configuration optimisation of modular robots (docs/design.md).
//   cellvisor-design task-from-cell CELL DEVICE [--out FILE]
//   cellvisor-design optimize TASK INVENTORY [--method M] [--budget N] [--seed S] [--workers N]
//                             [--out DIR] [--json]
//   cellvisor-design evaluate TASK INVENTORY ASSEMBLY [--json]
//   cellvisor-design apply CELL DEVICE ASSEMBLY [--out FILE]
#include <CLI/CLI.hpp>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>

#include "cellvisor/design/optimize.hpp"
#include "cellvisor/kinematics/error.hpp"
#include "cellvisor/kinematics/located_json.hpp"
#ifdef CELLVISOR_DESIGN_MPI
#include "mpi_evaluators.hpp"
#endif

namespace fs = std::filesystem;
namespace kin = cellvisor::kinematics;
using namespace cellvisor::design;
using nlohmann::json;

namespace {

struct ToolError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

void write_text(const fs::path& path, const std::string& text) {
  std::ofstream out(path);
  out << text;
  if (!out) throw ToolError("cannot write " + path.string());
}

std::string fixed(double v, int digits = 3) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}

json evaluation_json(const Evaluator& ev, const Evaluation& e) {
  json poses = json::array();
  const Task& task = ev.task();
  for (std::size_t i = 0; i < e.poses.size(); ++i) {
    const auto& p = e.poses[i];
    json q = json::array();
    for (int k = 0; k < p.q.size(); ++k) q.push_back(p.q[k]);
    poses.push_back({{"pose", task.poses[i].name},
                     {"reached", p.reached && p.collision.empty()},
                     {"position_error_mm", p.position_error * 1000},
                     {"orientation_error_rad", p.orientation_error},
                     {"manipulability", p.manipulability},
                     {"q", q}});
    if (!p.collision.empty()) poses.back()["collision"] = p.collision;
  }
  json loads = json::array();
  for (const auto& l : e.loads)
    loads.push_back({{"joint", l.joint},
                     {"peak", l.peak},
                     {"rated", l.rated},
                     {"margin", l.rated > 0 ? 1.0 - l.peak / l.rated : 1.0}});
  return {{"feasible", e.feasible},
          {"reason", e.reason},
          {"cost", e.cost},
          {"actuators", e.actuators},
          {"mass_kg", e.mass},
          {"min_manipulability", e.min_manipulability},
          {"torque_ratio", e.torque_ratio},
          {"terms",
           {{"actuators", e.term_actuators},
            {"mass", e.term_mass},
            {"dexterity", e.term_dexterity},
            {"torque", e.term_torque}}},
          {"poses_reached", e.poses_reached},
          {"poses_total", task.poses.size()},
          {"poses", poses},
          {"joint_loads", loads}};
}

// Why a runner-up lost to the best, in words.
std::string why_lost(const Evaluation& best, const Evaluation& e) {
  if (!e.feasible) return "infeasible: " + e.reason;
  if (std::abs(e.cost - best.cost) < 1e-9)
    return "ties with the best (same cost; listed after it by design key)";
  std::string s = "costs " + fixed(e.cost - best.cost, 2) + " more";
  std::vector<std::string> parts;
  if (e.actuators != best.actuators)
    parts.push_back(std::to_string(e.actuators) + " actuators against " +
                    std::to_string(best.actuators));
  if (std::abs(e.term_mass - best.term_mass) > 1e-9)
    parts.push_back("mass " + fixed(e.term_mass - best.term_mass, 2));
  if (std::abs(e.term_dexterity - best.term_dexterity) > 1e-9)
    parts.push_back("dexterity " + fixed(e.term_dexterity - best.term_dexterity, 2));
  if (std::abs(e.term_torque - best.term_torque) > 1e-9)
    parts.push_back("torque " + fixed(e.term_torque - best.term_torque, 2));
  for (std::size_t i = 0; i < parts.size(); ++i) s += (i == 0 ? ": " : ", ") + parts[i];
  return s;
}

int task_from_cell_cmd(const std::string& cell, const std::string& device, const std::string& out) {
  const json task = task_from_cell(cell, device);
  Task::from_json(task, "derived task");  // what we write must load
  if (out.empty())
    std::cout << task.dump(2) << "\n";
  else
    write_text(out, task.dump(2) + "\n");
  return 0;
}

#ifdef CELLVISOR_DESIGN_MPI
std::unique_ptr<mpi::Session> mpi_session;  // when started by mpirun
#endif

int optimize_cmd(const std::string& task_path, const std::string& inv_path,
                 const std::string& method, const OptimizeOptions& opt, const std::string& out_dir,
                 bool as_json) {
  const Task task = Task::load_file(task_path);
  const Inventory inv = Inventory::load_file(inv_path);
  const SearchSpace space(inv, task);
  const Evaluator ev(task, space);
  auto optimizer = make_optimizer(method);
  OptimizeOptions o = opt;
#ifdef CELLVISOR_DESIGN_MPI
  if (mpi_session) {
    if (mpi_session->rank() > 0) {
      mpi::serve(ev);
      return 0;
    }
    o.remote = mpi::remote_ranks(*mpi_session);
  }
#endif
  if (!as_json || !out_dir.empty())
    o.progress = [](const Progress& p) {
      std::fprintf(stderr, "%8.1f s  %8llu evaluations  %7.0f/s  best %.2f  %s\n", p.seconds,
                   static_cast<unsigned long long>(p.evaluations),
                   p.seconds > 0 ? p.evaluations / p.seconds : 0.0, p.best_cost, p.best.c_str());
    };
  const OptimizeResult r = optimizer->run(ev, o);
  if (r.best.empty()) throw ToolError("no design was evaluated");
  json designs = json::array();
  const Evaluation& best = r.best.front().evaluation;
  std::vector<json> assemblies;
  for (std::size_t i = 0; i < r.best.size(); ++i) {
    const auto& c = r.best[i];
    const std::string name = task.name + "-" + std::to_string(i + 1);
    std::string catalog_ref = inv.catalog_path.string();
    if (!out_dir.empty())
      catalog_ref = fs::relative(fs::absolute(inv.catalog_path), fs::absolute(out_dir)).string();
    assemblies.push_back(space.to_assembly(c.design, name, catalog_ref));
    json d = {{"rank", i + 1},
              {"assembly", name + ".json"},
              {"design", space.describe(c.design)},
              {"evaluation", evaluation_json(ev, c.evaluation)}};
    if (i > 0) d["lost_because"] = why_lost(best, c.evaluation);
    designs.push_back(d);
  }
  json report = {{"task", task.name},
                 {"inventory", inv.name},
                 {"method", r.method},
                 {"seed", opt.seed},
                 {"workers", o.remote ? o.remote->count() : opt.workers},
                 {"mpi_ranks", o.remote ? o.remote->count() + 1 : 0},
                 {"evaluations", r.evaluations},
                 {"evaluations_to_best", r.evaluations_to_best},
                 {"seconds", r.seconds},
                 {"evaluations_per_second", r.seconds > 0 ? r.evaluations / r.seconds : 0.0},
                 {"certified", r.certified},
                 {"designs", designs}};
  if (!out_dir.empty()) {
    fs::create_directories(out_dir);
    for (std::size_t i = 0; i < assemblies.size(); ++i)
      write_text(fs::path(out_dir) / (assemblies[i]["assembly"].get<std::string>() + ".json"),
                 assemblies[i].dump(2) + "\n");
    write_text(fs::path(out_dir) / "report.json", report.dump(2) + "\n");
  }
  if (as_json) {
    std::cout << report.dump(2) << "\n";
  } else {
    std::cout << r.method << ": " << r.evaluations << " evaluations in " << fixed(r.seconds, 1)
              << " s" << (r.certified ? ", optimum certified" : "") << "\n";
    for (const auto& d : designs) {
      const json& e = d["evaluation"];
      std::cout << "#" << d["rank"].get<int>() << "  cost " << fixed(e["cost"].get<double>(), 2)
                << "  " << e["actuators"].get<int>() << " actuators  "
                << fixed(e["mass_kg"].get<double>(), 2) << " kg  "
                << (e["feasible"].get<bool>() ? "feasible" : "infeasible") << "\n    "
                << d["design"].get<std::string>() << "\n";
      if (d.contains("lost_because"))
        std::cout << "    lost: " << d["lost_because"].get<std::string>() << "\n";
      else if (!e["feasible"].get<bool>())
        std::cout << "    " << e["reason"].get<std::string>() << "\n";
    }
  }
  return best.feasible ? 0 : 2;
}

int evaluate_cmd(const std::string& task_path, const std::string& inv_path,
                 const std::string& assembly, bool as_json) {
  const Task task = Task::load_file(task_path);
  const Inventory inv = Inventory::load_file(inv_path);
  const SearchSpace space(inv, task);
  const Evaluator ev(task, space);
  const auto aim = kin::AssemblyIncidenceMatrix::load_file(assembly, inv.catalog.get());
  const Evaluation e = ev.evaluate(aim);
  const json j = evaluation_json(ev, e);
  if (as_json)
    std::cout << j.dump(2) << "\n";
  else
    std::cout << (e.feasible ? "feasible" : "infeasible: " + e.reason) << "  cost "
              << fixed(e.cost, 2) << "  " << e.actuators << " actuators  " << fixed(e.mass, 2)
              << " kg  torque ratio " << fixed(e.torque_ratio) << "\n";
  return e.feasible ? 0 : 2;
}

int apply_cmd(const std::string& cell_path, const std::string& device, const std::string& assembly,
              std::string out) {
  json cell = kin::located::read_file(cell_path);
  const std::string src = cell_path;
  const json& devices = kin::located::member(cell, "devices", src, "");
  const json& dev = kin::located::member(devices, device, src, "/devices");
  const std::string type = dev.value("type", "");
  if (type != "modular_robot")
    throw kin::KinematicsError(kin::located::at(src, "/devices/" + device + "/type"),
                               "device \"" + device + "\" is a " + type + ", not a modular_robot");
  // The assembly must load and generate a model before anything is written.
  const auto aim = kin::AssemblyIncidenceMatrix::load_file(assembly);
  const auto model = kin::generate_model(aim);
  if (out.empty())
    out = (fs::path(cell_path).parent_path() /
           (fs::path(cell_path).stem().string() + "-" + aim.name() + ".json"))
              .string();
  const fs::path out_dir = fs::absolute(out).parent_path();
  json& d = cell["devices"][device];
  d["assembly"] = fs::relative(fs::absolute(assembly), out_dir).string();
  d["description"] = "designed by cellvisor-design: " + aim.name() + " (" +
                     std::to_string(model.dof()) + " joints)";
  json q = json::array();
  for (int i = 0; i < model.dof(); ++i)
    q.push_back(std::clamp(0.0, model.joint(i).lower, model.joint(i).upper));
  d["initial_q"] = q;
  if (cell.contains("$schema") && cell["$schema"].is_string()) {
    const fs::path schema =
        fs::absolute(fs::path(cell_path).parent_path() / cell["$schema"].get<std::string>());
    cell["$schema"] = fs::relative(schema, out_dir).string();
  }
  // Relative file references of the other devices keep pointing at the same files.
  const fs::path cell_dir = fs::absolute(cell_path).parent_path();
  for (auto& [name, other] : cell["devices"].items()) {
    if (name == device) continue;
    for (const char* key : {"assembly", "catalog", "eds"})
      if (other.contains(key) && other[key].is_string() &&
          fs::path(other[key].get<std::string>()).is_relative())
        other[key] = fs::relative(cell_dir / other[key].get<std::string>(), out_dir).string();
  }
  write_text(out, cell.dump(2) + "\n");
  std::cout << out << "\n";
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"cellvisor-design: task-driven configuration optimisation of modular robots"};
  app.require_subcommand(1);
  std::string cell, device, out, task, inventory, assembly, method = "ga";
  bool as_json = false;
  OptimizeOptions opt;

  auto* tfc =
      app.add_subcommand("task-from-cell", "the task a device of a cell must do, as a task file");
  tfc->add_option("cell", cell, "cell JSON")->required();
  tfc->add_option("device", device, "device name")->required();
  tfc->add_option("--out", out, "write the task here instead of standard output");

  auto* optc = app.add_subcommand(
      "optimize", "search the inventory's assemblies for the best one for the task");
  optc->add_option("task", task, "task JSON")->required();
  optc->add_option("inventory", inventory, "inventory JSON")->required();
  optc->add_option("--method", method, "exhaustive, ga, sa or agents")
      ->check(CLI::IsMember(optimizer_names()));
  optc->add_option("--budget", opt.budget,
                   "distinct evaluations (default: 2000; exhaustive: the whole space)");
  optc->add_option("--seed", opt.seed, "random seed");
  optc->add_option("--workers", opt.workers, "evaluation threads (0 = every core)")
      ->check(CLI::Range(0, 256));
  optc->add_option("--keep", opt.keep, "how many of the best designs to write")
      ->check(CLI::Range(1, 100));
  optc->add_option("--out", out, "directory for the best assemblies (AIM files) and report.json");
  optc->add_flag("--json", as_json, "print the report as JSON");

  auto* evc = app.add_subcommand("evaluate", "evaluate one assembly against a task");
  evc->add_option("task", task, "task JSON")->required();
  evc->add_option("inventory", inventory, "inventory JSON (its catalog and rules)")->required();
  evc->add_option("assembly", assembly, "assembly JSON")->required();
  evc->add_flag("--json", as_json, "print the evaluation as JSON");

  auto* app_c = app.add_subcommand("apply", "write a cell whose device uses an assembly");
  app_c->add_option("cell", cell, "cell JSON")->required();
  app_c->add_option("device", device, "a modular_robot device of the cell")->required();
  app_c->add_option("assembly", assembly, "assembly JSON")->required();
  app_c->add_option("--out", out,
                    "the cell to write (default: CELL-ASSEMBLY.json beside the cell)");

#ifdef CELLVISOR_DESIGN_MPI
  if (mpi::launched()) mpi_session = std::make_unique<mpi::Session>(argc, argv);
#endif
  CLI11_PARSE(app, argc, argv);
#ifdef CELLVISOR_DESIGN_MPI
  // Only optimize shares its work between ranks; every other command runs on rank 0 alone.
  if (mpi_session && mpi_session->rank() > 0 && !*optc) return 0;
#endif
  try {
    if (*tfc) return task_from_cell_cmd(cell, device, out);
    if (*optc) return optimize_cmd(task, inventory, method, opt, out, as_json);
    if (*evc) return evaluate_cmd(task, inventory, assembly, as_json);
    if (*app_c) return apply_cmd(cell, device, assembly, out);
  } catch (const std::exception& e) {
#ifdef CELLVISOR_DESIGN_MPI
    if (mpi_session && mpi_session->rank() > 0) {
      // Rank 0 would wait for this rank's answers for ever: the whole run stops.
      std::cerr << "cellvisor-design (MPI rank " << mpi_session->rank() << "): " << e.what()
                << "\n";
      mpi::abort_all(1);
    }
#endif
    std::cerr << "cellvisor-design: " << e.what() << "\n";
    return 1;
  }
  return 1;
}
