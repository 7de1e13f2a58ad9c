#include <cstdio>
#include <nlohmann/json.hpp>
#include <utility>

#include "cellvisor/petri/analysis.hpp"

namespace cellvisor::petri {

namespace {

using nlohmann::json;

json answer_json(const Answer& a) {
  json j = {{"verdict", std::string(to_string(a.verdict))},
            {"proved", a.proved()},
            {"method", a.method},
            {"detail", a.detail}};
  if (a.limit != Limit::none) j["cut_short_by"] = std::string(to_string(a.limit));
  if (a.has_counterexample) {
    json m = json::object();
    for (const auto& [p, k] : a.reached) m[p] = k;
    j["counterexample"] = {{"firing_sequence", a.counterexample}, {"marking", m}};
  }
  return j;
}

json invariants_json(const std::vector<Invariant>& v, bool tokens) {
  json out = json::array();
  for (const Invariant& inv : v) {
    json w = json::object();
    for (const auto& [n, k] : inv.weights) w[n] = k;
    json j = {{"weights", w}};
    if (tokens) j["tokens"] = inv.tokens;
    out.push_back(std::move(j));
  }
  return out;
}

std::string fmt_seconds(double s) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.3f s", s);
  return buf;
}

std::string line_for(const char* title, const Answer& a) {
  std::string s = std::string(title) + ": " + std::string(to_string(a.verdict));
  if (a.verdict == Verdict::unknown && a.limit != Limit::none) {
    s += " (cut short by " + std::string(to_string(a.limit)) + ")";
  } else if (a.proved() && !a.method.empty()) {
    s += " (proved by " + a.method + ")";
  }
  s += "\n";
  if (!a.detail.empty()) s += "    " + a.detail + "\n";
  if (a.has_counterexample) {
    s += "    counterexample: ";
    if (a.counterexample.empty()) {
      s += "(the initial marking)";
    }
    for (std::size_t i = 0; i < a.counterexample.size(); ++i) {
      s += (i ? " -> " : "") + a.counterexample[i];
    }
    s += "\n    reaches: ";
    if (a.reached.empty()) s += "(no tokens anywhere)";
    for (std::size_t i = 0; i < a.reached.size(); ++i) {
      s += (i ? ", " : "") + a.reached[i].first + "=" + std::to_string(a.reached[i].second);
    }
    s += "\n";
  }
  return s;
}

std::string join(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += (s.empty() ? "" : ", ") + x;
  return s;
}

}  // namespace

nlohmann::json AnalysisReport::to_json() const {
  json j;
  j["state_space"] = {{"built", state_space.built},
                      {"states", state_space.states},
                      {"edges", state_space.edges},
                      {"complete", state_space.complete},
                      {"reduced", state_space.reduced},
                      {"symmetric", state_space.symmetric},
                      {"symmetries", state_space.symmetries},
                      {"seconds", state_space.seconds},
                      {"memory_bytes", state_space.memory_bytes}};
  if (state_space.limit != Limit::none) {
    j["state_space"]["cut_short_by"] = std::string(to_string(state_space.limit));
  }
  j["coverability"] = {{"built", coverability.built},
                       {"nodes", coverability.nodes},
                       {"complete", coverability.complete},
                       {"seconds", coverability.seconds}};
  if (coverability.limit != Limit::none) {
    j["coverability"]["cut_short_by"] = std::string(to_string(coverability.limit));
  }
  j["properties"] = {{"bounded", answer_json(bounded)},
                     {"deadlock_free", answer_json(deadlock_free)},
                     {"final_reachable", answer_json(final_reachable)},
                     {"live", answer_json(live)},
                     {"no_dead_transitions", answer_json(no_dead_transitions)},
                     {"resources_safe", answer_json(resources_safe)},
                     {"waits_for_inputs", answer_json(waits_for_inputs)}};
  json up = json::array();
  for (const PropertyResult& r : properties) {
    json e = answer_json(r.answer);
    e["name"] = r.name;
    e["formula"] = r.formula;
    if (r.answer.has_counterexample) e["witness"] = r.witness;
    up.push_back(std::move(e));
  }
  j["user_properties"] = std::move(up);
  json b = json::array();
  for (const PlaceBound& pb : bounds) {
    json e = {{"place", pb.place}, {"seen", pb.seen}, {"method", pb.method}};
    if (pb.unbounded) {
      e["bound"] = "unbounded";
    } else if (pb.bound) {
      e["bound"] = *pb.bound;
      e["exact"] = pb.exact;
    } else {
      e["bound"] = nullptr;
    }
    b.push_back(std::move(e));
  }
  j["bounds"] = std::move(b);
  json t = json::array();
  for (const TransitionStatus& ts : transitions) {
    t.push_back({{"transition", ts.name},
                 {"dead", std::string(to_string(ts.dead))},
                 {"live", std::string(to_string(ts.live))}});
  }
  j["transitions"] = std::move(t);
  j["dead_transitions"] = dead_transitions;
  j["structure"] = {{"p_invariants", invariants_json(structure.p_invariants, true)},
                    {"p_invariants_complete", structure.p_invariants_complete},
                    {"t_invariants", invariants_json(structure.t_invariants, false)},
                    {"t_invariants_complete", structure.t_invariants_complete},
                    {"covered_by_p_invariants", structure.covered_by_p_invariants},
                    {"ordinary", structure.ordinary},
                    {"free_choice", structure.free_choice},
                    {"siphons", structure.siphons},
                    {"siphons_complete", structure.siphons_complete},
                    {"traps", structure.traps},
                    {"traps_complete", structure.traps_complete},
                    {"siphons_without_marked_trap", structure.siphons_without_marked_trap},
                    {"commoner", std::string(to_string(structure.commoner))}};
  if (structure.limit != Limit::none) {
    j["structure"]["cut_short_by"] = std::string(to_string(structure.limit));
    json cut = json::object();
    const std::pair<const char*, Limit> phases[] = {{"p_invariants", structure.p_invariants_limit},
                                                    {"t_invariants", structure.t_invariants_limit},
                                                    {"siphons", structure.siphons_limit},
                                                    {"traps", structure.traps_limit}};
    for (const auto& [name, lim] : phases) {
      if (lim != Limit::none) cut[name] = std::string(to_string(lim));
    }
    j["structure"]["cut_short"] = std::move(cut);
  }
  j["seconds"] = seconds;
  return j;
}

