// User-stated properties: the JSON form of formulas, and CTL model checking on the explicit
// reachability graph (labelling, bottom-up; EU and AU backwards from their goal states).
#include <algorithm>
#include <cellvisor/json_pointer.hpp>
#include <cellvisor/petri/property.hpp>
#include <deque>
#include <limits>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>

#include "analysis_internal.hpp"

namespace cellvisor::petri {

using detail::CompiledNet;
using detail::StateGraph;
using Op = Formula::Op;

Formula Formula::truth(bool v) {
  Formula f;
  f.op = Op::constant;
  f.value = v;
  return f;
}

Formula Formula::compare(TokenSum lhs, Compare c, TokenSum rhs) {
  Formula f;
  f.op = Op::compare;
  f.lhs = std::move(lhs);
  f.cmp = c;
  f.rhs = std::move(rhs);
  return f;
}

Formula Formula::enabled_any(std::vector<TransitionId> ts) {
  Formula f;
  f.op = Op::enabled;
  f.transitions = std::move(ts);
  return f;
}

Formula Formula::running_any(std::vector<TransitionId> ts) {
  Formula f;
  f.op = Op::running;
  f.transitions = std::move(ts);
  return f;
}

Formula Formula::unary(Op op, Formula a) {
  Formula f;
  f.op = op;
  f.args.push_back(std::move(a));
  return f;
}

Formula Formula::binary(Op op, Formula a, Formula b) {
  Formula f;
  f.op = op;
  f.args.push_back(std::move(a));
  f.args.push_back(std::move(b));
  return f;
}

Formula Formula::all(Op op, std::vector<Formula> args) {
  Formula f;
  f.op = op;
  f.args = std::move(args);
  return f;
}

namespace {

bool temporal(Op op) {
  switch (op) {
    case Op::ex:
    case Op::ax:
    case Op::ef:
    case Op::af:
    case Op::eg:
    case Op::ag:
    case Op::eu:
    case Op::au:
      return true;
    default:
      return false;
  }
}

bool compare(std::int64_t a, Compare c, std::int64_t b) {
  switch (c) {
    case Compare::lt:
      return a < b;
    case Compare::le:
      return a <= b;
    case Compare::eq:
      return a == b;
    case Compare::ne:
      return a != b;
    case Compare::ge:
      return a >= b;
    case Compare::gt:
      return a > b;
  }
  return false;
}

const char* compare_name(Compare c) {
  switch (c) {
    case Compare::lt:
      return "<";
    case Compare::le:
      return "<=";
    case Compare::eq:
      return "==";
    case Compare::ne:
      return "!=";
    case Compare::ge:
      return ">=";
    case Compare::gt:
      return ">";
  }
  return "?";
}

const char* op_name(Op op) {
  switch (op) {
    case Op::ex:
      return "EX";
    case Op::ax:
      return "AX";
    case Op::ef:
      return "EF";
    case Op::af:
      return "AF";
    case Op::eg:
      return "EG";
    case Op::ag:
      return "AG";
    case Op::eu:
      return "EU";
    case Op::au:
      return "AU";
    case Op::negation:
      return "not";
    case Op::conjunction:
      return "and";
    case Op::disjunction:
      return "or";
    case Op::enabled:
      return "enabled";
    case Op::running:
      return "running";
    default:
      return "";
  }
}

// Whether transition t is enabled at m, as the engine decides it, without a PetriNet.
bool enabled_at(const Net& net, TransitionId t, const Marking& m) {
  const Transition& tr = net.transition(t);
  for (const Arc& a : tr.in) {
    if (m[a.place] < a.weight) return false;
  }
  for (const Arc& a : tr.inhibit) {
    if (m[a.place] >= a.weight) return false;
  }
  for (const Arc& o : tr.out) {
    const auto& cap = net.place(o.place).capacity;
    if (!cap) continue;
    std::uint64_t in = 0;
    for (const Arc& i : tr.in) {
      if (i.place == o.place) in = i.weight;
    }
    if (std::uint64_t{m[o.place]} + o.weight > std::uint64_t{*cap} + in) return false;
  }
  return true;
}

std::string sum_to_string(const Net& net, const TokenSum& s) {
  std::string out;
  for (const auto& [p, w] : s.places) {
    if (!out.empty()) out += " + ";
    if (w != 1) out += std::to_string(w) + "*";
    out += net.place(p).name;
  }
  if (s.constant != 0 || out.empty()) {
    if (!out.empty()) out += " + ";
    out += std::to_string(s.constant);
  }
  return out;
}

std::string transitions_to_string(const Net& net, const std::vector<TransitionId>& ts) {
  std::string out;
  for (TransitionId t : ts) out += (out.empty() ? "" : ", ") + net.transition(t).name;
  return out;
}

}  // namespace

bool Formula::is_state_predicate() const {
  if (temporal(op)) return false;
  return std::all_of(args.begin(), args.end(),
                     [](const Formula& a) { return a.is_state_predicate(); });
}

bool Formula::mentions_running() const {
  if (op == Op::running) return true;
  return std::any_of(args.begin(), args.end(),
                     [](const Formula& a) { return a.mentions_running(); });
}

bool Formula::holds(const Net& net, const Marking& m,
                    const std::vector<std::uint32_t>& in_flight) const {
  switch (op) {
    case Op::constant:
      return value;
    case Op::compare:
      return petri::compare(lhs.value(m), cmp, rhs.value(m));
    case Op::enabled:
      return std::any_of(transitions.begin(), transitions.end(),
                         [&](TransitionId t) { return enabled_at(net, t, m); });
    case Op::running:
      return std::any_of(transitions.begin(), transitions.end(),
                         [&](TransitionId t) { return t < in_flight.size() && in_flight[t] > 0; });
    case Op::negation:
      return !args[0].holds(net, m, in_flight);
    case Op::conjunction:
      return std::all_of(args.begin(), args.end(),
                         [&](const Formula& a) { return a.holds(net, m, in_flight); });
    case Op::disjunction:
      return std::any_of(args.begin(), args.end(),
                         [&](const Formula& a) { return a.holds(net, m, in_flight); });
    default:
      throw NetError(std::string("the temporal formula ") + op_name(op) +
                     " is not decided by one marking");
  }
}

std::string Formula::to_string(const Net& net) const {
  switch (op) {
    case Op::constant:
      return value ? "true" : "false";
    case Op::compare:
      return sum_to_string(net, lhs) + " " + compare_name(cmp) + " " + sum_to_string(net, rhs);
    case Op::enabled:
    case Op::running:
      return std::string(op_name(op)) + "(" + transitions_to_string(net, transitions) + ")";
    case Op::negation:
      return "not (" + args[0].to_string(net) + ")";
    case Op::conjunction:
    case Op::disjunction: {
      if (args.empty()) return op == Op::conjunction ? "true" : "false";
      std::string out;
      for (const Formula& a : args) {
        if (!out.empty()) out += op == Op::conjunction ? " and " : " or ";
        out += "(" + a.to_string(net) + ")";
      }
      return out;
    }
    case Op::eu:
    case Op::au:
      return std::string(op == Op::eu ? "E" : "A") + "[(" + args[0].to_string(net) + ") U (" +
             args[1].to_string(net) + ")]";
    default:
      return std::string(op_name(op)) + " (" + args[0].to_string(net) + ")";
  }
}

// ---------------------------------------------------------------------------------------------
// The JSON form.

namespace {

using nlohmann::json;

PlaceId place_named(const Net& net, const json& j, const std::string& ptr) {
  if (!j.is_string()) throw PropertyError(ptr, "expected a place name");
  const auto p = net.find_place(j.get<std::string>());
  if (!p) throw PropertyError(ptr, "no place \"" + j.get<std::string>() + "\"");
  return *p;
}

TokenSum parse_sum(const Net& net, const json& j, const std::string& ptr) {
  TokenSum s;
  // Constants within +-2^40 keep every sum far from overflow (token counts are 32 bits).
  constexpr std::int64_t kMaxConstant = std::int64_t{1} << 40;
  if (j.is_number_unsigned()) {
    if (j.get<std::uint64_t>() > static_cast<std::uint64_t>(kMaxConstant))
      throw PropertyError(ptr, "a constant above 2^40");
    s.constant = static_cast<std::int64_t>(j.get<std::uint64_t>());
    return s;
  }
  if (j.is_number_integer()) {
    s.constant = j.get<std::int64_t>();
    if (s.constant < -kMaxConstant || s.constant > kMaxConstant)
      throw PropertyError(ptr, "a constant outside +-2^40");
    return s;
  }
  if (j.is_string()) {
    s.places.emplace_back(place_named(net, j, ptr), 1);
    return s;
  }
  if (j.is_object() && j.size() == 1 && (j.contains("sum") || j.contains("tokens"))) {
    const bool sum = j.contains("sum");
    const json& v = sum ? j["sum"] : j["tokens"];
    const std::string vp = ptr + (sum ? "/sum" : "/tokens");
    if (v.is_string()) {
      s.places.emplace_back(place_named(net, v, vp), 1);
      return s;
    }
    if (!v.is_array() || v.empty())
      throw PropertyError(vp, "expected a place name or a non-empty list of them");
    for (std::size_t i = 0; i < v.size(); ++i)
      s.places.emplace_back(place_named(net, v[i], vp + "/" + std::to_string(i)), 1);
    return s;
  }
  throw PropertyError(ptr, "expected an integer, a place name or {\"sum\": [places]}");
}

std::vector<TransitionId> parse_transitions(const Net& net, const json& j, const std::string& ptr) {
  std::vector<TransitionId> out;
  auto one = [&](const json& v, const std::string& p) {
    if (!v.is_string()) throw PropertyError(p, "expected a transition name");
    const auto t = net.find_transition(v.get<std::string>());
    if (!t) throw PropertyError(p, "no transition \"" + v.get<std::string>() + "\"");
    out.push_back(*t);
  };
  if (j.is_array()) {
    if (j.empty()) throw PropertyError(ptr, "expected at least one transition");
    for (std::size_t i = 0; i < j.size(); ++i) one(j[i], ptr + "/" + std::to_string(i));
  } else {
    one(j, ptr);
  }
  return out;
}

struct Named {
  const char* key;
  Op op;
};

constexpr Named kUnary[] = {{"EX", Op::ex},        {"AX", Op::ax},       {"EF", Op::ef},
                            {"AF", Op::af},        {"EG", Op::eg},       {"AG", Op::ag},
                            {"invariant", Op::ag}, {"possibly", Op::ef}, {"inevitably", Op::af},
                            {"not", Op::negation}};

struct NamedCompare {
  const char* key;
  Compare cmp;
};
constexpr NamedCompare kCompare[] = {{"<", Compare::lt},  {"<=", Compare::le}, {"==", Compare::eq},
                                     {"!=", Compare::ne}, {">=", Compare::ge}, {">", Compare::gt}};

}  // namespace

Formula parse_formula(const Net& net, const json& j, const std::string& ptr) {
  if (j.is_boolean()) return Formula::truth(j.get<bool>());
  if (!j.is_object() || j.size() != 1)
    throw PropertyError(ptr, "expected true, false or an object with one operator");
  const std::string key = j.begin().key();
  const json& v = j.begin().value();
  const std::string vp = ptr + "/" + json_pointer_token(key);
  for (const Named& n : kUnary) {
    if (key == n.key) return Formula::unary(n.op, parse_formula(net, v, vp));
  }
  if (key == "always_possible")
    return Formula::unary(Op::ag, Formula::unary(Op::ef, parse_formula(net, v, vp)));
  if (key == "EU" || key == "AU") {
    if (!v.is_array() || v.size() != 2)
      throw PropertyError(vp, "expected [while, until]: two formulas");
    return Formula::binary(key == "EU" ? Op::eu : Op::au, parse_formula(net, v[0], vp + "/0"),
                           parse_formula(net, v[1], vp + "/1"));
  }
  if (key == "and" || key == "or") {
    if (!v.is_array()) throw PropertyError(vp, "expected a list of formulas");
    std::vector<Formula> args;
    for (std::size_t i = 0; i < v.size(); ++i)
      args.push_back(parse_formula(net, v[i], vp + "/" + std::to_string(i)));
    return Formula::all(key == "and" ? Op::conjunction : Op::disjunction, std::move(args));
  }
  if (key == "enabled") return Formula::enabled_any(parse_transitions(net, v, vp));
  if (key == "running") {
    std::vector<TransitionId> ts = parse_transitions(net, v, vp);
    for (std::size_t i = 0; i < ts.size(); ++i) {
      if (!net.transition(ts[i]).task)
        throw PropertyError(v.is_array() ? vp + "/" + std::to_string(i) : vp,
                            "transition \"" + net.transition(ts[i]).name +
                                "\" is not a task (it fires at once and is never running)");
    }
    return Formula::running_any(std::move(ts));
  }
  for (const NamedCompare& c : kCompare) {
    if (key != c.key) continue;
    if (!v.is_array() || v.size() != 2)
      throw PropertyError(vp, "expected [left, right]: two expressions");
    return Formula::compare(parse_sum(net, v[0], vp + "/0"), c.cmp,
                            parse_sum(net, v[1], vp + "/1"));
  }
  throw PropertyError(vp, "unknown operator \"" + key + "\"");
}

json formula_to_json(const Net& net, const Formula& f) {
  auto sum = [&](const TokenSum& s) -> json {
    if (s.places.empty()) return s.constant;
    json names = json::array();
    for (const auto& [p, w] : s.places) {
      for (std::int64_t i = 0; i < w; ++i) names.push_back(net.place(p).name);
    }
    if (s.constant != 0) return json{{"sum", names}, {"constant", s.constant}};
    return names.size() == 1 ? names[0] : json{{"sum", names}};
  };
  switch (f.op) {
    case Op::constant:
      return f.value;
    case Op::compare:
      return json{{compare_name(f.cmp), json::array({sum(f.lhs), sum(f.rhs)})}};
    case Op::enabled:
    case Op::running: {
      json ts = json::array();
      for (TransitionId t : f.transitions) ts.push_back(net.transition(t).name);
      return json{{op_name(f.op), ts}};
    }
    case Op::conjunction:
    case Op::disjunction:
    case Op::eu:
    case Op::au: {
      json a = json::array();
      for (const Formula& x : f.args) a.push_back(formula_to_json(net, x));
      return json{{op_name(f.op), a}};
    }
    default:
      return json{{op_name(f.op), formula_to_json(net, f.args[0])}};
  }
}

// ---------------------------------------------------------------------------------------------
// Model checking.

namespace {

// The net the formulas are decided on, and how a formula's transitions map into it.
struct Model {
  Net net;                          // what is explored
  std::vector<TransitionId> start;  // per original transition: the transition that starts it
  std::vector<PlaceId> running;     // per original task: its running place (two-phase only)
  bool two_phase = false;
};

// Every task split in two: "<t> (start)" takes the inputs and marks "<t> (running)";
// "<t>" takes that token and gives the outputs; "<t> (fail)" gives the fail arcs instead.
// Capacities of a task's outputs are checked at its completion here, not reserved at its start.
Model make_model(const Net& net, bool two_phase) {
  Model m;
  m.two_phase = two_phase;
  for (PlaceId p = 0; p < net.place_count(); ++p) m.net.add_place(net.place(p));
  m.running.assign(net.transition_count(), 0);
  m.start.assign(net.transition_count(), 0);
  for (TransitionId t = 0; t < net.transition_count(); ++t) {
    const Transition& tr = net.transition(t);
    if (!two_phase || !tr.task) {
      m.start[t] = m.net.add_transition(tr);
      continue;
    }
    Place run;
    run.name = tr.name + " (running)";
    m.running[t] = m.net.add_place(run);
    Transition s;
    s.name = tr.name + " (start)";
    s.in = tr.in;
    s.inhibit = tr.inhibit;
    s.out = {{m.running[t], 1}};
    m.start[t] = m.net.add_transition(s);
    Transition c;
    c.name = tr.name;
    c.in = {{m.running[t], 1}};
    c.out = tr.out;
    m.net.add_transition(c);
    if (!tr.fail_out.empty()) {
      Transition f;
      f.name = tr.name + " (fail)";
      f.in = {{m.running[t], 1}};
      f.out = tr.fail_out;
      m.net.add_transition(f);
    }
    for (const FailureRoute& r : tr.fail_routes) {
      Transition f;
      f.name = tr.name + " (fail: " + r.code + ")";
      f.in = {{m.running[t], 1}};
      f.out = r.out;
      m.net.add_transition(f);
    }
  }
  return m;
}

// The formula over the model's ids; running(t) becomes a token in t's running place.
Formula to_model(const Formula& f, const Model& m) {
  Formula g = f;
  if (f.op == Op::enabled) {
    for (TransitionId& t : g.transitions) t = m.start[t];
  } else if (f.op == Op::running) {
    if (!m.two_phase) return Formula::truth(false);
    TokenSum s;
    for (TransitionId t : f.transitions) s.places.emplace_back(m.running[t], 1);
    return Formula::compare(s, Compare::ge, TokenSum{{}, 1});
  }
  for (Formula& a : g.args) a = to_model(a, m);
  return g;
}

struct Graph {
  const CompiledNet* c = nullptr;
  const StateGraph* g = nullptr;
  std::vector<std::uint32_t> pred_begin, pred;  // reverse edges, built when first needed

