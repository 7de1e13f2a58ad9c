// cellvisor-kin: the kinematics library on the command line.
#include <CLI/CLI.hpp>
#include <cellvisor/files.hpp>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>

#include "cellvisor/kinematics/assembly.hpp"
#include "cellvisor/kinematics/calibration.hpp"
#include "cellvisor/kinematics/dynamics.hpp"
#include "cellvisor/kinematics/error.hpp"
#include "cellvisor/kinematics/ik.hpp"
#include "cellvisor/kinematics/kinematics.hpp"
#include "cellvisor/kinematics/parallel.hpp"

using namespace cellvisor::kinematics;
using nlohmann::json;

namespace {

// A model file, or an assembly file whose model is generated on the spot.
RobotModel load_model(const std::string& path) {
  std::string text;
  try {
    text = cellvisor::read_input_file(path);
  } catch (const cellvisor::InputFileError& e) {
    throw KinematicsError(path, e.reason());
  }
  if (cellvisor::json_nesting_depth(text) > cellvisor::kMaxJsonNesting)
    throw KinematicsError(path, cellvisor::too_deeply_nested());
  json doc;
  try {
    doc = json::parse(text);
  } catch (const json::exception& e) {
    throw KinematicsError(path, "invalid JSON: " + cellvisor::without_quoted_input(e.what()));
  }
  if (doc.is_object() && doc.contains("assembly"))
    return generate_model(AssemblyIncidenceMatrix::load_file(path));
  return RobotModel::from_json(doc, path);
}

JointVector to_joints(const RobotModel& m, const std::vector<double>& v, const std::string& what) {
  if (static_cast<int>(v.size()) != m.dof())
    throw KinematicsError(
        what, "expected " + std::to_string(m.dof()) + " values, got " + std::to_string(v.size()));
  JointVector q(m.dof());
  for (int i = 0; i < m.dof(); ++i) q[i] = v[static_cast<std::size_t>(i)];
  return q;
}

json to_json(const JointVector& v) {
  json a = json::array();
  for (int i = 0; i < v.size(); ++i) a.push_back(v[i]);
  return a;
}

json pose_json(const Pose& p) {
  return json{{"xyz", {p.p.x(), p.p.y(), p.p.z()}},
              {"rpy", {p.rpy().x(), p.rpy().y(), p.rpy().z()}}};
}

std::vector<std::vector<double>> read_csv(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw KinematicsError(path, "cannot open file");
  std::vector<std::vector<double>> rows;
  std::string line;
  int number = 0;
  while (std::getline(in, line)) {
    ++number;
    if (line.empty() || line[0] == '#') continue;
    std::vector<double> row;
    std::stringstream ss(line);
    std::string cell;
    while (std::getline(ss, cell, ',')) {
      try {
        std::size_t used = 0;
        row.push_back(std::stod(cell, &used));
      } catch (const std::exception&) {
        if (rows.empty() && row.empty()) break;  // a header line
        throw KinematicsError(path + ":" + std::to_string(number),
                              "not a number: \"" + cell + "\"");
      }
    }
    if (!row.empty()) rows.push_back(std::move(row));
  }
  return rows;
}

JointVector random_q(const RobotModel& m, std::mt19937_64& rng) {
  JointVector q(m.dof());
  for (int i = 0; i < m.dof(); ++i)
    q[i] = std::uniform_real_distribution<double>(m.joint(i).lower, m.joint(i).upper)(rng);
  return q;
}

// Wall time per call of one pass over `count` distinct samples (each configuration used once
// per pass, as KDL's own benchmarks draw fresh joint values), the median of `rounds` passes.
template <class F>
double ns_per_call(F&& f, std::size_t count, int rounds) {
  std::vector<double> t;
  for (int r = 0; r <= rounds; ++r) {
    auto t0 = std::chrono::steady_clock::now();
    for (std::size_t k = 0; k < count; ++k) f(k);
    double ns =
        std::chrono::duration<double, std::nano>(std::chrono::steady_clock::now() - t0).count();
    if (r > 0) t.push_back(ns / static_cast<double>(count));  // the first pass warms up
  }
  std::sort(t.begin(), t.end());
  return t[t.size() / 2];
}

json bench(const RobotModel& m, int targets, std::uint64_t seed, std::size_t samples) {
  std::mt19937_64 rng(seed);
  std::vector<JointVector> qs, qds, qdds;
  std::uniform_real_distribution<double> rate(-1.5, 1.5);
  for (std::size_t k = 0; k < samples; ++k) {
    qs.push_back(random_q(m, rng));
    JointVector qd(m.dof()), qdd(m.dof());
    for (int i = 0; i < m.dof(); ++i) qd[i] = rate(rng), qdd[i] = 2 * rate(rng);
    qds.push_back(qd);
    qdds.push_back(qdd);
  }
  volatile double sink = 0;
  const int rounds = 5;
  double fk = ns_per_call([&](std::size_t k) { sink = sink + forward_kinematics(m, qs[k]).p.x(); },
                          samples, rounds);
  double jac = ns_per_call(
      [&](std::size_t k) { sink = sink + tool_point_jacobian(m, qs[k])(0, 0); }, samples, rounds);
  double rnea = ns_per_call(
      [&](std::size_t k) { sink = sink + inverse_dynamics(m, qs[k], qds[k], qdds[k])[0]; }, samples,
      rounds);
  double mass = ns_per_call([&](std::size_t k) { sink = sink + mass_matrix(m, qs[k])(0, 0); },
                            samples, rounds);

  const IkSolver solver(m);
  std::vector<double> us;
  us.reserve(static_cast<std::size_t>(targets));
  int ok = 0;
  for (int k = 0; k < targets; ++k) {
    Pose target = forward_kinematics(m, random_q(m, rng));
    JointVector s = random_q(m, rng);
    auto t0 = std::chrono::steady_clock::now();
    IkResult r = solver.solve(target, s);
    us.push_back(
        std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count());
    Pose got = forward_kinematics(m, r.q);
    ok += r.converged && position_error(got, target) <= 1e-6 &&
          orientation_error(got, target) <= 1e-6 && m.first_violation(r.q, 0.0) < 0;
  }
  std::vector<double> sorted = us;
  std::sort(sorted.begin(), sorted.end());
  double mean = 0;
  for (double u : us) mean += u;
  mean /= std::max<std::size_t>(us.size(), 1);
  auto pct = [&](double p) {
    return sorted.empty()
               ? 0.0
               : sorted[std::min(sorted.size() - 1,
                                 static_cast<std::size_t>(p * static_cast<double>(sorted.size())))];
  };
  return json{{"model", m.name()},
              {"dof", m.dof()},
              {"fk_ns", fk},
              {"jacobian_ns", jac},
              {"rnea_ns", rnea},
              {"mass_matrix_ns", mass},
              {"samples", samples},
              {"timing", "wall time per call, median of 5 passes over distinct samples"},
              {"ik_targets", targets},
              {"ik_success", targets ? static_cast<double>(ok) / targets : 0.0},
              {"ik_mean_us", mean},
              {"ik_median_us", pct(0.5)},
              {"ik_p99_us", pct(0.99)},
              {"ik_closed_form", solver.has_closed_form()}};
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "cellvisor-kin: models of modular robots (catalog + assembly -> Local POE), FK, IK, "
      "dynamics, calibration"};
  app.require_subcommand(1);

