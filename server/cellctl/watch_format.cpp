#include "watch_format.hpp"

#include <cstdio>

namespace cellvisor::cellctl {

namespace {
std::string fixed(double v, int decimals) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
  return buf;
}
std::string pad(std::string s, std::size_t width) {
  if (s.size() < width) s.append(width - s.size(), ' ');
  return s;
}
std::string str(const nlohmann::json& j, const char* key) {
  auto it = j.find(key);
  if (it == j.end()) return {};
  return it->is_string() ? it->get<std::string>() : it->dump();
}
}  // namespace

std::string event_line(const nlohmann::json& e) {
  std::string t = fixed(e.value("time", 0.0), 3);
  if (t.size() < 10) t.insert(0, 10 - t.size(), ' ');
  const std::string kind = e.value("kind", std::string());
  auto step = [&](const char* what) {
    std::string s = t + "  " + pad(what, 9) +
                    pad(e.contains("transition") ? str(e, "transition") : "(manual)", 18) +
                    pad(str(e, "device") + "." + str(e, "instruction"), 20);
    if (e.contains("workpiece")) s += "workpiece " + str(e, "workpiece");
    if (e.contains("duration") && kind != "step.start")
      s += "  (" + fixed(e["duration"].get<double>(), 2) + " s)";
    if (e.contains("error") && e["error"].is_object())
      s += "  " + str(e["error"], "code") + ": " + str(e["error"], "message") +
           (str(e, "routed") == "retry" ? " [will retry]" : " [fail arcs]");
    return s;
  };
  if (kind == "step.start") return step("start");
  if (kind == "step.complete") return step("done");
  if (kind == "step.fail") return step("FAILED");
  if (kind == "state") {
    std::string s = t + "  state    " + str(e, "state");
    if (e.contains("reason")) s += "  (" + str(e, "reason") + ")";
    return s;
  }
  if (kind == "mode") return t + "  mode     " + str(e, "mode");
  if (kind == "device.fault")
    return t + "  FAULT    " + str(e, "device") + ": " + str(e, "code") + " " + str(e, "message");
  if (kind == "device.state") return t + "  device   " + str(e, "device") + " " + str(e, "state");
  if (kind == "device.event") return t + "  event    " + str(e, "device") + "." + str(e, "event");
  if (kind == "estop") return t + "  E-STOP   " + str(e, "reason");
  if (kind == "fire") return t + "  fire     " + str(e, "transition");
  if (kind == "run") return t + "  run      " + str(e, "run") + " of " + str(e, "cell") + " begins";
  if (kind == "handover.acked")
    return t + "  handover " + pad(str(e, "place"), 18) + pad("-> " + str(e, "by"), 20) +
           "workpiece " + str(e, "workpiece") + " (acknowledged)";
  if (kind == "handover.received") {
    const auto& from = e.contains("from") ? e["from"] : nlohmann::json::object();
    return t + "  handover " + pad(str(e, "place"), 18) + pad("<- " + str(from, "cell"), 20) +
           "workpiece " + str(e, "workpiece") + " (its " + str(from, "workpiece") + ")";
  }
  if (kind == "cell.reloaded")
    return t + "  reload   cell " + str(e, "cell") + " (generation " + str(e, "generation") + ")";
  return t + "  " + pad(kind, 9) + e.dump();
}

}  // namespace cellvisor::cellctl