  std::size_t n() const { return g->size(); }
  bool complete() const { return g->complete; }
  std::uint64_t out_begin(std::uint32_t s) const { return g->edge_begin[s]; }
  std::uint64_t out_end(std::uint32_t s) const { return g->edge_begin[s + 1]; }
  bool deadlock(std::uint32_t s) const { return out_begin(s) == out_end(s); }

  void build_preds() {
    if (!pred_begin.empty()) return;
    const std::size_t n = g->expanded;
    pred_begin.assign(g->size() + 1, 0);
    for (std::uint64_t e = 0; e < g->edge_begin[n]; ++e) ++pred_begin[g->edge_to[e] + 1];
    for (std::size_t s = 0; s < g->size(); ++s) pred_begin[s + 1] += pred_begin[s];
    pred.resize(pred_begin.back());
    std::vector<std::uint32_t> fill(pred_begin.begin(), pred_begin.end() - 1);
    for (std::uint32_t s = 0; s < n; ++s) {
      for (std::uint64_t e = out_begin(s); e < out_end(s); ++e) pred[fill[g->edge_to[e]]++] = s;
    }
  }
};

using Labels = std::vector<char>;

// E[a U b]: backwards from the b-states through a-states.
Labels until_exists(Graph& gr, const Labels& a, const Labels& b) {
  gr.build_preds();
  Labels sat = b;
  std::deque<std::uint32_t> work;
  for (std::uint32_t s = 0; s < gr.n(); ++s) {
    if (sat[s]) work.push_back(s);
  }
  while (!work.empty()) {
    const std::uint32_t t = work.front();
    work.pop_front();
    for (std::uint32_t i = gr.pred_begin[t]; i < gr.pred_begin[t + 1]; ++i) {
      const std::uint32_t s = gr.pred[i];
      if (!sat[s] && a[s]) {
        sat[s] = 1;
        work.push_back(s);
      }
    }
  }
  return sat;
}

// A[a U b]: an a-state that is not a deadlock joins once every successor edge leads to the set.
Labels until_all(Graph& gr, const Labels& a, const Labels& b) {
  gr.build_preds();
  Labels sat = b;
  std::vector<std::uint64_t> left(gr.n());
  std::deque<std::uint32_t> work;
  for (std::uint32_t s = 0; s < gr.n(); ++s) {
    left[s] = gr.out_end(s) - gr.out_begin(s);
    if (sat[s]) work.push_back(s);
  }
  while (!work.empty()) {
    const std::uint32_t t = work.front();
    work.pop_front();
    for (std::uint32_t i = gr.pred_begin[t]; i < gr.pred_begin[t + 1]; ++i) {
      const std::uint32_t s = gr.pred[i];
      if (sat[s] || !a[s]) continue;
      if (--left[s] == 0) {
        sat[s] = 1;
        work.push_back(s);
      }
    }
  }
  return sat;
}

// EG a: the greatest set of a-states each of which is a deadlock (its maximal path ends there)
// or has a successor in the set.
Labels globally_exists(Graph& gr, const Labels& a) {
  gr.build_preds();
  Labels sat = a;
  std::vector<std::uint64_t> inside(gr.n(), 0);
  std::deque<std::uint32_t> work;
  for (std::uint32_t s = 0; s < gr.n(); ++s) {
    if (!sat[s]) continue;
    for (std::uint64_t e = gr.out_begin(s); e < gr.out_end(s); ++e)
      inside[s] += sat[gr.g->edge_to[e]] ? 1 : 0;
    if (inside[s] == 0 && !gr.deadlock(s)) {
      sat[s] = 0;
      work.push_back(s);
    }
  }
  while (!work.empty()) {
    const std::uint32_t t = work.front();
    work.pop_front();
    for (std::uint32_t i = gr.pred_begin[t]; i < gr.pred_begin[t + 1]; ++i) {
      const std::uint32_t s = gr.pred[i];
      if (!sat[s]) continue;
      if (--inside[s] == 0) {
        sat[s] = 0;
        work.push_back(s);
      }
    }
  }
  return sat;
}

struct Evaluator {
  Graph& gr;
  const Net& net;