  std::string assembly, catalog, out;
  bool urdf = false;
  auto* model_cmd = app.add_subcommand("model", "generate the model JSON (or URDF) of an assembly");
  model_cmd->add_option("assembly", assembly, "assembly JSON (cells/assemblies/*.json)")
      ->required();
  model_cmd->add_option("--catalog", catalog,
                        "module catalog (default: the one the assembly names)");
  model_cmd->add_flag("--urdf", urdf, "write URDF instead of the model JSON");
  model_cmd->add_option("-o,--output", out, "output file (default: standard output)");

  std::string model_path;
  std::vector<double> q, qd, qdd;
  bool links = false;
  auto* fk_cmd = app.add_subcommand("fk", "tool pose (and link frames) at a joint vector");
  fk_cmd->add_option("model", model_path, "model or assembly JSON")->required();
  fk_cmd->add_option("q", q, "joint values (rad, m)")->required();
  fk_cmd->add_flag("--links", links, "also print every link frame");

  std::string cases, mode = "first";
  int budget_us = 5000;
  auto* ik_cmd = app.add_subcommand(
      "ik", "solve IK cases: CSV rows of case, target joint vector, seed joint vector");
  ik_cmd->add_option("model", model_path, "model or assembly JSON")->required();
  ik_cmd->add_option("--cases", cases, "CSV file")->required();
  ik_cmd->add_option("--pick", mode, "first or nearest")
      ->check(CLI::IsMember({"first", "nearest"}));
  ik_cmd->add_option("--budget-us", budget_us, "time budget per case (CPU microseconds)");

