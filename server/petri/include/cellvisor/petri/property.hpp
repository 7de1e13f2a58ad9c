// Properties a user states over a net: state predicates over the marking (token counts, sums,
// comparisons, and/or/not, enabled(t), running(t)) under CTL (EX, AX, EF, AF, EG, AG, EU, AU),
// decided on the explicit reachability graph, with the shortest firing sequence as witness or
// counterexample where one exists. The semantics (paths, deadlocks, fairness) are in
// docs/petri.md, "Properties".
#pragma once

#include <cellvisor/petri/analysis.hpp>
#include <cellvisor/petri/formula.hpp>
#include <cellvisor/petri/net.hpp>
#include <cstdint>
#include <string>
#include <vector>

namespace cellvisor::petri {

// The answer to one formula: verdict holds (the formula is true in the initial marking),
// violated (false) or unknown (with the limit that cut the search short). `counterexample`
// holds, when `has_counterexample`, a firing sequence that shows the verdict where the top
// operator (after negations) has one: a witness of EX, EF, EU or EG that holds (`witness` is
// then true), a counterexample of AX, AG, AU or AF that fails; for a state predicate, empty.
// See docs/petri.md, "Counterexamples and witnesses".
struct PropertyAnswer {
  Answer answer;
  bool witness = false;
  std::size_t states = 0;  // states of the graph it was decided on
};

// Decides each formula on one reachability graph of `net` (full, never reduced: the
// formulas read arbitrary places). `options` gives the limits and the device-event inputs
// (their transitions may fire whenever the rest of their inputs allow). A formula that
// mentions running() is decided on the net with every task split into start and completion.
std::vector<PropertyAnswer> check_properties(const Net& net, const std::vector<Formula>& formulas,
                                             const AnalysisOptions& options = {});

// The most tokens the places together hold in a reachable marking; unknown when the graph
// was cut short (`seen` is then a lower bound).
struct BoundAnswer {
  Answer answer;
  std::uint64_t bound = 0;
};
std::vector<BoundAnswer> upper_bounds(const Net& net, const std::vector<std::vector<PlaceId>>& sums,
                                      const AnalysisOptions& options = {});

}  // namespace cellvisor::petri