  Labels atom(const Formula& f) {
    Labels out(gr.n());
    const std::vector<std::uint32_t> none;
    Marking m(gr.g->places);
    for (std::uint32_t s = 0; s < gr.n(); ++s) {
      gr.g->decode(s, m.data());
      out[s] = f.holds(net, m, none) ? 1 : 0;
    }
    return out;
  }

  Labels eval(const Formula& f) {
    if (f.is_state_predicate()) return atom(f);
    switch (f.op) {
      case Op::negation: {
        Labels a = eval(f.args[0]);
        for (char& c : a) c = !c;
        return a;
      }
      case Op::conjunction:
      case Op::disjunction: {
        const bool conj = f.op == Op::conjunction;
        Labels out(gr.n(), conj ? 1 : 0);
        for (const Formula& x : f.args) {
          const Labels a = eval(x);
          for (std::size_t s = 0; s < out.size(); ++s)
            out[s] = conj ? (out[s] && a[s]) : (out[s] || a[s]);
        }
        return out;
      }
      case Op::ex:
      case Op::ax: {
        const Labels a = eval(f.args[0]);
        Labels out(gr.n(), 0);
        for (std::uint32_t s = 0; s < gr.n(); ++s) {
          if (gr.deadlock(s)) continue;  // no next state: EX and AX are both false
          bool any = false, every = true;
          for (std::uint64_t e = gr.out_begin(s); e < gr.out_end(s); ++e) {
            const bool v = a[gr.g->edge_to[e]] != 0;
            any = any || v;
            every = every && v;
          }
          out[s] = (f.op == Op::ex ? any : every) ? 1 : 0;
        }
        return out;
      }
      case Op::ef:
        return until_exists(gr, Labels(gr.n(), 1), eval(f.args[0]));
      case Op::af:
        return until_all(gr, Labels(gr.n(), 1), eval(f.args[0]));
      case Op::eu:
        return until_exists(gr, eval(f.args[0]), eval(f.args[1]));
      case Op::au:
        return until_all(gr, eval(f.args[0]), eval(f.args[1]));
      case Op::eg:
        return globally_exists(gr, eval(f.args[0]));
      case Op::ag: {
        Labels a = eval(f.args[0]);
        for (char& c : a) c = !c;
        Labels r = until_exists(gr, Labels(gr.n(), 1), a);
        for (char& c : r) c = !c;
        return r;
      }
      default:
        return atom(f);
    }
  }
};

void attach_path(Answer& a, const CompiledNet& c, const StateGraph& g, std::uint32_t s) {
  for (std::uint32_t act : g.path_to(s)) a.counterexample.push_back(c.actions[act].name);
  const Marking m = g.marking(s);
  for (PlaceId p = 0; p < m.size(); ++p) {
    if (m[p] > 0) a.reached.emplace_back(c.net->place(p).name, m[p]);
  }
  a.has_counterexample = true;
}

std::string limit_words(const StateGraph& g) {
  return "the state space was cut short by " + std::string(to_string(g.limit)) + " after " +
         std::to_string(g.size()) + " states";
}

void attach_end(Answer& a, const Graph& gr, std::uint32_t s) {
  const Marking m = gr.g->marking(s);
  for (PlaceId q = 0; q < m.size(); ++q) {
    if (m[q] > 0) a.reached.emplace_back(gr.c->net->place(q).name, m[q]);
  }
  a.has_counterexample = true;
}

// A maximal path from `from` (appended to `steps` as transition names) that stays inside
// `inside`, which must hold EG of itself there: a successor in it is taken until the path ends
// in a deadlock or comes back to a state it passed (a lasso; `detail` says where it repeats
// from). Returns the state it ends in.
std::uint32_t lasso_within(Graph& gr, const Labels& inside, std::uint32_t from, Answer& a,
                           const char* what) {
  std::vector<std::uint32_t> visited_at(gr.n(), 0);  // 1 + step index, 0: not on the path
  std::uint32_t s = from;
  auto step = static_cast<std::uint32_t>(a.counterexample.size());
  visited_at[s] = step + 1;
  for (;;) {
    std::optional<std::uint64_t> next;
    for (std::uint64_t e = gr.out_begin(s); e < gr.out_end(s) && !next; ++e) {
      if (inside[gr.g->edge_to[e]]) next = e;
    }
    if (!next) {
      a.detail += std::string("; this path ") + what + " and ends in a deadlock";
      break;
    }
    a.counterexample.push_back(gr.c->actions[gr.g->edge_action[*next]].name);
    s = gr.g->edge_to[*next];
    ++step;
    if (visited_at[s] != 0) {
      a.detail += std::string("; this path ") + what + " for ever: it repeats from step " +
                  std::to_string(visited_at[s]) + " (no fairness is assumed)";
      break;
    }
    visited_at[s] = step + 1;
  }
  return s;
}

// The shortest path from the initial state through `through` states to a `to` state (the
// initial state may be a `to` state itself); its actions are appended. Returns the state, or
// nothing when there is none.
std::optional<std::uint32_t> path_through(Graph& gr, const Labels& through, const Labels& to,
                                          Answer& a) {
  const auto none = std::numeric_limits<std::uint32_t>::max();
  std::vector<std::uint32_t> parent(gr.n(), none), via(gr.n(), 0);
  std::deque<std::uint32_t> queue{0};
  parent[0] = 0;
  while (!queue.empty()) {
    const std::uint32_t s = queue.front();
    queue.pop_front();
    if (to[s]) {
      std::vector<std::string> names;
      for (std::uint32_t x = s; x != 0; x = parent[x])
        names.push_back(gr.c->actions[gr.g->edge_action[via[x]]].name);
      a.counterexample.insert(a.counterexample.end(), names.rbegin(), names.rend());
      return s;
    }
    if (!through[s] || s >= gr.g->expanded) continue;
    for (std::uint64_t e = gr.out_begin(s); e < gr.out_end(s); ++e) {
      const std::uint32_t t = gr.g->edge_to[e];
      if (parent[t] != none) continue;
      parent[t] = s;
      via[t] = static_cast<std::uint32_t>(e);
      queue.push_back(t);
    }
  }
  return std::nullopt;
}

// For a formula decided on the complete graph: the firing sequence that shows its verdict, where
// its top operator has one (after any negations): for an existential operator that holds, a
// witness (EX: a successor; EU: a path through the first argument to the second; EG: a path that
// keeps the argument for ever or to a deadlock; EF: to a marking with it); for a universal one
// that fails, a counterexample (AX: a successor without it; AU: a path through the first
// argument without the second to a marking with neither, or one that keeps it without the
// second for ever; AF: a path that never meets it; AG: to a marking without it).
void explain(Graph& gr, Evaluator& ev, const Formula& f, bool shown_true, Answer& a) {
  if (f.op == Op::negation) return explain(gr, ev, f.args[0], !shown_true, a);
  auto negate = [](Labels l) {
    for (char& c : l) c = !c;
    return l;
  };
  auto one_step = [&](const Labels& want) {
    for (std::uint64_t e = gr.out_begin(0); e < gr.out_end(0); ++e) {
      if (!want[gr.g->edge_to[e]]) continue;
      a.counterexample.push_back(gr.c->actions[gr.g->edge_action[e]].name);
      attach_end(a, gr, gr.g->edge_to[e]);
      return;
    }
  };
  const Labels all(gr.n(), 1);
  switch (f.op) {
    case Op::ex:
    case Op::ax:
      if (gr.deadlock(0)) {
        a.detail += " (the initial marking is a deadlock)";
      } else if ((f.op == Op::ex) == shown_true) {
        one_step(f.op == Op::ex ? ev.eval(f.args[0]) : negate(ev.eval(f.args[0])));
      }
      return;
    case Op::ef:
    case Op::ag:
      if ((f.op == Op::ef) == shown_true) {
        const Labels p = f.op == Op::ef ? ev.eval(f.args[0]) : negate(ev.eval(f.args[0]));
        if (auto s = path_through(gr, all, p, a)) attach_end(a, gr, *s);
      }
      return;
    case Op::eu:
      if (shown_true) {
        if (auto s = path_through(gr, ev.eval(f.args[0]), ev.eval(f.args[1]), a))
          attach_end(a, gr, *s);
      }
      return;
    case Op::eg:
    case Op::af: {
      if ((f.op == Op::eg) != shown_true) return;
      const Labels p = f.op == Op::eg ? ev.eval(f.args[0]) : negate(ev.eval(f.args[0]));
      const Labels keep = globally_exists(gr, p);
      if (!keep[0]) return;
      attach_end(a, gr, lasso_within(gr, keep, 0, a, f.op == Op::eg ? "keeps it" : "avoids it"));
      return;
    }
    case Op::au: {
      if (shown_true) return;
      // A[p U q] fails: p and not q until neither holds, or p and not q for ever.
      const Labels p = ev.eval(f.args[0]), q = ev.eval(f.args[1]);
      Labels p_not_q(gr.n()), neither(gr.n());
      for (std::size_t s = 0; s < gr.n(); ++s) {
        p_not_q[s] = p[s] && !q[s];
        neither[s] = !p[s] && !q[s];
      }
      if (auto s = path_through(gr, p_not_q, neither, a)) {
        a.detail += "; this path meets neither argument's second before the first fails";
        attach_end(a, gr, *s);
        return;
      }
      const Labels keep = globally_exists(gr, p_not_q);
      if (keep[0])
        attach_end(a, gr, lasso_within(gr, keep, 0, a, "never meets the second argument"));
      return;
    }
    default:
      return;
  }
}

// One formula on one explored graph.
PropertyAnswer decide(Graph& gr, Evaluator& ev, const Formula& f) {
  PropertyAnswer out;
  Answer& a = out.answer;
  out.states = gr.n();
  const StateGraph& g = *gr.g;
  a.method = "reachability graph";
  // A state predicate is the initial marking's.
  if (f.is_state_predicate()) {
    const bool v = ev.atom(f)[0] != 0;
    a.verdict = v ? Verdict::holds : Verdict::violated;
    a.method = "initial marking";
    a.detail = v ? "the initial marking satisfies it" : "the initial marking does not satisfy it";
    if (!v) attach_path(a, *gr.c, g, 0);
    return out;
  }
  // AG p and EF p with p decided state by state: a state found in a partial graph settles
  // them, and the lowest-numbered one (breadth first) has the shortest sequence.
  if ((f.op == Op::ag || f.op == Op::ef) && (f.args[0].is_state_predicate() || g.complete)) {
    const Labels p = f.args[0].is_state_predicate() ? ev.atom(f.args[0]) : ev.eval(f.args[0]);
    const bool want = f.op == Op::ef;
    for (std::uint32_t s = 0; s < gr.n(); ++s) {
      if ((p[s] != 0) != want) continue;
      a.verdict = want ? Verdict::holds : Verdict::violated;
      out.witness = want;
      a.detail = want ? "a reachable marking satisfies it (witness attached)"
                      : "a reachable marking violates it (counterexample attached)";
      attach_path(a, *gr.c, g, s);
      return out;
    }
    if (g.complete) {
      a.verdict = want ? Verdict::violated : Verdict::holds;
      a.detail =
          want ? "no reachable marking satisfies it" : "every reachable marking satisfies it";
      return out;
    }
  }
  if (!g.complete) {
    a.verdict = Verdict::unknown;
    a.limit = g.limit;
    a.detail = limit_words(g);
    return out;
  }
  const bool v = ev.eval(f)[0] != 0;
  a.verdict = v ? Verdict::holds : Verdict::violated;
  a.detail = v ? "it holds in the initial marking" : "it does not hold in the initial marking";
  explain(gr, ev, f, v, a);
  out.witness = v && a.has_counterexample;  // the sequence shows the verdict
  if (a.has_counterexample)
    a.detail += out.witness ? " (witness attached)" : " (counterexample attached)";
  return out;
}

struct Explored {
  Model model;
  CompiledNet compiled;
  StateGraph graph;
  std::unique_ptr<detail::Budget> budget;
};

// The model and its compiled actions; the graph is left to explore.
std::unique_ptr<Explored> compile_model(const Net& net, bool two_phase, const AnalysisOptions& o) {
  auto x = std::make_unique<Explored>();
  x->model =
      make_model(o.inputs.empty() ? net : detail::without_input_arcs(net, o.inputs), two_phase);
  x->budget = std::make_unique<detail::Budget>(o);
  x->compiled = detail::compile(x->model.net, *x->budget);
  x->graph.places = x->model.net.place_count();
  if (x->compiled.cut_short()) x->graph.limit = x->compiled.limit;
  return x;
}

std::unique_ptr<Explored> explore_model(const Net& net, bool two_phase, const AnalysisOptions& o) {
  auto x = compile_model(net, two_phase, o);
  if (!x->compiled.cut_short()) x->graph = detail::explore(x->compiled, *x->budget, false);
  return x;
}

// The question "can a marking where `f` holds (a state predicate of the model) be reached?"
// for the question-guided stubborn sets. The up-set of a predicate that does not hold: for a
// comparison, the actions that move its difference the needed way (exactly, by their effect);
// for enabled(t), the actions that can remove one reason t is disabled; for a conjunction, the
// up-set of one false member; for a disjunction, the union of all of them; negations are pushed
// inwards.
class PredicateGoal : public detail::Goal {
 public:
  PredicateGoal(const Formula& f, const Net& net, const CompiledNet& c)
      : f_(f), net_(net), c_(c), inc_(net.place_count()), dec_(net.place_count()) {
    for (std::uint32_t a = 0; a < c.actions.size(); ++a) {
      for (const auto& [p, d] : c.actions[a].delta) (d > 0 ? inc_ : dec_)[p].push_back(a);
    }
    index_comparisons(f);
  }

