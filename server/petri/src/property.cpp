// User-stated properties: the JSON form of formulas, and CTL model checking on the explicit
// reachability graph (labelling, bottom-up; EU and AU backwards from their goal states).
#include <algorithm>
#include <cellvisor/petri/json_pointer.hpp>
#include <cellvisor/petri/property.hpp>
#include <deque>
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

// For AF p violated: a maximal path that never meets p, as a firing sequence. It stays inside
// EG (not p): from the initial state, a successor in that set is taken until the path ends in a
// deadlock or comes back to a state it passed (a lasso; `detail` says where it repeats from).
void avoiding_path(Graph& gr, Evaluator& ev, const Formula& p, Answer& a) {
  Labels np = ev.eval(p);
  for (char& c : np) c = !c;
  const Labels eg = globally_exists(gr, np);
  if (!eg[0]) return;
  std::vector<std::uint32_t> visited_at(gr.n(), 0);  // 1 + step index, 0: not on the path
  std::uint32_t s = 0;
  std::uint32_t step = 0;
  visited_at[0] = 1;
  for (;;) {
    std::optional<std::uint64_t> next;
    for (std::uint64_t e = gr.out_begin(s); e < gr.out_end(s) && !next; ++e) {
      if (eg[gr.g->edge_to[e]]) next = e;
    }
    if (!next) {
      a.detail += "; this path avoids it and ends in a deadlock";
      break;
    }
    a.counterexample.push_back(gr.c->actions[gr.g->edge_action[*next]].name);
    s = gr.g->edge_to[*next];
    ++step;
    if (visited_at[s] != 0) {
      a.detail += "; this path avoids it for ever: it repeats from step " +
                  std::to_string(visited_at[s]) + " (no fairness is assumed)";
      break;
    }
    visited_at[s] = step + 1;
  }
  const Marking m = gr.g->marking(s);
  for (PlaceId q = 0; q < m.size(); ++q) {
    if (m[q] > 0) a.reached.emplace_back(gr.c->net->place(q).name, m[q]);
  }
  a.has_counterexample = true;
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
  if (!v && f.op == Op::af) {
    avoiding_path(gr, ev, f.args[0], a);
  } else if (!v && (f.op == Op::ax || f.op == Op::au) && gr.deadlock(0)) {
    a.detail += " (the initial marking is a deadlock)";
  }
  return out;
}

struct Explored {
  Model model;
  CompiledNet compiled;
  StateGraph graph;
  std::unique_ptr<detail::Budget> budget;
};

std::unique_ptr<Explored> explore_model(const Net& net, bool two_phase, const AnalysisOptions& o) {
  auto x = std::make_unique<Explored>();
  x->model =
      make_model(o.inputs.empty() ? net : detail::without_input_arcs(net, o.inputs), two_phase);
  x->budget = std::make_unique<detail::Budget>(o);
  x->compiled = detail::compile(x->model.net, *x->budget);
  if (x->compiled.cut_short()) {
    x->graph.places = x->model.net.place_count();
    x->graph.limit = x->compiled.limit;
    return x;
  }
  x->graph = detail::explore(x->compiled, *x->budget, false);
  return x;
}

// The places a formula reads.
void places_read(const Formula& f, std::vector<PlaceId>& out) {
  for (const auto& [p, w] : f.lhs.places) out.push_back(p);
  for (const auto& [p, w] : f.rhs.places) out.push_back(p);
  for (const Formula& a : f.args) places_read(a, out);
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
    const auto x = explore_model(net, two_phase, options);
    if (x->graph.size() == 0) {
      for (std::size_t i : mine) {
        out[i].answer.verdict = Verdict::unknown;
        out[i].answer.limit = x->graph.limit;
        out[i].answer.detail = "the analysis stopped while compiling the net (" +
                               std::string(to_string(x->graph.limit)) + ")";
      }
      continue;
    }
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
      out[i] = decide(gr, ev, to_model(formulas[i], x->model));
      if (two_phase) out[i].answer.method += " (tasks in two phases)";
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
