#include <algorithm>
#include <cstring>
#include <optional>

#include "analysis_internal.hpp"

namespace cellvisor::petri::detail {

namespace {

void add_action(CompiledNet& c, const Action& a) {
  const auto id = static_cast<std::uint32_t>(c.actions.size());
  for (const Arc& x : a.in) c.consumers[x.place].push_back(id);
  for (const Arc& x : a.out) c.producers[x.place].push_back(id);
  for (const Arc& x : a.inhibit) {
    c.inhibited[x.place].push_back(id);
    c.upper_read[x.place] = 1;
    c.has_inhibitors = true;
  }
  for (const CapCheck& k : a.caps) {
    c.capped[k.place].push_back(id);
    c.upper_read[k.place] = 1;
  }
  for (const auto* arcs : {&a.in, &a.out, &a.inhibit}) {
    for (const Arc& x : *arcs) c.ordinary = c.ordinary && x.weight == 1;
  }
  c.actions.push_back(a);
}

// An occurrence of a transition: firing (or completing) it, or, for a task, failing it into
// fail_out (fail_route -1) or into one of its failure routes.
Action make_action(const Net& net, TransitionId id, bool fail, int fail_route = -1) {
  const Transition& t = net.transition(id);
  Action a;
  a.transition = id;
  a.fail = fail;
  a.fail_route = static_cast<std::int16_t>(fail ? fail_route : -1);
  a.name = !fail ? t.name
           : fail_route < 0
               ? t.name + " (fail)"
               : t.name + " (fail: " + t.fail_routes[std::size_t(fail_route)].code + ")";
  a.in = t.in;
  a.out = !fail ? t.out : fail_route >= 0 ? t.fail_routes[std::size_t(fail_route)].out : t.fail_out;
  a.inhibit = t.inhibit;
  // A failing task was started like any other, so it passed the same capacity check.
  for (const Arc& o : t.out) {
    const auto& cap = net.place(o.place).capacity;
    if (!cap) continue;
    Tokens in = 0;
    for (const Arc& i : t.in) {
      if (i.place == o.place) in = i.weight;
    }
    a.caps.push_back({o.place, in, o.weight, *cap});
  }
  // The effect by place, from the sparse arc lists (never a vector over all places: that
  // would make compiling O(places x transitions)).
  for (const Arc& x : a.in) a.delta.emplace_back(x.place, -std::int64_t{x.weight});
  for (const Arc& x : a.out) a.delta.emplace_back(x.place, std::int64_t{x.weight});
  std::sort(a.delta.begin(), a.delta.end());
  std::size_t k = 0;
  for (std::size_t i = 0; i < a.delta.size(); ++i) {
    if (k > 0 && a.delta[k - 1].first == a.delta[i].first) {
      a.delta[k - 1].second += a.delta[i].second;
    } else {
      a.delta[k++] = a.delta[i];
    }
  }
  a.delta.resize(k);
  std::erase_if(a.delta, [](const auto& pd) { return pd.second == 0; });
  return a;
}

void put_varint(std::vector<std::uint8_t>& out, Tokens v) {
  while (v >= 0x80) {
    out.push_back(static_cast<std::uint8_t>(v | 0x80));
    v >>= 7;
  }
  out.push_back(static_cast<std::uint8_t>(v));
}

std::uint64_t hash_bytes(const std::uint8_t* p, std::size_t n) {
  // FNV-1a over 8-byte words, then a final mix: fast and good enough for open addressing.
  std::uint64_t h = 0xcbf29ce484222325ull ^ n;
  std::size_t i = 0;
  for (; i + 8 <= n; i += 8) {
    std::uint64_t w;
    std::memcpy(&w, p + i, 8);
    h = (h ^ w) * 0x100000001b3ull;
    h ^= h >> 29;
  }
  for (; i < n; ++i) h = (h ^ p[i]) * 0x100000001b3ull;
  h ^= h >> 33;
  h *= 0xff51afd7ed558ccdull;
  h ^= h >> 33;
  return h;
}

// Open-addressing set of state numbers keyed by their encoded markings.
class StateTable {
 public:
  explicit StateTable(const StateGraph& g) : g_(g), slots_(1024, 0) {}