  auto* rnea_cmd = app.add_subcommand("rnea", "inverse dynamics torques");
  rnea_cmd->add_option("model", model_path, "model or assembly JSON")->required();
  rnea_cmd->add_option("--q", q, "positions")->required();
  rnea_cmd->add_option("--qd", qd, "velocities");
  rnea_cmd->add_option("--qdd", qdd, "accelerations");

  std::string data;
  bool poses = false;
  auto* cal_cmd =
      app.add_subcommand("calibrate", "identify the initial-pose errors from measurements");
  cal_cmd->add_option("model", model_path, "nominal model or assembly JSON")->required();
  cal_cmd->add_option("--data", data, "CSV rows: q..., x, y, z [, roll, pitch, yaw]")->required();
  cal_cmd->add_flag("--poses", poses, "rows carry the measured orientation too");
  cal_cmd->add_option("-o,--output", out, "corrected model JSON")->required();

  int targets = 10000;
  std::uint64_t seed = 1;
  std::size_t samples = 100000;
  auto* bench_cmd = app.add_subcommand("bench",
                                       "one JSON line: FK, Jacobian, RNEA and mass matrix ns/call "
                                       "(wall time), IK success and times");
  bench_cmd->add_option("model", model_path, "model or assembly JSON")->required();
  bench_cmd->add_option("--targets", targets, "random reachable IK targets");
  bench_cmd->add_option("--seed", seed, "random seed");
  bench_cmd->add_option("--samples", samples, "distinct joint configurations per timing pass")
      ->check(CLI::Range(std::size_t{1}, std::size_t{10000000}));

  std::vector<double> orientation;
  std::string points_file;
  double step = 0.01, max_condition = 0;
  auto* ws_cmd = app.add_subcommand(
      "workspace", "reachable workspace of a closed-chain robot at one tool orientation");
  ws_cmd->add_option("assembly", assembly, "closed-chain assembly JSON")->required();
  ws_cmd->add_option("--orientation", orientation, "tool roll pitch yaw (rad); default: home's")
      ->expected(3);
  ws_cmd->add_option("--step", step, "grid spacing (m)")->check(CLI::PositiveNumber);
  ws_cmd->add_option("--max-condition", max_condition, "singularity bound (0 = none)");
  ws_cmd->add_option("--points", points_file, "write the reachable points as CSV x,y,z");

  CLI11_PARSE(app, argc, argv);

