#include "check.hpp"

#include <boost/asio/io_context.hpp>
#include <cellvisor/clocks.hpp>
#include <cellvisor/petri/mcc.hpp>
#include <cellvisor/server/supervisor.hpp>
#include <cstdio>
#include <spdlog/spdlog.h>

namespace cellvisor::server {

petri::AnalysisReport analyse_net(const petri::Net& net, std::vector<petri::PartialMarking> finals,
                                  const CheckLimits& limits, const std::atomic<bool>* cancel,
                                  std::vector<petri::Input> inputs,
                                  std::vector<petri::NamedFormula> properties) {
  petri::AnalysisOptions o;
  o.inputs = std::move(inputs);
  o.properties = std::move(properties);
  o.max_states = limits.max_states;
  o.max_seconds = limits.max_seconds;
  o.reduction = limits.reduction;
  o.final_markings = std::move(finals);
  if (limits.progress || cancel)
    o.progress = [print = limits.progress, cancel](const petri::AnalysisProgress& p) {
      if (print)
        std::fprintf(stderr, "analysis: %.*s, %zu states, %zu edges, %.1f s\n", static_cast<int>(p.phase.size()),
                     p.phase.data(), p.states, p.edges, p.seconds);
      return !cancel || !cancel->load();
    };
  return petri::analyze(net, o);
}

std::vector<petri::Input> event_inputs(const Cell& cell) {
  std::vector<petri::Input> out;
  for (const auto& e : cell.events) {
    if (!e.named) continue;
    petri::Input in{"event \"" + e.event + "\" of device \"" + e.device + "\"", {}, e.place};
    for (petri::TransitionId t = 0; t < cell.transitions.size(); ++t) {
      const auto& w = cell.transitions[t].when;
      if (w && w->device == e.device && w->event == e.event) in.transitions.push_back(t);
    }
    out.push_back(std::move(in));
  }
  return out;
}

petri::AnalysisReport analyse_cell(const Cell& cell, const CheckLimits& limits,
                                   const std::atomic<bool>* cancel) {
  // Routed device faults are explored as more ways a step can end (analysed_net).
  return analyse_net(analysed_net(cell), cell.finals, limits, cancel, event_inputs(cell),
                     cell.properties);
}

static std::string with_counterexample(const std::string& what, const petri::Answer& a) {
  std::string s = what;
  if (!a.detail.empty()) s += ": " + a.detail;
  if (!a.counterexample.empty()) {
    s += " (shortest firing sequence:";
    for (const auto& t : a.counterexample) s += " " + t;
    s += ")";
  }
  return s;
}

std::string unsoundness(const petri::AnalysisReport& r) {
  std::string s;
  if (r.deadlock_free.verdict == petri::Verdict::violated) s = with_counterexample("the net can deadlock", r.deadlock_free);
  if (r.bounded.verdict == petri::Verdict::violated)
    s += (s.empty() ? "" : "; ") + with_counterexample("the net is unbounded", r.bounded);
  if (r.resources_safe.verdict == petri::Verdict::violated)
    s += (s.empty() ? "" : "; ") + with_counterexample("a resource can hold more than one token", r.resources_safe);
  if (r.waits_for_inputs.verdict == petri::Verdict::violated)
    s += (s.empty() ? "" : "; ") +
         with_counterexample("the net can wait for device events that may never come",
                             r.waits_for_inputs);
  for (const auto& p : r.properties) {
    if (p.answer.verdict == petri::Verdict::violated)
      s += (s.empty() ? "" : "; ") +
           with_counterexample("property \"" + p.name + "\" is violated", p.answer);
  }
  return s;
}

std::string unproved(const petri::AnalysisReport& r) {
  std::string s;
  auto note = [&](const char* what, const petri::Answer& a) {
    if (a.verdict == petri::Verdict::unknown)
      s += std::string(s.empty() ? "" : ", ") + what + " (cut short by " + std::string(petri::to_string(a.limit)) + ")";
  };
  note("deadlock freedom", r.deadlock_free);
  note("boundedness", r.bounded);
  note("reachability of the final marking", r.final_reachable);
  note("independence from device events", r.waits_for_inputs);
  for (const auto& p : r.properties) {
    if (p.answer.verdict != petri::Verdict::unknown) continue;
    s += std::string(s.empty() ? "" : ", ") + "property \"" + p.name + "\" (" +
         (p.answer.limit != petri::Limit::none
              ? "cut short by " + std::string(petri::to_string(p.answer.limit))
              : p.answer.detail) +
         ")";
  }
  return s;
}

std::vector<std::string> check_mcc_properties(const petri::Net& net, const std::string& file,
                                              const CheckLimits& limits) {
  petri::AnalysisOptions o;
  o.max_states = limits.max_states;
  o.max_seconds = limits.max_seconds;
  return petri::mcc_answers(net, petri::read_mcc_properties_file(net, file), o);
}

std::vector<Diagnostic> every_problem(const PluginRegistry& plugins, CellDraft draft) {
  std::vector<Diagnostic> all = std::move(draft.diagnostics);
  if (!draft.checkable) return all;
  try {
    boost::asio::io_context io;
    VirtualClock clock;
    SupervisorOptions o;
    o.hosting.contact = false;  // no device host is started or asked for a refused cell
    Supervisor probe(io, clock, plugins, std::move(draft.cell), o);
    for (auto& d : probe.prepare()) all.push_back(std::move(d));
  } catch (const std::exception& e) {
    spdlog::warn("the devices of the refused cell could not be checked: {}", e.what());
  }
  return all;
}

}  // namespace cellvisor::server
