// Soundness of a cell's net before it moves: the Petri-net analysis of server/petri run on a
// cell (its final markings as the allowed stops), and on bare PNML nets.
#pragma once

#include <cellvisor/petri/analysis.hpp>
#include <atomic>
#include <cellvisor/server/cell.hpp>
#include <cellvisor/server/plugin_registry.hpp>
#include <ostream>

namespace cellvisor::server {

struct CheckLimits {
  std::size_t max_states = 2'000'000;
  double max_seconds = 30.0;
  bool reduction = false;
  bool progress = false;  // progress lines on stderr during long searches
};

// `cancel`, when given and set (from another thread), cuts the analysis short.
petri::AnalysisReport analyse_net(const petri::Net& net, std::vector<petri::PartialMarking> finals,
                                  const CheckLimits& limits,
                                  const std::atomic<bool>* cancel = nullptr,
                                  std::vector<petri::Input> inputs = {},
                                  std::vector<petri::NamedFormula> properties = {});
// The same for a cell: its final markings, and its device events as inputs the supervisor does
// not control (petri::Input), each with its event place when the event is buffered.
petri::AnalysisReport analyse_cell(const Cell& cell, const CheckLimits& limits,
                                   const std::atomic<bool>* cancel = nullptr);
std::vector<petri::Input> event_inputs(const Cell& cell);
// Why the net must not run: a proved deadlock, an unbounded place (an event place among them), a
// resource that can hold two tokens (a robot doing two things at once), or a reachable marking
// where only device events could move it; empty when none of these.
std::string unsoundness(const petri::AnalysisReport& report);
// What the analysis could not settle within its limits, for a warning; empty when all proved.
std::string unproved(const petri::AnalysisReport& report);

// `cellvisord --check NET.pnml --properties FILE.xml`: the Model Checking Contest's answer
// lines for the property file (one "FORMULA <id> ..." line per formula).
std::vector<std::string> check_mcc_properties(const petri::Net& net, const std::string& file,
                                              const CheckLimits& limits);

// The file's problems, and those of the devices of what could be read: the draft's devices are
// created and configured on a scratch supervisor, in virtual time, and their bindings checked,
// so one run reports every independent mistake. Not used for a draft without problems.
std::vector<Diagnostic> every_problem(const PluginRegistry& plugins, CellDraft draft);

}  // namespace cellvisor::server