  try {
    if (*ws_cmd) {
      ParallelModel pm = ParallelModel::load_file(assembly);
      WorkspaceOptions wo;
      wo.step = step;
      wo.max_condition = max_condition;
      if (!orientation.empty()) {
        wo.home_orientation = false;
        wo.rpy = Vector3(orientation[0], orientation[1], orientation[2]);
      }
      Workspace w = reachable_workspace(pm, wo);
      if (!points_file.empty()) {
        std::ofstream f(points_file);
        f << "x,y,z\n";
        f.precision(17);
        for (const auto& p : w.points) f << p.x() << "," << p.y() << "," << p.z() << "\n";
        if (!f) throw KinematicsError(points_file, "cannot write file");
      }
      json j{{"assembly", pm.name()}, {"step", step}, {"points", w.points.size()}};
      j[w.dimension == 2 ? "area_m2" : "volume_m3"] = w.measure;
      std::cout << j.dump() << "\n";
      return 0;
    }
    if (*model_cmd) {
      std::unique_ptr<ModuleCatalog> cat;
      if (!catalog.empty())
        cat = std::make_unique<ModuleCatalog>(ModuleCatalog::load_file(catalog));
      RobotModel m = generate_model(AssemblyIncidenceMatrix::load_file(assembly, cat.get()));
      std::string text = urdf ? to_urdf(m) : m.to_json().dump(2) + "\n";
      if (out.empty()) {
        std::cout << text;
      } else {
        std::ofstream f(out);
        if (!(f << text)) throw KinematicsError(out, "cannot write file");
      }
    } else if (*fk_cmd) {
      RobotModel m = load_model(model_path);
      LinkFrames frames;
      Pose tool = forward_kinematics(m, to_joints(m, q, "q"), frames);
      json j = pose_json(tool);
      if (links) {
        json l = json::object();
        for (int i = 0; i < m.dof(); ++i) l[m.joint(i).name] = pose_json(frames[i]);
        j["links"] = l;
      }
      std::cout << j.dump() << "\n";
    } else if (*ik_cmd) {
      RobotModel m = load_model(model_path);
      IkOptions o;
      o.pick = mode == "nearest" ? IkOptions::Pick::nearest_to_seed : IkOptions::Pick::first_found;
      o.time_budget = std::chrono::microseconds(budget_us);
      IkSolver solver(m, o);
      std::cout << "case,converged,iterations,time_us";
      for (int i = 0; i < m.dof(); ++i) std::cout << "," << m.joint(i).name;
      std::cout << "\n";
      auto rows = read_csv(cases);
      for (std::size_t k = 0; k < rows.size(); ++k) {
        const auto& row = rows[k];
        if (static_cast<int>(row.size()) != 1 + 2 * m.dof())
          throw KinematicsError(cases + ": case row " + std::to_string(k + 1),
                                "expected 1 + 2 x " + std::to_string(m.dof()) + " values, got " +
                                    std::to_string(row.size()));
        JointVector qt(m.dof()), s(m.dof());
        for (int i = 0; i < m.dof(); ++i)
          qt[i] = row[static_cast<std::size_t>(1 + i)],
          s[i] = row[static_cast<std::size_t>(1 + m.dof() + i)];
        Pose target = forward_kinematics(m, qt);
        auto t0 = std::chrono::steady_clock::now();
        IkResult r = solver.solve(target, s);
        double us = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0)
                        .count();
        std::printf("%.17g,%d,%d,%.3f", row[0], r.converged ? 1 : 0, r.iterations, us);
        for (int i = 0; i < m.dof(); ++i) std::printf(",%.17g", r.q[i]);
        std::printf("\n");
      }
    } else if (*rnea_cmd) {
      RobotModel m = load_model(model_path);
      JointVector jq = to_joints(m, q, "--q");
      JointVector jqd = qd.empty() ? JointVector::Zero(m.dof()) : to_joints(m, qd, "--qd");
      JointVector jqdd = qdd.empty() ? JointVector::Zero(m.dof()) : to_joints(m, qdd, "--qdd");
      std::cout << json{{"tau", to_json(inverse_dynamics(m, jq, jqd, jqdd))}}.dump() << "\n";
    } else if (*cal_cmd) {
      RobotModel m = load_model(model_path);
      std::vector<CalibrationMeasurement> meas;
      const std::size_t width = static_cast<std::size_t>(m.dof()) + (poses ? 6 : 3);
      auto rows = read_csv(data);
      for (std::size_t k = 0; k < rows.size(); ++k) {
        const auto& row = rows[k];
        if (row.size() != width)
          throw KinematicsError(
              data + ": row " + std::to_string(k + 1),
              "expected " + std::to_string(width) + " values, got " + std::to_string(row.size()));
        CalibrationMeasurement c;
        c.q.resize(m.dof());
        for (int i = 0; i < m.dof(); ++i) c.q[i] = row[static_cast<std::size_t>(i)];
        const std::size_t o = static_cast<std::size_t>(m.dof());
        c.tool.p = Vector3(row[o], row[o + 1], row[o + 2]);
        if (poses) c.tool.R = rotation_rpy(Vector3(row[o + 3], row[o + 4], row[o + 5]));
        meas.push_back(c);
      }
      CalibrationOptions opt;
      opt.positions_only = !poses;
      CalibrationResult r = calibrate(m, meas, opt);
      r.corrected.save_file(out);
      json params = json::object();
      for (int i = 0; i < m.dof(); ++i) {
        const Vector6& d = r.parameters[static_cast<std::size_t>(i)];
        params[m.joint(i).name] = {d[0], d[1], d[2], d[3], d[4], d[5]};
      }
      const Vector6& t = r.tool_parameters;
      std::cout << json{{"measurements", meas.size()},
                        {"rms_before_m", r.rms_before},
                        {"rms_after_m", r.rms_after},
                        {"max_before_m", r.max_before},
                        {"max_after_m", r.max_after},
                        {"iterations", r.iterations},
                        {"rank", r.rank},
                        {"parameters", params},
                        {"tool_parameters", {t[0], t[1], t[2], t[3], t[4], t[5]}},
                        {"output", out}}
                       .dump()
                << "\n";
    } else if (*bench_cmd) {
      std::cout << bench(load_model(model_path), targets, seed, samples).dump() << "\n";
    }
  } catch (const KinematicsError& e) {
    std::cerr << "cellvisor-kin: " << e.what() << "\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "cellvisor-kin: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