  bool holds(const Marking& m) const override { return f_.holds(net_, m, none_); }

  void up_set(const Marking& m, std::vector<std::uint32_t>& out) const override {
    out.clear();
    up(f_, true, m, out);
    std::sort(out.begin(), out.end());
    out.erase(std::unique(out.begin(), out.end()), out.end());
  }

 private:
  static Compare negated(Compare c) {
    switch (c) {
      case Compare::lt:
        return Compare::ge;
      case Compare::le:
        return Compare::gt;
      case Compare::eq:
        return Compare::ne;
      case Compare::ne:
        return Compare::eq;
      case Compare::ge:
        return Compare::lt;
      case Compare::gt:
        return Compare::le;
    }
    return c;
  }

  // Appends the actions of which one must fire for `f` to become `want` (it is !want now).
  void up(const Formula& f, bool want, const Marking& m, std::vector<std::uint32_t>& out) const {
    switch (f.op) {
      case Op::constant:
        return;  // it never changes
      case Op::negation:
        return up(f.args[0], !want, m, out);
      case Op::conjunction:
      case Op::disjunction: {
        // Becoming true needs every member of a conjunction (one false member will do) or any
        // member of a disjunction (all of them); becoming false, the other way round.
        const bool every = (f.op == Op::conjunction) == want;
        for (const Formula& a : f.args) {
          if (a.holds(net_, m, none_) == want) continue;
          up(a, want, m, out);
          if (every) return;
        }
        return;
      }
      case Op::compare: {
        const Compare c = want ? f.cmp : negated(f.cmp);
        const std::int64_t d = f.lhs.value(m) - f.rhs.value(m);
        const Moves& mv = moves_.at(&f);
        if (c == Compare::lt || c == Compare::le || (c == Compare::eq && d > 0)) {
          append(out, mv.shrink);
        } else if (c == Compare::gt || c == Compare::ge || c == Compare::eq) {
          append(out, mv.grow);
        } else {
          append(out, mv.grow);
          append(out, mv.shrink);
        }
        return;
      }
      case Op::enabled: {
        if (want) {
          // Every transition is disabled: for each, the actions that can lift one reason.
          for (TransitionId t : f.transitions) enabling(t, m, out);
        } else {
          // Each enabled one must become disabled: one of them will do.
          for (TransitionId t : f.transitions) {
            if (enabled_at(net_, t, m)) return disabling(t, out);
          }
        }
        return;
      }
      default:
        return;  // not a state predicate: never asked
    }
  }