  // Returns the state with this encoding, or inserts `candidate` (already appended to the
  // graph's bytes) and returns it.
  std::uint32_t find_or_insert(const std::uint8_t* key, std::size_t n, std::uint32_t candidate) {
    if ((used_ + 1) * 2 > slots_.size()) grow();
    const std::uint64_t h = hash_bytes(key, n);
    std::size_t mask = slots_.size() - 1;
    for (std::size_t i = h & mask;; i = (i + 1) & mask) {
      const std::uint32_t s = slots_[i];
      if (s == 0) {
        slots_[i] = candidate + 1;
        ++used_;
        return candidate;
      }
      const std::uint32_t st = s - 1;
      const std::size_t len = g_.offset[st + 1] - g_.offset[st];
      // A net without places encodes every state in no bytes: nothing to compare (and
      // memcmp must not see the null data() of empty vectors).
      if (len == n && (n == 0 || std::memcmp(g_.bytes.data() + g_.offset[st], key, n) == 0))
        return st;
    }
  }
  std::size_t memory() const { return slots_.capacity() * sizeof(std::uint32_t); }

 private:
  void grow() {
    std::vector<std::uint32_t> old(slots_.size() * 2, 0);
    old.swap(slots_);
    const std::size_t mask = slots_.size() - 1;
    for (std::uint32_t s : old) {
      if (s == 0) continue;
      const std::uint32_t st = s - 1;
      const std::size_t len = g_.offset[st + 1] - g_.offset[st];
      std::size_t i = hash_bytes(g_.bytes.data() + g_.offset[st], len) & mask;
      while (slots_[i] != 0) i = (i + 1) & mask;
      slots_[i] = s;
    }
  }

  const StateGraph& g_;
  std::vector<std::uint32_t> slots_;
  std::size_t used_ = 0;
};

// Stubborn sets that keep every reachable deadlock (Valmari): an enabled member pulls in
// every action it could disable or be disabled by; a disabled member pulls in the actions that
// could remove one reason it is disabled.
class StubbornSets {
 public:
  explicit StubbornSets(const CompiledNet& net) : net_(net), stamp_(net.actions.size(), 0) {
    const std::size_t n = net.actions.size();
    interfere_.resize(n);
    for (std::uint32_t a = 0; a < n; ++a) {
      const Action& act = net.actions[a];
      auto& v = interfere_[a];
      for (const Arc& x : act.in) append(v, net.consumers[x.place]);
      for (const Arc& x : act.inhibit) append(v, net.producers[x.place]);
      for (const Arc& x : act.out) append(v, net.inhibited[x.place]);
      for (const CapCheck& k : act.caps) append(v, net.capped[k.place]);
      std::sort(v.begin(), v.end());
      v.erase(std::unique(v.begin(), v.end()), v.end());
    }
  }

  // Fills `out` with the enabled actions of a stubborn set at marking m; `enabled` are all
  // enabled actions there (non-empty).
  void choose(const Tokens* m, const std::vector<std::uint32_t>& enabled,
              std::vector<std::uint32_t>& out) {
    // A few seeds, keeping the set with the fewest enabled actions to follow.
    const std::size_t seeds = std::min<std::size_t>(enabled.size(), 3);
    best_.clear();
    for (std::size_t s = 0; s < seeds; ++s) {
      closure(m, enabled[s * enabled.size() / seeds], trial_);
      if (s == 0 || trial_.size() < best_.size()) best_.swap(trial_);
      if (best_.size() == 1) break;
    }
    out = best_;
  }

  // The enabled actions of the stubborn set that holds every action of `seeds` (an up-set of a
  // goal); empty when none of it can become enabled, and then no goal marking can be reached.
  void choose_containing(const Tokens* m, const std::vector<std::uint32_t>& seeds,
                         std::vector<std::uint32_t>& out) {
    closure(m, seeds, out);
  }

