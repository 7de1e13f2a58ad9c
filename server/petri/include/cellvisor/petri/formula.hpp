// Formulas over a net's markings: state predicates (token counts, sums, comparisons,
// and/or/not, enabled(t), running(t)) under CTL (EX, AX, EF, AF, EG, AG, EU, AU), and their JSON
// form. Decided by check_properties (property.hpp); semantics in docs/petri.md, "Properties".
#pragma once

#include <cellvisor/petri/net.hpp>
#include <cstdint>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <utility>
#include <vector>

namespace cellvisor::petri {

// A formula that cannot be read: `pointer` locates it in its document (a JSON pointer for the
// JSON form, the property's id for the contest's XML).
class PropertyError : public NetError {
 public:
  PropertyError(std::string pointer, const std::string& what)
      : NetError(pointer.empty() ? what : pointer + ": " + what), pointer_(std::move(pointer)) {}
  const std::string& pointer() const { return pointer_; }

 private:
  std::string pointer_;
};

// A linear integer expression over the marking: constant + sum of weight * M(place).
struct TokenSum {
  std::vector<std::pair<PlaceId, std::int64_t>> places;
  std::int64_t constant = 0;

  std::int64_t value(const Marking& m) const {
    std::int64_t v = constant;
    for (const auto& [p, w] : places) v += w * std::int64_t{m[p]};
    return v;
  }
};

enum class Compare { lt, le, eq, ne, ge, gt };

struct Formula {
  enum class Op {
    constant,  // value
    compare,   // lhs cmp rhs
    enabled,   // some transition of `transitions` is enabled
    running,   // some task of `transitions` has an occurrence in flight (run time only)
    negation,
    conjunction,
    disjunction,
    ex,  // some successor satisfies args[0]
    ax,  // there is a successor and every successor satisfies args[0]
    ef,
    af,
    eg,
    ag,
    eu,  // E[args[0] U args[1]]
    au,  // A[args[0] U args[1]]
  };
  Op op = Op::constant;
  bool value = true;
  Compare cmp = Compare::le;
  TokenSum lhs, rhs;
  std::vector<TransitionId> transitions;
  std::vector<Formula> args;

  static Formula truth(bool v);
  static Formula compare(TokenSum lhs, Compare c, TokenSum rhs);
  static Formula enabled_any(std::vector<TransitionId> ts);
  static Formula running_any(std::vector<TransitionId> ts);
  static Formula unary(Op op, Formula a);
  static Formula binary(Op op, Formula a, Formula b);
  static Formula all(Op op, std::vector<Formula> args);  // conjunction / disjunction

  // No temporal operator: decided by one marking (and, for running, the tasks in flight).
  bool is_state_predicate() const;
  bool mentions_running() const;
  // Evaluates a state predicate (throws NetError for a temporal formula). `in_flight` is per
  // transition; empty means no task is running (the analysis model).
  bool holds(const Net& net, const Marking& m, const std::vector<std::uint32_t>& in_flight) const;
  std::string to_string(const Net& net) const;
};

// Reads the JSON form (docs/petri.md): {"invariant": P}, {"possibly": P}, {"inevitably": P},
// {"always_possible": P}, {"EX"|"AX"|"EF"|"AF"|"EG"|"AG": P}, {"EU"|"AU": [P, Q]},
// {"and"|"or": [...]}, {"not": P}, true, false, {"enabled": "t" | ["t", ...]},
// {"running": ...}, {"<="|"<"|"=="|"!="|">="|">": [E, E]} with E an integer, a place name, or
// {"sum": ["p", ...]}. Errors are PropertyError located by `pointer` (the formula's own).
Formula parse_formula(const Net& net, const nlohmann::json& j, const std::string& pointer);
nlohmann::json formula_to_json(const Net& net, const Formula& f);

// A property with a name, as a cell states it.
struct NamedFormula {
  std::string name;
  Formula formula;
};

}  // namespace cellvisor::petri
