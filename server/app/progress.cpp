#include "progress.hpp"

#include <cstdio>
#include <iomanip>
#include <sstream>

namespace cellvisor::server {

static std::string fixed(double v, int decimals) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
  return buf;
}

static std::string pad(std::string s, std::size_t width) {
  if (s.size() < width) s.append(width - s.size(), ' ');
  return s;
}

std::string progress_line(const Event& e) {
  std::string t = fixed(to_seconds(e.time), 3);
  if (t.size() < 10) t.insert(0, 10 - t.size(), ' ');
  const Json& d = e.data;
  auto step = [&](const char* what) {
    std::string s =
        t + "  " + pad(what, 9) + pad(d.value("transition", std::string("(manual)")), 18) +
        pad(d.value("device", std::string()) + "." + d.value("instruction", std::string()), 20);
    if (d.contains("workpiece")) s += "workpiece " + std::to_string(d["workpiece"].get<int>());
    if (d.contains("duration") && e.kind != "step.start")
      s += "  (" + fixed(d["duration"].get<double>(), 2) + " s)";
    if (d.contains("error"))
      s += "  " + d["error"].value("code", std::string()) + ": " +
           d["error"].value("message", std::string()) +
           (d.value("routed", std::string()) == "retry" ? " [will retry]" : " [fail arcs]");
    return s;
  };
  if (e.kind == "step.start") return step("start");
  if (e.kind == "step.complete") return step("done");
  if (e.kind == "step.fail") return step("FAILED");
  if (e.kind == "state") {
    std::string s = t + "  state    " + d.value("state", std::string());
    if (d.contains("reason")) s += "  (" + d["reason"].get<std::string>() + ")";
    return s;
  }
  if (e.kind == "device.fault")
    return t + "  FAULT    " + d.value("device", std::string()) + ": " +
           d.value("code", std::string()) + " " + d.value("message", std::string());
  if (e.kind == "estop") return t + "  E-STOP   " + d.value("reason", std::string());
  if (e.kind == "run")
    return t + "  run      " + std::to_string(d.value("run", 0)) + " of " +
           d.value("cell", std::string()) + " begins";
  if (e.kind == "cell.reloaded")
    return t + "  reload   cell " + d.value("cell", std::string()) + " (generation " +
           std::to_string(d.value("generation", 0)) + ")";
  return {};
}

void print_summary(std::ostream& out, const Supervisor& sup, packml::State ended) {
  const RunStatistics r = sup.statistics();
  out << "\nSummary of cell " << sup.cell().name << ", ended " << packml::to_string(ended) << "\n";
  out << "  workpieces done     " << r.workpieces_done << "\n";
  out << "  makespan            " << fixed(to_seconds(r.makespan), 2) << " s\n";
  out << "  mean cycle time     " << fixed(to_seconds(r.mean_cycle), 2) << " s per workpiece\n";
  if (r.workpieces_done > 0)
    out << "  throughput          "
        << fixed(to_seconds(r.makespan) / static_cast<double>(r.workpieces_done), 2)
        << " s per workpiece\n";
  out << "  steps               " << r.steps_completed << " completed, " << r.steps_failed
      << " failed\n";
  out << "  utilisation\n";
  const double span = to_seconds(r.makespan);
  for (const auto& d : r.devices) {
    const double u = span > 0 ? to_seconds(d.busy) / span : 0.0;
    out << "    " << pad(d.device, 16) << pad(fixed(100 * u, 1) + " %", 9) << d.steps << " steps, "
        << fixed(to_seconds(d.busy), 2) << " s busy\n";
  }
}

}  // namespace cellvisor::server