 private:
  static void append(std::vector<std::uint32_t>& v, const std::vector<std::uint32_t>& w) {
    v.insert(v.end(), w.begin(), w.end());
  }

  void closure(const Tokens* m, std::uint32_t seed, std::vector<std::uint32_t>& enabled_out) {
    one_[0] = seed;
    closure(m, one_, enabled_out);
  }

  void closure(const Tokens* m, const std::vector<std::uint32_t>& seeds,
               std::vector<std::uint32_t>& enabled_out) {
    if (++epoch_ == 0) {
      std::fill(stamp_.begin(), stamp_.end(), 0);
      epoch_ = 1;
    }
    enabled_out.clear();
    work_.clear();
    for (std::uint32_t seed : seeds) push(seed);
    while (!work_.empty()) {
      const std::uint32_t a = work_.back();
      work_.pop_back();
      const Action& act = net_.actions[a];
      if (net_.enabled(act, m)) {
        enabled_out.push_back(a);
        for (std::uint32_t b : interfere_[a]) push(b);
        continue;
      }
      // One reason it is disabled, and the actions that could take that reason away; the
      // reason with the fewest such actions keeps the set small.
      const std::vector<std::uint32_t>* fix = nullptr;
      auto consider = [&](const std::vector<std::uint32_t>& v) {
        if (fix == nullptr || v.size() < fix->size()) fix = &v;
      };
      for (const Arc& x : act.in) {
        if (m[x.place] < x.weight) consider(net_.producers[x.place]);
      }
      for (const Arc& x : act.inhibit) {
        if (m[x.place] >= x.weight) consider(net_.consumers[x.place]);
      }
      for (const CapCheck& c : act.caps) {
        if (std::uint64_t{m[c.place]} + c.out > std::uint64_t{c.capacity} + c.in) {
          consider(net_.consumers[c.place]);
        }
      }
      if (fix != nullptr) {
        for (std::uint32_t b : *fix) push(b);
      }
    }
    std::sort(enabled_out.begin(), enabled_out.end());
  }

  void push(std::uint32_t b) {
    if (stamp_[b] == epoch_) return;
    stamp_[b] = epoch_;
    work_.push_back(b);
  }