  // Per comparison of the predicate: the actions that make lhs - rhs grow, and shrink.
  struct Moves {
    std::vector<std::uint32_t> grow, shrink;
  };

  void index_comparisons(const Formula& f) {
    if (f.op == Op::compare) {
      Moves& mv = moves_[&f];
      for (std::uint32_t a = 0; a < c_.actions.size(); ++a) {
        const std::int64_t e = effect(f, c_.actions[a]);
        if (e > 0) mv.grow.push_back(a);
        if (e < 0) mv.shrink.push_back(a);
      }
    }
    for (const Formula& a : f.args) index_comparisons(a);
  }

  // An action's effect on lhs - rhs.
  static std::int64_t effect(const Formula& f, const detail::Action& a) {
    std::int64_t e = 0;
    for (const auto& [p, d] : a.delta) {
      for (const auto& [q, w] : f.lhs.places)
        if (q == p) e += w * d;
      for (const auto& [q, w] : f.rhs.places)
        if (q == p) e -= w * d;
    }
    return e;
  }

  void append(std::vector<std::uint32_t>& out, const std::vector<std::uint32_t>& v) const {
    out.insert(out.end(), v.begin(), v.end());
  }

  // t is disabled at m: the actions that can take away the reason with the fewest of them.
  void enabling(TransitionId t, const Marking& m, std::vector<std::uint32_t>& out) const {
    const Transition& tr = net_.transition(t);
    const std::vector<std::uint32_t>* fix = nullptr;
    auto consider = [&](const std::vector<std::uint32_t>& v) {
      if (fix == nullptr || v.size() < fix->size()) fix = &v;
    };
    for (const Arc& x : tr.in)
      if (m[x.place] < x.weight) consider(inc_[x.place]);
    for (const Arc& x : tr.inhibit)
      if (m[x.place] >= x.weight) consider(dec_[x.place]);
    for (const Arc& x : tr.out) {
      const auto cap = net_.place(x.place).capacity;
      if (!cap) continue;
      Tokens in = 0;
      for (const Arc& i : tr.in)
        if (i.place == x.place) in = i.weight;
      if (std::uint64_t{m[x.place]} + x.weight > std::uint64_t{*cap} + in) consider(dec_[x.place]);
    }
    if (fix != nullptr) append(out, *fix);
  }

