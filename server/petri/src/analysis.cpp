// The properties, decided from the reachability graph where it is complete and from the
// coverability tree and the structure where it is not.
#include <algorithm>
#include <cellvisor/petri/property.hpp>
#include <chrono>

#include "analysis_internal.hpp"

namespace cellvisor::petri {

using detail::CompiledNet;
using detail::CoverabilityResult;
using detail::StateGraph;

PartialMarking PartialMarking::by_name(
    const Net& net, std::initializer_list<std::pair<std::string_view, Tokens>> places) {
  PartialMarking m;
  for (const auto& [name, k] : places) {
    const auto id = net.find_place(name);
    if (!id) throw NetError("final marking: no place \"" + std::string(name) + "\"");
    m.tokens.emplace_back(*id, k);
  }
  return m;
}

bool PartialMarking::matches(const Marking& m) const {
  return std::all_of(tokens.begin(), tokens.end(), [&](const auto& pk) {
    return pk.first < m.size() && m[pk.first] == pk.second;
  });
}

std::string_view to_string(Limit l) {
  switch (l) {
    case Limit::none:
      return "none";
    case Limit::states:
      return "max states";
    case Limit::seconds:
      return "max seconds";
    case Limit::memory:
      return "max memory";
    case Limit::cancelled:
      return "cancelled";
    case Limit::invariants:
      return "max invariant rows";
    case Limit::siphons:
      return "max siphon steps";
    case Limit::reduction:
      return "the reduction (not preserved by it)";
    case Limit::overflow:
      return "token count overflow (more than 4294967295 tokens in a place)";
  }
  return "?";
}

std::string_view to_string(Verdict v) {
  switch (v) {
    case Verdict::holds:
      return "holds";
    case Verdict::violated:
      return "violated";
    case Verdict::unknown:
      return "unknown";
    case Verdict::not_applicable:
      return "not applicable";
  }
  return "?";
}

namespace {

constexpr const char* kGraph = "reachability graph";
constexpr const char* kTree = "coverability tree";

struct Context {
  const Net& net;
  const CompiledNet& c;
  const AnalysisOptions& opt;
  detail::Budget& budget;
  AnalysisReport& rep;
  StateGraph& g;
  const detail::Symmetries* sym;
  std::optional<CoverabilityResult> km;
  std::vector<std::optional<Tokens>> invariant_bound;
  // Why the graph could not decide: the limit it hit, or else the reduction it was built with.
  Limit graph_limit() const {
    if (g.limit != Limit::none) return g.limit;
    return g.reduced || g.symmetric ? Limit::reduction : Limit::states;
  }
  // The graph is the full one, or a quotient by symmetry only.
  bool full_or_symmetric() const { return g.complete && !g.reduced; }
  // The graph is the full one.
  bool full() const { return g.complete && !g.reduced && !g.symmetric; }
  std::string graph_method() const {
    if (g.reduced && g.symmetric) return "reachability graph (stubborn-set and symmetry reduced)";
    if (g.reduced) return "reachability graph (stubborn-set reduced)";
    if (g.symmetric) return "reachability graph (symmetry reduced)";
    return kGraph;
  }
};

std::vector<std::string> names_of(const CompiledNet& c, const std::vector<std::uint32_t>& acts) {
  std::vector<std::string> v;
  v.reserve(acts.size());
  for (std::uint32_t a : acts) v.push_back(c.actions[a].name);
  return v;
}

std::vector<std::pair<std::string, Tokens>> nonzero(const Net& net, const Marking& m) {
  std::vector<std::pair<std::string, Tokens>> v;
  for (PlaceId p = 0; p < m.size(); ++p) {
    if (m[p] != 0) v.emplace_back(net.place(p).name, m[p]);
  }
  return v;
}

// Sets a violation's witness: the firing sequence to state s of the graph. In a reduced graph
// the path is not necessarily shortest, and in a symmetry-reduced one it joins orbit
// representatives rather than markings, so the marking (a real, reachable one) is looked for
// again without reduction.
void witness(Context& x, Answer& a, std::uint32_t s) {
  const Marking m = x.g.marking(s);
  a.reached = nonzero(x.net, m);
  std::vector<std::uint32_t> path = x.g.path_to(s);
  if (x.g.reduced || x.g.symmetric) {
    StateGraph full = detail::explore(x.c, x.budget, false, &m);
    if (full.target) {
      path = full.path_to(*full.target);
    } else if (x.g.symmetric) {
      a.detail += " (no firing sequence: the search for one stopped at " +
                  std::string(to_string(full.limit)) + ")";
      return;
    } else {
      a.detail += " (the sequence is from the reduced graph and may not be the shortest)";
    }
  }
  a.counterexample = names_of(x.c, path);
  a.has_counterexample = true;
}

std::string seq_text(const std::vector<std::string>& v) {
  if (v.empty()) return "the initial marking";
  std::string s;
  for (const auto& n : v) {
    if (!s.empty()) s += ", ";
    s += n;
  }
  return s;
}

void decide_bounds(Context& x) {
  const Net& net = x.net;
  const std::size_t np = net.place_count();
  std::vector<char> fail_fed(np, 0);
  for (const auto& a : x.c.actions) {
    if (!a.fail) continue;
    for (const Arc& o : a.out) fail_fed[o.place] = 1;
  }
  const bool graph_exact = x.full_or_symmetric();
  for (PlaceId p = 0; p < np; ++p) {
    PlaceBound& b = x.rep.bounds[p];
    b.seen = x.g.max_tokens.empty() ? 0 : x.g.max_tokens[p];
    if (graph_exact) {
      b.bound = b.seen;
      b.exact = true;
      b.method = x.graph_method();
      continue;
    }
    if (x.km && x.km->omega[p]) {
      b.unbounded = true;
      b.method = kTree;
      continue;
    }
    if (x.km && x.km->complete) {
      b.bound = x.km->max_finite[p];
      b.exact = true;
      b.method = kTree;
      continue;
    }
    if (x.invariant_bound[p]) {
      b.bound = x.invariant_bound[p];
      b.method = "P-invariant";
    }
    const auto& cap = net.place(p).capacity;
    if (cap && !fail_fed[p] && (!b.bound || *cap < *b.bound)) {
      b.bound = *cap;
      b.method = "capacity";
    }
  }

  Answer& a = x.rep.bounded;
  for (PlaceId p = 0; p < np; ++p) {
    if (!x.rep.bounds[p].unbounded) continue;
    a.verdict = Verdict::violated;
    a.method = kTree;
    std::string places;
    for (PlaceId q : x.km->pumped_places) {
      if (!places.empty()) places += ", ";
      places += "\"" + net.place(q).name + "\"";
    }
    a.detail = "repeating the last " + std::to_string(x.km->pump.size()) +
               " firing(s) of the sequence grows " + places + " without bound";
    std::vector<std::uint32_t> seq = x.km->prefix;
    seq.insert(seq.end(), x.km->pump.begin(), x.km->pump.end());
    a.counterexample = names_of(x.c, seq);
    Marking m = net.initial_marking();
    for (std::uint32_t act : seq) x.c.fire(x.c.actions[act], m.data());
    a.reached = nonzero(net, m);
    a.has_counterexample = true;
    return;
  }
  if (std::all_of(x.rep.bounds.begin(), x.rep.bounds.end(),
                  [](const PlaceBound& b) { return b.bound.has_value(); })) {
    a.verdict = Verdict::holds;
    Tokens most = 0;
    for (const auto& b : x.rep.bounds) most = std::max(most, *b.bound);
    if (graph_exact) {
      a.method = x.graph_method();
    } else if (x.km && x.km->complete) {
      a.method = kTree;
    } else {
      a.method = "P-invariants and capacities";
    }
    a.detail = "no place ever holds more than " + std::to_string(most) + " token(s)";
    return;
  }
  if (x.rep.structure.covered_by_p_invariants) {
    a.verdict = Verdict::holds;
    a.method = "P-invariants";
    a.detail = "every place lies in a positive P-invariant: the net is structurally bounded";
    return;
  }
  a.verdict = Verdict::unknown;
  a.limit = x.km ? (x.km->limit != Limit::none ? x.km->limit : x.graph_limit()) : x.graph_limit();
  a.detail = "the state space did not close within the limits";
  const std::optional<PlaceId> over = x.g.overflow ? x.g.overflow
                                      : x.km       ? x.km->overflow
                                                   : std::nullopt;
  if (over) {
    a.limit = Limit::overflow;
    a.detail = "place \"" + net.place(*over).name + "\" would hold more than 4294967295 tokens " +
               "(token counts are 32 bits; the search stopped there)";
  }
}

void decide_resources(Context& x, const std::vector<std::uint32_t>& first_over) {
  Answer& a = x.rep.resources_safe;
  const Net& net = x.net;
  std::vector<PlaceId> res;
  for (PlaceId p = 0; p < net.place_count(); ++p) {
    if (net.place(p).resource) res.push_back(p);
  }
  if (res.empty()) {
    a.verdict = Verdict::not_applicable;
    a.detail = "no place is marked as a resource";
    return;
  }
  std::uint32_t best = UINT32_MAX;
  PlaceId worst = 0;
  for (PlaceId p : res) {
    if (first_over[p] < best) {
      best = first_over[p];
      worst = p;
    }
  }
  if (best != UINT32_MAX) {
    a.verdict = Verdict::violated;
    a.method = x.graph_method();
    a.detail = "resource \"" + net.place(worst).name + "\" holds more than one token";
    witness(x, a, best);
    return;
  }
  std::string how;
  bool all = true;
  for (PlaceId p : res) {
    const PlaceBound& b = x.rep.bounds[p];
    if (b.bound && *b.bound <= 1) {
      if (how.find(b.method) == std::string::npos) how += (how.empty() ? "" : ", ") + b.method;
    } else if (x.invariant_bound[p] && *x.invariant_bound[p] <= 1) {
      if (how.find("P-invariant") == std::string::npos)
        how += (how.empty() ? "" : ", ") + std::string("P-invariant");
    } else {
      all = false;
    }
  }
  if (all) {
    a.verdict = Verdict::holds;
    a.method = how;
    a.detail = "every resource place holds at most one token in every reachable marking";
    return;
  }
  a.verdict = Verdict::unknown;
  a.limit = x.graph_limit();
  a.detail = "no resource was seen above one token, but the state space did not close";
}

// Tarjan's algorithm without recursion; returns the component of each state, numbered so that
// every edge goes to a component with the same or a smaller number.
std::vector<std::uint32_t> components(const StateGraph& g, std::uint32_t& count) {
  const std::size_t n = g.size();
  constexpr std::uint32_t kNone = UINT32_MAX;
  std::vector<std::uint32_t> index(n, kNone);
  std::vector<std::uint32_t> low(n, 0);
  std::vector<std::uint32_t> comp(n, kNone);
  std::vector<std::uint32_t> stack;
  std::vector<std::pair<std::uint32_t, std::uint64_t>> calls;
  std::uint32_t next = 0;
  count = 0;
  for (std::uint32_t root = 0; root < n; ++root) {
    if (index[root] != kNone) continue;
    calls.emplace_back(root, g.edge_begin[root]);
    index[root] = low[root] = next++;
    stack.push_back(root);
    while (!calls.empty()) {
      auto& [v, e] = calls.back();
      if (e < g.edge_begin[v + 1]) {
        const std::uint32_t w = g.edge_to[e++];
        if (index[w] == kNone) {
          index[w] = low[w] = next++;
          stack.push_back(w);
          calls.emplace_back(w, g.edge_begin[w]);
        } else if (comp[w] == kNone) {
          low[v] = std::min(low[v], index[w]);
        }
        continue;
      }
      const std::uint32_t done = v;
      calls.pop_back();
      if (!calls.empty()) low[calls.back().first] = std::min(low[calls.back().first], low[done]);
      if (low[done] == index[done]) {
        for (;;) {
          const std::uint32_t w = stack.back();
          stack.pop_back();
          comp[w] = count;
          if (w == done) break;
        }
        ++count;
      }
    }
  }
  return comp;
}

void decide_liveness(Context& x) {
  const Net& net = x.net;
  const std::size_t nt = net.transition_count();
  const StateGraph& g = x.g;
  std::vector<char> fired(nt, 0);
  for (std::uint64_t e = 0; e < g.edge_begin[g.expanded]; ++e) {
    fired[x.c.actions[g.edge_action[e]].transition] = 1;
  }
  if (x.sym != nullptr && g.symmetric) {
    // An action that fires in a representative fires, permuted, in every marking of its orbit.
    std::vector<char> orbit_fired(net.place_count() + x.c.actions.size(), 0);
    for (std::uint64_t e = 0; e < g.edge_begin[g.expanded]; ++e) {
      orbit_fired[x.sym->action_orbit[g.edge_action[e]]] = 1;
    }
    for (std::size_t a = 0; a < x.c.actions.size(); ++a) {
      if (orbit_fired[x.sym->action_orbit[a]]) fired[x.c.actions[a].transition] = 1;
    }
  }
  const bool exact = x.full();
  const bool dead_exact = x.full_or_symmetric();
  std::vector<std::uint32_t> not_live_at(nt, UINT32_MAX);  // a state from which t never fires

  if (exact) {
    std::uint32_t ncomp = 0;
    const std::vector<std::uint32_t> comp = components(g, ncomp);
    const std::size_t words = (nt + 63) / 64;
    // reach[c]: transitions that can still fire from component c. Components are numbered
    // sinks first, so successors are final before their predecessors.
    if (std::uint64_t{ncomp} * words * 8 <= x.opt.max_memory_bytes) {
      std::vector<std::uint64_t> reach(std::size_t{ncomp} * words, 0);
      std::vector<std::vector<std::uint32_t>> members(ncomp);
      for (std::uint32_t s = 0; s < g.size(); ++s) members[comp[s]].push_back(s);
      for (std::uint32_t k = 0; k < ncomp; ++k) {
        std::uint64_t* rk = reach.data() + std::size_t{k} * words;
        for (std::uint32_t s : members[k]) {
          for (std::uint64_t e = g.edge_begin[s]; e < g.edge_begin[s + 1]; ++e) {
            const std::uint32_t t = x.c.actions[g.edge_action[e]].transition;
            rk[t >> 6] |= std::uint64_t{1} << (t & 63);
            const std::uint32_t ck = comp[g.edge_to[e]];
            if (ck != k) {
              const std::uint64_t* rc = reach.data() + std::size_t{ck} * words;
              for (std::size_t w = 0; w < words; ++w) rk[w] |= rc[w];
            }
          }
        }
      }
      for (std::uint32_t s = 0; s < g.size(); ++s) {
        const std::uint64_t* rs = reach.data() + std::size_t{comp[s]} * words;
        for (TransitionId t = 0; t < nt; ++t) {
          if (not_live_at[t] == UINT32_MAX && ((rs[t >> 6] >> (t & 63)) & 1) == 0) {
            not_live_at[t] = s;
          }
        }
      }
    } else {
      // Too many components to keep a set each: decide from the bottom components alone.
      std::vector<char> bottom(ncomp, 1);
      for (std::uint32_t s = 0; s < g.size(); ++s) {
        for (std::uint64_t e = g.edge_begin[s]; e < g.edge_begin[s + 1]; ++e) {
          if (comp[g.edge_to[e]] != comp[s]) bottom[comp[s]] = 0;
        }
      }
      std::vector<std::vector<char>> has(ncomp);
      for (std::uint32_t s = 0; s < g.size(); ++s) {
        if (!bottom[comp[s]]) continue;
        auto& h = has[comp[s]];
        if (h.empty()) h.assign(nt, 0);
        for (std::uint64_t e = g.edge_begin[s]; e < g.edge_begin[s + 1]; ++e) {
          h[x.c.actions[g.edge_action[e]].transition] = 1;
        }
      }
      for (std::uint32_t s = 0; s < g.size(); ++s) {
        if (!bottom[comp[s]]) continue;
        const auto& h = has[comp[s]];
        for (TransitionId t = 0; t < nt; ++t) {
          if (not_live_at[t] == UINT32_MAX && (h.empty() || !h[t])) not_live_at[t] = s;
        }
      }
    }
  }

  const StructureReport& st = x.rep.structure;
  const bool commoner_applies = st.ordinary && st.free_choice;
  const bool km_dead_ok = x.km && x.km->complete && !x.c.has_inhibitors && !x.c.has_capacities;
  for (TransitionId t = 0; t < nt; ++t) {
    TransitionStatus& ts = x.rep.transitions[t];
    if (fired[t]) {
      ts.dead = Verdict::violated;
    } else if (dead_exact) {
      ts.dead = Verdict::holds;
    } else if (km_dead_ok) {
      bool ever = false;
      for (std::size_t a = 0; a < x.c.actions.size(); ++a) {
        if (x.c.actions[a].transition == t && x.km->enabled_somewhere[a]) ever = true;
      }
      ts.dead = ever ? Verdict::unknown : Verdict::holds;
    }
    if (exact) {
      ts.live = not_live_at[t] == UINT32_MAX ? Verdict::holds : Verdict::violated;
    } else if (ts.dead == Verdict::holds) {
      ts.live = Verdict::violated;
    } else if (commoner_applies && st.commoner == Verdict::holds) {
      ts.live = Verdict::holds;
    }
    if (ts.dead == Verdict::holds) x.rep.dead_transitions.push_back(ts.name);
  }

  // Dead transitions.
  {
    Answer& a = x.rep.no_dead_transitions;
    if (!x.rep.dead_transitions.empty()) {
      a.verdict = Verdict::violated;
      a.method = dead_exact ? x.graph_method() : kTree;
      a.detail = "never fire: " + seq_text(x.rep.dead_transitions);
    } else if (std::all_of(x.rep.transitions.begin(), x.rep.transitions.end(),
                           [](const TransitionStatus& s) { return s.dead == Verdict::violated; })) {
      a.verdict = Verdict::holds;
      a.method = x.graph_method();
      a.detail = "every transition fires in some reachable marking";
    } else if (commoner_applies && st.commoner == Verdict::holds) {
      a.verdict = Verdict::holds;
      a.method = "Commoner's theorem (free-choice net)";
      a.detail = "the net is live, so no transition is dead";
    } else {
      a.verdict = Verdict::unknown;
      a.limit = x.graph_limit();
      a.detail = "some transitions were not seen firing before the search stopped";
    }
  }
  // Liveness.
  {
    Answer& a = x.rep.live;
    if (exact) {
      a.method = kGraph;
      for (TransitionId t = 0; t < nt; ++t) {
        if (not_live_at[t] == UINT32_MAX) continue;
        a.verdict = Verdict::violated;
        a.detail =
            "transition \"" + net.transition(t).name + "\" can never fire again after the sequence";
        witness(x, a, not_live_at[t]);
        return;
      }
      a.verdict = Verdict::holds;
      a.detail = "from every reachable marking every transition can fire again";
      return;
    }
    if (commoner_applies && st.commoner != Verdict::unknown) {
      a.method = "Commoner's theorem (free-choice net)";
      a.verdict = st.commoner;
      a.detail = st.commoner == Verdict::holds ? "every siphon contains an initially marked trap"
                                               : "a siphon without a marked trap can be emptied";
      return;
    }
    if (!x.rep.dead_transitions.empty()) {
      a.verdict = Verdict::violated;
      a.method = kTree;
      a.detail = "transition \"" + x.rep.dead_transitions.front() + "\" is dead";
      return;
    }
    a.verdict = Verdict::unknown;
    a.limit = x.graph_limit();
    a.detail = g.reduced || g.symmetric
                   ? "liveness is not preserved by the reduction; analyse without it"
                   : "liveness needs the complete reachability graph";
  }
}

void decide_final(Context& x, const std::vector<char>& is_final) {
  Answer& a = x.rep.final_reachable;
  const StateGraph& g = x.g;
  if (x.opt.final_markings.empty()) {
    a.verdict = Verdict::not_applicable;
    a.detail = "no final marking declared";
    return;
  }
  if (!x.full()) {
    a.verdict = Verdict::unknown;
    a.limit = x.graph_limit();
    a.detail = g.complete ? "not preserved by the reduction; analyse without it"
                          : "needs the complete reachability graph";
    return;
  }
  a.method = kGraph;
  const std::size_t n = g.size();
  // Backwards from the final states over reversed edges.
  std::vector<std::uint64_t> rbegin(n + 1, 0);
  for (std::uint64_t e = 0; e < g.edges(); ++e) ++rbegin[g.edge_to[e] + 1];
  for (std::size_t i = 0; i < n; ++i) rbegin[i + 1] += rbegin[i];
  std::vector<std::uint32_t> rfrom(g.edges());
  {
    std::vector<std::uint64_t> fill(rbegin.begin(), rbegin.end() - 1);
    for (std::uint32_t s = 0; s < n; ++s) {
      for (std::uint64_t e = g.edge_begin[s]; e < g.edge_begin[s + 1]; ++e) {
        rfrom[fill[g.edge_to[e]]++] = s;
      }
    }
  }
  std::vector<char> ok(n, 0);
  std::vector<std::uint32_t> queue;
  for (std::uint32_t s = 0; s < n; ++s) {
    if (is_final[s]) {
      ok[s] = 1;
      queue.push_back(s);
    }
  }
  for (std::size_t i = 0; i < queue.size(); ++i) {
    const std::uint32_t s = queue[i];
    for (std::uint64_t e = rbegin[s]; e < rbegin[s + 1]; ++e) {
      if (!ok[rfrom[e]]) {
        ok[rfrom[e]] = 1;
        queue.push_back(rfrom[e]);
      }
    }
  }
  for (std::uint32_t s = 0; s < n; ++s) {
    if (ok[s]) continue;
    a.verdict = Verdict::violated;
    a.detail = queue.empty() ? "no final marking is reachable"
                             : "no final marking is reachable after the sequence";
    witness(x, a, s);
    return;
  }
  a.verdict = Verdict::holds;
  a.detail = "a final marking is reachable from every reachable marking";
}

}  // namespace

// The net with the arcs from input places left out: an input's transitions may fire whenever
// the rest of their inputs allow, as if its event had come.
Net detail::without_input_arcs(const Net& net, const std::vector<Input>& inputs) {
  std::vector<char> input_place(net.place_count(), 0);
  for (const Input& i : inputs) {
    if (i.place && *i.place < net.place_count()) input_place[*i.place] = 1;
  }
  Net open;
  for (PlaceId p = 0; p < net.place_count(); ++p) open.add_place(net.place(p));
  for (TransitionId t = 0; t < net.transition_count(); ++t) {
    Transition tr = net.transition(t);
    std::erase_if(tr.in, [&](const Arc& a) { return input_place[a.place] != 0; });
    open.add_transition(std::move(tr));
  }
  return open;
}

namespace {

void decide_inputs(const Net& net, const AnalysisOptions& opt, const StateGraph& g,
                   const std::vector<char>& is_final, Context& x) {
  Answer& a = x.rep.waits_for_inputs;
  if (opt.inputs.empty()) {
    a.verdict = Verdict::not_applicable;
    a.detail = "no transition waits for a device event";
    return;
  }
  std::vector<int> input_of(net.transition_count(), -1);
  for (std::size_t i = 0; i < opt.inputs.size(); ++i) {
    for (TransitionId t : opt.inputs[i].transitions) {
      if (t < net.transition_count()) input_of[t] = static_cast<int>(i);
    }
  }
  if (g.reduced) {
    a.verdict = Verdict::unknown;
    a.limit = Limit::reduction;
    a.detail = "the reduced graph does not keep every enabled transition";
    return;
  }
  for (std::uint32_t s = 0; s < g.expanded; ++s) {
    const auto b = g.edge_begin[s], e = g.edge_begin[s + 1];
    if (b == e || is_final[s]) continue;
    std::vector<std::string> waiting;
    bool only_inputs = true;
    for (auto k = b; k < e && only_inputs; ++k) {
      const TransitionId t = x.c.actions[g.edge_action[k]].transition;
      if (input_of[t] < 0) {
        only_inputs = false;
      } else {
        const std::string w =
            "\"" + net.transition(t).name + "\" waits for " + opt.inputs[input_of[t]].name;
        if (std::find(waiting.begin(), waiting.end(), w) == waiting.end()) waiting.push_back(w);
      }
    }
    if (!only_inputs) continue;
    a.verdict = Verdict::violated;
    a.method = x.graph_method();
    a.detail = "only transitions that wait for device events are enabled (";
    for (std::size_t i = 0; i < waiting.size(); ++i) a.detail += (i ? "; " : "") + waiting[i];
    a.detail += "), which the supervisor does not control: if they never come the run stops here";
    witness(x, a, s);
    return;
  }
  if (g.complete) {
    a.verdict = Verdict::holds;
    a.method = x.graph_method();
    a.detail = "no reachable marking waits only for a device event";
  } else {
    a.verdict = Verdict::unknown;
    a.limit = x.graph_limit();
    a.detail = "no explored marking waits only for a device event, but the search did not close";
  }
}

}  // namespace

namespace {

AnalysisReport analyze_soundness(const Net& net, const AnalysisOptions& opt) {
  if (std::any_of(opt.inputs.begin(), opt.inputs.end(),
                  [](const Input& i) { return i.place.has_value(); })) {
    for (const Input& i : opt.inputs) {
      if (i.place && *i.place >= net.place_count()) {
        throw NetError("input " + i.name + ": unknown place id " + std::to_string(*i.place));
      }
    }
    AnalysisOptions o = opt;
    for (Input& i : o.inputs) i.place.reset();
    AnalysisReport rep = analyze_soundness(detail::without_input_arcs(net, opt.inputs), o);
    // Arrivals are kept: a device that sends its event more often than the net consumes it
    // fills the place without end, and nothing in the net can stop it.
    std::string grows;
    for (const Input& i : opt.inputs) {
      if (!i.place) continue;
      PlaceBound& b = rep.bounds[*i.place];
      b.unbounded = true;
      b.bound.reset();
      b.exact = false;
      b.method = "uncontrolled input";
      grows += std::string(grows.empty() ? "" : "; ") + "place " + net.place(*i.place).name +
               " keeps " + i.name +
               " until a transition waiting for it consumes it, and grows without bound if it "
               "comes more often";
    }
    Answer& a = rep.bounded;
    if (a.verdict != Verdict::violated) {
      a = Answer{};
      a.verdict = Verdict::violated;
      a.method = "uncontrolled input";
      a.detail = grows + " (the drop or fault rule bounds it)";
    } else {
      a.detail += "; also " + grows;
    }
    return rep;
  }
  AnalysisReport rep;
  detail::Budget budget(opt);
  const CompiledNet c = detail::compile(net, budget);
  rep.bounds.resize(net.place_count());
  for (PlaceId p = 0; p < net.place_count(); ++p) rep.bounds[p].place = net.place(p).name;
  rep.transitions.resize(net.transition_count());
  for (TransitionId t = 0; t < net.transition_count(); ++t) {
    rep.transitions[t].name = net.transition(t).name;
  }
  for (const PartialMarking& f : opt.final_markings) {
    for (const auto& [p, k] : f.tokens) {
      if (p >= net.place_count()) {
        throw NetError("final marking: unknown place id " + std::to_string(p));
      }
    }
  }

  if (c.cut_short()) {
    // Not even the net's actions fit the limits: nothing is decided, and each answer says why.
    for (Answer* a : {&rep.bounded, &rep.deadlock_free, &rep.final_reachable, &rep.live,
                      &rep.no_dead_transitions, &rep.resources_safe}) {
      a->verdict = Verdict::unknown;
      a->limit = c.limit;
      a->detail = "the analysis stopped while compiling the net (" +
                  std::to_string(net.place_count()) + " places, " +
                  std::to_string(net.transition_count()) + " transitions)";
    }
    rep.state_space.limit = c.limit;
    rep.structure.limit = c.limit;
    rep.seconds = budget.elapsed();
    return rep;
  }

  // The structure first: it is cheap and its invariants bound places the search cannot reach.
  detail::structure_cheap(c, budget, rep.structure);
  std::vector<std::optional<Tokens>> inv_bound(net.place_count());
  for (const Invariant& inv : rep.structure.p_invariants) {
    for (const auto& [name, w] : inv.weights) {
      const PlaceId p = *net.find_place(name);
      const std::int64_t b = inv.tokens / w;
      if (b <= std::int64_t{UINT32_MAX} && (!inv_bound[p] || b < *inv_bound[p])) {
        inv_bound[p] = static_cast<Tokens>(b);
      }
    }
  }

  const double t0 = budget.elapsed();
  detail::Symmetries sym;
  if (opt.symmetry) sym = detail::find_symmetries(c, opt.final_markings);
  StateGraph g = detail::explore(c, budget, opt.reduction, nullptr, opt.symmetry ? &sym : nullptr);
  if (g.symmetric) {
    // Representatives stand for their whole orbit: a place is as full as any place it can be
    // permuted onto.
    std::vector<Tokens> orbit_max(net.place_count() + c.actions.size(), 0);
    for (PlaceId p = 0; p < net.place_count(); ++p) {
      orbit_max[sym.place_orbit[p]] = std::max(orbit_max[sym.place_orbit[p]], g.max_tokens[p]);
    }
    for (PlaceId p = 0; p < net.place_count(); ++p) g.max_tokens[p] = orbit_max[sym.place_orbit[p]];
  }
  rep.state_space.built = true;
  rep.state_space.states = g.size();
  rep.state_space.edges = g.edges();
  rep.state_space.complete = g.complete;
  rep.state_space.reduced = g.reduced;
  rep.state_space.symmetric = g.symmetric;
  rep.state_space.symmetries = sym.generators.size();
  rep.state_space.limit = g.limit;
  rep.state_space.seconds = budget.elapsed() - t0;
  rep.state_space.memory_bytes = g.peak_bytes;

  // The coverability tree before the costly structure: it is the cheaper of the two.
  std::optional<CoverabilityResult> km;
  if (opt.coverability && (!g.complete || g.reduced) && !budget.cancelled()) {
    const double t1 = budget.elapsed();
    km = detail::coverability(c, budget);
    rep.coverability.built = true;
    rep.coverability.nodes = km->nodes;
    rep.coverability.complete = km->complete;
    rep.coverability.limit = km->limit;
    rep.coverability.seconds = budget.elapsed() - t1;
  }
  // The costly structure, now that the graph says whether it is needed.
  if (g.complete && !g.reduced && !g.symmetric) {
    budget.phase_deadline(
        std::max(opt.structure_min_seconds, opt.structure_time_factor * rep.state_space.seconds));
  }
  detail::structure_costly(c, budget, rep.structure);
  budget.end_phase_deadline();

  Context x{net, c, opt, budget, rep, g, &sym, std::move(km), std::move(inv_bound)};

  // One pass over the explored states for the marking-local questions.
  std::vector<std::uint32_t> first_over(net.place_count(), UINT32_MAX);
  std::vector<char> is_final(g.size(), 0);
  std::optional<std::uint32_t> first_deadlock;
  {
    Marking m(net.place_count());
    for (std::uint32_t s = 0; s < g.size(); ++s) {
      g.decode(s, m.data());
      for (PlaceId p = 0; p < m.size(); ++p) {
        if (m[p] > 1 && first_over[p] == UINT32_MAX) first_over[p] = s;
      }
      for (const auto& f : opt.final_markings) {
        if (f.matches(m)) is_final[s] = 1;
      }
      if (s < g.expanded && g.edge_begin[s] == g.edge_begin[s + 1] && !is_final[s] &&
          !first_deadlock) {
        first_deadlock = s;
      }
    }
  }

  decide_bounds(x);
  decide_resources(x, first_over);
  {
    Answer& a = rep.deadlock_free;
    const StructureReport& st = rep.structure;
    if (first_deadlock) {
      a.verdict = Verdict::violated;
      a.method = x.graph_method();
      a.detail = "no transition is enabled and the marking is not a final one";
      witness(x, a, *first_deadlock);
    } else if (g.complete) {
      a.verdict = Verdict::holds;
      a.method = x.graph_method();
      a.detail = opt.final_markings.empty() ? "every reachable marking enables a transition"
                                            : "every reachable dead marking is a final one";
    } else if (st.ordinary && st.commoner == Verdict::holds && net.transition_count() > 0) {
      // In a dead marking of an ordinary net the empty places form a non-empty siphon
      // (given at least one transition), which a marked trap would have kept marked.
      a.verdict = Verdict::holds;
      a.method = "siphon-trap condition (ordinary net)";
      a.detail = "every siphon contains an initially marked trap, so no siphon empties";
    } else {
      a.verdict = Verdict::unknown;
      a.limit = x.graph_limit();
      a.detail = "no deadlock among the explored markings, but the search did not close";
    }
  }
  decide_final(x, is_final);
  decide_liveness(x);
  decide_inputs(net, opt, g, is_final, x);
  rep.seconds = budget.elapsed();
  return rep;
}

}  // namespace

AnalysisReport analyze(const Net& net, const AnalysisOptions& opt) {
  if (opt.properties.empty()) return analyze_soundness(net, opt);
  const auto start = std::chrono::steady_clock::now();
  AnalysisOptions o = opt;
  o.properties.clear();
  AnalysisReport rep = analyze_soundness(net, o);
  std::vector<Formula> formulas;
  for (const NamedFormula& f : opt.properties) formulas.push_back(f.formula);
  // The properties get the time the soundness answers left, and at least a second.
  o.max_seconds = std::max(1.0, opt.max_seconds - rep.seconds);
  const auto answers = check_properties(net, formulas, o);
  for (std::size_t i = 0; i < formulas.size(); ++i) {
    rep.properties.push_back({opt.properties[i].name, formulas[i].to_string(net), answers[i].answer,
                              answers[i].witness});
  }
  rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return rep;
}

}  // namespace cellvisor::petri