  const CompiledNet& net_;
  std::vector<std::vector<std::uint32_t>> interfere_;
  std::vector<std::uint32_t> stamp_;
  std::uint32_t epoch_ = 0;
  std::vector<std::uint32_t> work_;
  std::vector<std::uint32_t> trial_;
  std::vector<std::uint32_t> best_;
  std::vector<std::uint32_t> one_ = std::vector<std::uint32_t>(1);
};

}  // namespace

CompiledNet compile(const Net& net, Budget& budget) {
  CompiledNet c;
  c.net = &net;
  c.places = net.place_count();
  // What the per-place lists cost before any action is added; then each action's share.
  std::size_t bytes = c.places * (4 * sizeof(std::vector<std::uint32_t>) + 1);
  if (const Limit lim = budget.memory(bytes); lim != Limit::none) {
    c.limit = lim;
    return c;
  }
  c.consumers.resize(c.places);
  c.producers.resize(c.places);
  c.inhibited.resize(c.places);
  c.capped.resize(c.places);
  c.upper_read.assign(c.places, 0);
  for (PlaceId p = 0; p < c.places; ++p)
    c.has_capacities = c.has_capacities || net.place(p).capacity;
  for (TransitionId t = 0; t < net.transition_count(); ++t) {
    const Transition& tr = net.transition(t);
    std::size_t arcs = tr.in.size() + tr.out.size() + tr.inhibit.size() + tr.fail_out.size();
    for (const FailureRoute& r : tr.fail_routes)
      arcs += tr.in.size() + tr.inhibit.size() + r.out.size();
    bytes += 2 * sizeof(Action) + tr.name.size() + 64 * 2 + arcs * (sizeof(Arc) + 16 + 8) * 2;
    budget.charge(arcs + 1);
    Limit lim = budget.memory(bytes);
    if (lim == Limit::none) lim = budget.tick("compile", t);
    if (lim != Limit::none) {
      c.limit = lim;
      return c;
    }
    add_action(c, make_action(net, t, false));
    if (tr.task && !tr.fail_out.empty()) add_action(c, make_action(net, t, true));
    if (tr.task)
      for (std::size_t r = 0; r < tr.fail_routes.size(); ++r)
        add_action(c, make_action(net, t, true, int(r)));
  }
  for (std::uint32_t a = 0; a < c.actions.size(); ++a) {
    if (c.actions[a].in.empty()) c.sourceless.push_back(a);
  }
  return c;
}

void CompiledNet::enabled_actions(const Tokens* m, std::vector<std::uint32_t>& out,
                                  std::vector<std::uint32_t>& stamp, std::uint32_t& epoch) const {
  out.clear();
  if (stamp.size() != actions.size()) {
    stamp.assign(actions.size(), 0);
    epoch = 0;
  }
  if (++epoch == 0) {
    std::fill(stamp.begin(), stamp.end(), 0);
    epoch = 1;
  }
  auto consider = [&](std::uint32_t a) {
    if (stamp[a] == epoch) return;
    stamp[a] = epoch;
    if (enabled(actions[a], m)) out.push_back(a);
  };
  for (std::uint32_t a : sourceless) consider(a);
  for (std::size_t p = 0; p < places; ++p) {
    if (m[p] == 0) continue;
    for (std::uint32_t a : consumers[p]) consider(a);
  }
  std::sort(out.begin(), out.end());
}

Limit Budget::step(std::string_view phase, std::size_t states, std::size_t edges,
                   std::size_t bytes) {
  if (cancelled_) return Limit::cancelled;
  if (states > options_.max_states) return Limit::states;
  if (bytes > options_.max_memory_bytes) return Limit::memory;
  return tick(phase, states, edges);
}

Limit Budget::tick(std::string_view phase, std::size_t states, std::size_t edges) {
  if (cancelled_) return Limit::cancelled;
  if (out_of_time_ || phase_out_of_time_) return Limit::seconds;
  if ((++calls_ & 255) == 0 || work_ >= (std::size_t{1} << 16)) {
    work_ = 0;
    const double now = elapsed();
    if (now > options_.max_seconds) {
      out_of_time_ = true;
      return Limit::seconds;
    }
    if (phase_deadline_ >= 0 && now > phase_deadline_) {
      phase_out_of_time_ = true;
      return Limit::seconds;
    }
  }
  const std::size_t every = std::max<std::size_t>(1, options_.progress_every);
  if (phase != phase_) {
    phase_ = phase;
    reported_ = 0;
  }
  if (options_.progress && states >= reported_ + every) {
    reported_ = states;
    AnalysisProgress p;
    p.phase = phase;
    p.states = states;
    p.edges = edges;
    p.seconds = elapsed();
    if (!options_.progress(p)) {
      cancelled_ = true;
      return Limit::cancelled;
    }
  }
  return Limit::none;
}

void StateGraph::decode(std::uint32_t s, Tokens* out) const {
  const std::uint8_t* p = bytes.data() + offset[s];
  for (std::size_t i = 0; i < places; ++i) {
    Tokens v = 0;
    unsigned shift = 0;
    for (;;) {
      const std::uint8_t b = *p++;
      v |= static_cast<Tokens>(b & 0x7f) << shift;
      if ((b & 0x80) == 0) break;
      shift += 7;
    }
    out[i] = v;
  }
}

Marking StateGraph::marking(std::uint32_t s) const {
  Marking m(places);
  decode(s, m.data());
  return m;
}

std::vector<std::uint32_t> StateGraph::path_to(std::uint32_t s) const {
  std::vector<std::uint32_t> actions;
  while (s != 0) {
    actions.push_back(parent_action[s]);
    s = parent[s];
  }
  std::reverse(actions.begin(), actions.end());
  return actions;
}

std::size_t StateGraph::memory() const {
  return bytes.capacity() + offset.capacity() * 8 + parent.capacity() * 4 +
         parent_action.capacity() * 4 + edge_begin.capacity() * 8 + edge_to.capacity() * 4 +
         edge_action.capacity() * 4;
}

StateGraph explore(const CompiledNet& net, Budget& budget, bool reduced, const Marking* stop_at,
                   const Symmetries* symmetry, const Goal* goal) {
  StateGraph g;
  g.places = net.places;
  g.reduced = reduced;
  if (symmetry != nullptr && !symmetry->any()) symmetry = nullptr;
  g.symmetric = symmetry != nullptr;
  const std::size_t np = net.places;
  StateTable table(g);
  // Built only when it is used: its conflict lists can be large on a dense net.
  std::optional<StubbornSets> stubborn;
  if (reduced || goal != nullptr) stubborn.emplace(net);
  std::vector<std::uint32_t> up;
  std::vector<std::uint32_t> stamp;
  std::uint32_t epoch = 0;

  Marking cur(np);
  Marking next(np);
  std::vector<std::uint8_t> key;
  std::vector<std::uint32_t> enabled;
  std::vector<std::uint32_t> follow;

  auto encode = [&](const Marking& m) {
    key.clear();
    for (Tokens v : m) put_varint(key, v);
  };
  // Adds a marking (in `next`) reached from `from` by `action`; returns its state.
  auto add = [&](const Marking& m, std::uint32_t from, std::uint32_t action) {
    encode(m);
    const auto candidate = static_cast<std::uint32_t>(g.size());
    g.bytes.insert(g.bytes.end(), key.begin(), key.end());
    g.offset.push_back(g.bytes.size());
    const std::uint32_t s = table.find_or_insert(key.data(), key.size(), candidate);
    if (s != candidate) {
      g.bytes.resize(g.offset[candidate]);
      g.offset.pop_back();
      return s;
    }
    g.parent.push_back(from);
    g.parent_action.push_back(action);
    for (std::size_t i = 0; i < np; ++i) g.max_tokens[i] = std::max(g.max_tokens[i], m[i]);
    if (stop_at != nullptr && !g.target && m == *stop_at) g.target = s;
    return s;
  };

  g.max_tokens.assign(np, 0);
  {
    Marking m0 = net.net->initial_marking();
    if (symmetry != nullptr) symmetry->canonicalize(m0.data());
    add(m0, 0, 0);
  }
  std::size_t mem_peak = 0;
  for (std::uint32_t s = 0; s < g.size(); ++s) {
    if (g.target) break;
    const std::size_t mem = g.memory() + table.memory();
    mem_peak = std::max(mem_peak, mem);
    const Limit lim = budget.step("reachability", g.size(), g.edges(), mem);
    if (lim != Limit::none) {
      g.limit = lim;
      break;
    }
    g.decode(s, cur.data());
    net.enabled_actions(cur.data(), enabled, stamp, epoch);
    budget.charge(np + enabled.size());
    const std::vector<std::uint32_t>* succ = &enabled;
    if (goal != nullptr) {
      if (goal->holds(cur)) {
        g.target = s;
        break;
      }
      goal->up_set(cur, up);
      stubborn->choose_containing(cur.data(), up, follow);
      succ = &follow;
    } else if (reduced && enabled.size() > 1) {
      stubborn->choose(cur.data(), enabled, follow);
      succ = &follow;
    }
    for (std::uint32_t a : *succ) {
      next = cur;
      if (const auto over = net.fire(net.actions[a], next.data())) {
        g.limit = Limit::overflow;  // a token count beyond 32 bits: never wrapped
        g.overflow = over;
        break;
      }
      if (symmetry != nullptr) symmetry->canonicalize(next.data());
      const std::uint32_t t = add(next, s, a);
      g.edge_to.push_back(t);
      g.edge_action.push_back(a);
    }
    if (g.limit != Limit::none) break;
    g.edge_begin.push_back(g.edge_to.size());
    g.expanded = s + 1;
  }
  g.complete = g.limit == Limit::none && !g.target && g.expanded == g.size();
  g.peak_bytes = std::max(mem_peak, g.memory() + table.memory());
  return g;
}

}  // namespace cellvisor::petri::detail