  // t is enabled: the actions that can disable it.
  void disabling(TransitionId t, std::vector<std::uint32_t>& out) const {
    const Transition& tr = net_.transition(t);
    for (const Arc& x : tr.in) append(out, dec_[x.place]);
    for (const Arc& x : tr.inhibit) append(out, inc_[x.place]);
    for (const Arc& x : tr.out)
      if (net_.place(x.place).capacity) append(out, inc_[x.place]);
  }

  const Formula& f_;
  const Net& net_;
  const CompiledNet& c_;
  std::vector<std::vector<std::uint32_t>> inc_, dec_;  // per place: actions adding, removing
  std::map<const Formula*, Moves> moves_;
  const std::vector<std::uint32_t> none_;
};

// The places a formula reads.
void places_read(const Formula& f, std::vector<PlaceId>& out) {
  for (const auto& [p, w] : f.lhs.places) out.push_back(p);
  for (const auto& [p, w] : f.rhs.places) out.push_back(p);
  for (const Formula& a : f.args) places_read(a, out);
}

// Whether f reads token counts only (no enabled() or running(), whose truth depends on the
// places around a transition).
bool reads_counts_only(const Formula& f) {
  if (f.op == Op::enabled || f.op == Op::running) return false;
  return std::all_of(f.args.begin(), f.args.end(), reads_counts_only);
}

// AG p or EF p, p over token counts, on the orbit representatives of the symmetries that fix
// every place p reads: the verdicts that need no firing sequence (AG p holds, EF p is
// violated), or nothing.
std::optional<PropertyAnswer> decide_by_symmetry(const detail::CompiledNet& compiled,
                                                 detail::Budget& budget, const Net& model,
                                                 const Formula& f) {
  std::vector<PlaceId> read;
  places_read(f, read);
  std::sort(read.begin(), read.end());
  read.erase(std::unique(read.begin(), read.end()), read.end());
  PartialMarking fixed;  // a value of its own per read place: no symmetry may move one
  for (std::size_t k = 0; k < read.size(); ++k)
    fixed.tokens.push_back({read[k], static_cast<Tokens>(k + 1)});
  const detail::Symmetries sym = detail::find_symmetries(compiled, {fixed});
  if (!sym.any()) return std::nullopt;
  const StateGraph g = detail::explore(compiled, budget, false, nullptr, &sym);
  if (!g.complete) return std::nullopt;
  Graph gr;
  gr.c = &compiled;
  gr.g = &g;
  Evaluator ev{gr, model};
  const Labels p = ev.atom(f.args[0]);
  const bool want = f.op == Op::ef;  // EF: some representative satisfies p; AG: one fails it
  if (std::any_of(p.begin(), p.end(), [&](char v) { return (v != 0) == want; }))
    return std::nullopt;  // the verdict needs a firing sequence, which this graph has not
  PropertyAnswer out;
  out.states = gr.n();
  out.answer.verdict = want ? Verdict::violated : Verdict::holds;
  out.answer.method = "reachability graph up to symmetry (" +
                      std::to_string(sym.generators.size()) +
                      " generators, fixing the places it reads)";
  out.answer.detail =
      want ? "no reachable marking satisfies it" : "every reachable marking satisfies it";
  return out;
}

}  // namespace

std::vector<PropertyAnswer> check_properties(const Net& net, const std::vector<Formula>& formulas,
                                             const AnalysisOptions& options) {
  std::vector<PropertyAnswer> out(formulas.size());
  for (const bool two_phase : {false, true}) {
    std::vector<std::size_t> mine;
    for (std::size_t i = 0; i < formulas.size(); ++i) {
      if (formulas[i].mentions_running() == two_phase) mine.push_back(i);
    }
    if (mine.empty()) continue;
    const auto x = compile_model(net, two_phase, options);
    if (x->compiled.cut_short()) {
      for (std::size_t i : mine) {
        out[i].answer.verdict = Verdict::unknown;
        out[i].answer.limit = x->graph.limit;
        out[i].answer.detail = "the analysis stopped while compiling the net (" +
                               std::string(to_string(x->graph.limit)) + ")";
      }
      continue;
    }
    // The question-guided reduction explores a graph per formula; it pays only when no formula
    // of this model needs the full graph anyway.
    auto reducible = [&](const Formula& f) {
      return (f.op == Op::ag || f.op == Op::ef) && f.args[0].is_state_predicate();
    };
    const bool reduce = options.property_reduction &&
                        std::all_of(mine.begin(), mine.end(),
                                    [&](std::size_t i) { return reducible(formulas[i]); });
    bool explored = false;  // the full graph, built for the first formula that needs it
    Graph gr;
    gr.c = &x->compiled;
    gr.g = &x->graph;
    Evaluator ev{gr, x->model.net};
    for (std::size_t i : mine) {
      // A device event's place fills as the events come, which the model leaves open (its
      // transitions fire as if the event had come): a formula that reads it is not decided.
      std::vector<PlaceId> read;
      places_read(formulas[i], read);
      const Input* reads_input = nullptr;
      for (const Input& in : options.inputs) {
        if (in.place && std::find(read.begin(), read.end(), *in.place) != read.end())
          reads_input = &in;
      }
      if (reads_input != nullptr) {
        out[i].answer.verdict = Verdict::unknown;
        out[i].answer.method = "not decided";
        out[i].answer.detail = "it reads place " + net.place(*reads_input->place).name +
                               ", which keeps " + reads_input->name +
                               " as it comes: the analysis does not model when";
        continue;
      }
      const Formula f = to_model(formulas[i], x->model);
      const char* phases = two_phase ? " (tasks in two phases)" : "";
      // AG p and EF p over a state predicate: the stubborn sets that keep every reachable
      // marking of the places p reads decide it on a smaller graph. Should that graph be cut
      // short without an answer, the full one is tried.
      if (reduce) {
        // AG p is decided as "no marking where not p is reachable".
        const Formula goal_f = f.op == Op::ef ? f.args[0] : Formula::unary(Op::negation, f.args[0]);
        const PredicateGoal goal(goal_f, x->model.net, x->compiled);
        const StateGraph reduced =
            detail::explore(x->compiled, *x->budget, false, nullptr, nullptr, &goal);
        Graph rg;
        rg.c = &x->compiled;
        rg.g = &reduced;
        Evaluator rev{rg, x->model.net};
        PropertyAnswer a = decide(rg, rev, f);
        if (a.answer.verdict != Verdict::unknown) {
          a.answer.method += std::string(", stubborn sets guided by the question") + phases;
          out[i] = std::move(a);
          continue;
        }
      }
      if (options.property_symmetry && reducible(f) && reads_counts_only(f.args[0])) {
        if (auto a = decide_by_symmetry(x->compiled, *x->budget, x->model.net, f)) {
          a->answer.method += phases;
          out[i] = std::move(*a);
          continue;
        }
      }
      if (!explored) {
        x->graph = detail::explore(x->compiled, *x->budget, false);
        explored = true;
      }
      out[i] = decide(gr, ev, f);
      out[i].answer.method += phases;
    }
  }
  return out;
}

std::vector<BoundAnswer> upper_bounds(const Net& net, const std::vector<std::vector<PlaceId>>& sums,
                                      const AnalysisOptions& options) {
  std::vector<BoundAnswer> out(sums.size());
  const auto x = explore_model(net, false, options);
  const StateGraph& g = x->graph;
  Marking m(g.places);
  std::vector<std::uint64_t> best(sums.size(), 0);
  for (std::uint32_t s = 0; s < g.size(); ++s) {
    g.decode(s, m.data());
    for (std::size_t i = 0; i < sums.size(); ++i) {
      std::uint64_t v = 0;
      for (PlaceId p : sums[i]) v += m[p];
      best[i] = std::max(best[i], v);
    }
  }
  for (std::size_t i = 0; i < sums.size(); ++i) {
    out[i].bound = best[i];
    Answer& a = out[i].answer;
    a.method = "reachability graph";
    if (g.complete) {
      a.verdict = Verdict::holds;
      a.detail = "at most " + std::to_string(best[i]) + " tokens in every reachable marking";
    } else {
      a.verdict = Verdict::unknown;
      a.limit = g.limit;
      a.detail = limit_words(g) + "; " + std::to_string(best[i]) + " tokens seen";
    }
  }
  return out;
}

}  // namespace cellvisor::petri