std::string AnalysisReport::to_text() const {
  std::string s;
  s += "State space: " + std::to_string(state_space.states) + " states, " +
       std::to_string(state_space.edges) + " edges, " +
       (state_space.complete ? "complete" : "incomplete") +
       (state_space.reduced ? ", stubborn-set reduced" : "") +
       (state_space.symmetric
            ? ", symmetry reduced (" + std::to_string(state_space.symmetries) + " generators)"
            : "");
  if (state_space.limit != Limit::none) {
    s += " (cut short by " + std::string(to_string(state_space.limit)) + ")";
  }
  s += ", " + fmt_seconds(state_space.seconds) + "\n";
  if (coverability.built) {
    s += "Coverability tree: " + std::to_string(coverability.nodes) + " nodes, " +
         (coverability.complete ? "complete" : "incomplete");
    if (coverability.limit != Limit::none) {
      s += " (cut short by " + std::string(to_string(coverability.limit)) + ")";
    }
    s += "\n";
  }
  s += "\n";
  s += line_for("Bounded", bounded);
  s += line_for("Deadlock-free", deadlock_free);
  s += line_for("Final marking always reachable", final_reachable);
  s += line_for("Live", live);
  s += line_for("No dead transitions", no_dead_transitions);
  s += line_for("Resources never above one token", resources_safe);
  if (waits_for_inputs.verdict != Verdict::not_applicable) {
    s += line_for("Never waits only for device events", waits_for_inputs);
  }
  for (const PropertyResult& r : properties) {
    std::string l = line_for(("Property " + r.name + " [" + r.formula + "]").c_str(), r.answer);
    if (r.witness) {
      const auto at = l.find("    counterexample: ");
      if (at != std::string::npos) l.replace(at, 20, "    witness: ");
    }
    s += l;
  }
  s += "\nPlace bounds:\n";
  for (const PlaceBound& b : bounds) {
    s += "  " + b.place + ": ";
    if (b.unbounded) {
      s += "unbounded";
    } else if (b.bound) {
      s += (b.exact ? "" : "<= ") + std::to_string(*b.bound);
    } else {
      s += "unknown (seen " + std::to_string(b.seen) + ")";
    }
    if (!b.method.empty()) s += " [" + b.method + "]";
    s += "\n";
  }
  if (!dead_transitions.empty()) s += "\nDead transitions: " + join(dead_transitions) + "\n";
  auto state = [](bool complete, Limit lim) {
    if (lim != Limit::none) return " (cut short by " + std::string(to_string(lim)) + ")";
    return std::string(complete ? "" : " (incomplete)");
  };
  s += "\nP-invariants" + state(structure.p_invariants_complete, structure.p_invariants_limit) +
       ":\n";
  for (const Invariant& inv : structure.p_invariants) {
    s += "  ";
    for (std::size_t i = 0; i < inv.weights.size(); ++i) {
      const auto& [n, w] = inv.weights[i];
      s += (i ? " + " : "") + (w == 1 ? "" : std::to_string(w) + "*") + n;
    }
    s += " = " + std::to_string(inv.tokens) + "\n";
  }
  s +=
      "T-invariants" + state(structure.t_invariants_complete, structure.t_invariants_limit) + ":\n";
  for (const Invariant& inv : structure.t_invariants) {
    s += "  ";
    for (std::size_t i = 0; i < inv.weights.size(); ++i) {
      const auto& [n, w] = inv.weights[i];
      s += (i ? ", " : "") + (w == 1 ? "" : std::to_string(w) + "*") + n;
    }
    s += "\n";
  }
  s += "Siphons" + state(structure.siphons_complete, structure.siphons_limit) + ": " +
       std::to_string(structure.siphons.size()) + " minimal";
  s += "; traps" + state(structure.traps_complete, structure.traps_limit) + ": " +
       std::to_string(structure.traps.size()) + " minimal\n";
  for (const auto& sp : structure.siphons_without_marked_trap) {
    s += "  siphon without a marked trap: {" + join(sp) + "}\n";
  }
  s += std::string("Free choice: ") + (structure.free_choice ? "yes" : "no") +
       "; Commoner's condition: " + std::string(to_string(structure.commoner)) + "\n";
  return s;
}

}  // namespace cellvisor::petri
