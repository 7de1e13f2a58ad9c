// Structural analysis: semi-positive P- and T-invariants by the Farkas algorithm with
// Martinez-Silva minimal-support pruning, minimal siphons and traps by a bounded branching
// search, free choice and Commoner's condition. Inhibitor arcs move no tokens, so they take
// no part in invariants, siphons or traps.
#include <algorithm>
#include <numeric>
#include <unordered_set>

#include "analysis_internal.hpp"

namespace cellvisor::petri::detail {

namespace {

using Bits = std::vector<std::uint64_t>;

Bits make_bits(std::size_t n) {
  return Bits((n + 63) / 64, 0);
}
void set_bit(Bits& b, std::size_t i) {
  b[i >> 6] |= std::uint64_t{1} << (i & 63);
}
bool test_bit(const Bits& b, std::size_t i) {
  return (b[i >> 6] >> (i & 63)) & 1;
}
bool subset_of(const Bits& a, const Bits& b) {
  for (std::size_t i = 0; i < a.size(); ++i) {
    if ((a[i] & ~b[i]) != 0) return false;
  }
  return true;
}

struct Row {
  std::vector<std::int64_t> value;  // the remaining columns of the matrix
  std::vector<std::int64_t> combo;  // the combination of original rows: the invariant
  Bits support;
};

std::int64_t gcd64(std::int64_t a, std::int64_t b) {
  a = a < 0 ? -a : a;
  b = b < 0 ? -b : b;
  while (b != 0) {
    const std::int64_t t = a % b;
    a = b;
    b = t;
  }
  return a;
}

// Minimal-support semi-positive solutions y >= 0 of y^T A = 0, with A given as rows x cols.
// Returns false if cut short (too many rows, or a coefficient too large for 64 bits).
bool farkas(const std::vector<std::vector<std::int64_t>>& a, std::size_t cols, std::size_t max_rows,
            Budget& budget, std::vector<std::vector<std::int64_t>>& out, Limit& limit) {
  const std::size_t n = a.size();
  std::vector<Row> rows;
  rows.reserve(n);
  for (std::size_t i = 0; i < n; ++i) {
    Row r;
    r.value = a[i];
    r.combo.assign(n, 0);
    r.combo[i] = 1;
    r.support = make_bits(n);
    set_bit(r.support, i);
    rows.push_back(std::move(r));
  }
  // Columns are eliminated cheapest first (fewest new rows): on real nets this keeps the
  // working set orders of magnitude smaller than the natural order.
  std::vector<char> done(cols, 0);
  for (std::size_t step = 0; step < cols; ++step) {
    std::size_t j = cols;
    std::int64_t best = 0;
    for (std::size_t k = 0; k < cols; ++k) {
      if (done[k]) continue;
      std::int64_t np = 0;
      std::int64_t nn = 0;
      for (const Row& r : rows) {
        np += r.value[k] > 0;
        nn += r.value[k] < 0;
      }
      const std::int64_t growth = np * nn - np - nn;
      if (j == cols || growth < best) {
        j = k;
        best = growth;
      }
    }
    done[j] = 1;
    std::vector<Row> next;
    std::vector<std::size_t> pos;
    std::vector<std::size_t> neg;
    for (std::size_t i = 0; i < rows.size(); ++i) {
      if (rows[i].value[j] > 0) {
        pos.push_back(i);
      } else if (rows[i].value[j] < 0) {
        neg.push_back(i);
      } else {
        next.push_back(rows[i]);
      }
    }
    for (std::size_t pi : pos) {
      for (std::size_t ni : neg) {
        const Row& rp = rows[pi];
        const Row& rn = rows[ni];
        Bits sup = rp.support;
        for (std::size_t k = 0; k < sup.size(); ++k) sup[k] |= rn.support[k];
        // A combination whose support holds another kept row's support is not minimal.
        bool dominated = false;
        for (const Row& kept : next) {
          if (subset_of(kept.support, sup)) {
            dominated = true;
            break;
          }
        }
        if (dominated) continue;
        const std::int64_t cp = -rn.value[j];
        const std::int64_t cn = rp.value[j];
        Row r;
        r.value.resize(cols);
        r.combo.resize(n);
        bool overflow = false;
        auto mix = [&](std::int64_t x, std::int64_t y) {
          std::int64_t u = 0;
          std::int64_t v = 0;
          std::int64_t w = 0;
          overflow = overflow || __builtin_mul_overflow(cp, x, &u) ||
                     __builtin_mul_overflow(cn, y, &v) || __builtin_add_overflow(u, v, &w);
          return w;
        };
        for (std::size_t k = 0; k < cols; ++k) r.value[k] = mix(rp.value[k], rn.value[k]);
        for (std::size_t k = 0; k < n; ++k) r.combo[k] = mix(rp.combo[k], rn.combo[k]);
        if (overflow) {
          limit = Limit::invariants;
          return false;
        }
        std::int64_t g = 0;
        for (std::int64_t x : r.value) g = gcd64(g, x);
        for (std::int64_t x : r.combo) g = gcd64(g, x);
        if (g > 1) {
          for (auto& x : r.value) x /= g;
          for (auto& x : r.combo) x /= g;
        }
        r.support = std::move(sup);
        // Drop kept rows that this one makes non-minimal.
        std::erase_if(next, [&](const Row& kept) {
          return subset_of(r.support, kept.support) && kept.support != r.support;
        });
        next.push_back(std::move(r));
        if (next.size() > max_rows) {
          limit = Limit::invariants;
          return false;
        }
        // The rows held are the memory of this phase; each combination cost a pass over them.
        budget.charge(next.size() + cols + n);
        Limit lim = budget.memory((next.size() + rows.size()) * ((cols + n) * 8 + sizeof(Row)));
        if (lim == Limit::none) lim = budget.tick("invariants", next.size());
        if (lim != Limit::none) {
          limit = lim;
          return false;
        }
      }
      const Limit lim = budget.tick("invariants", next.size());
      if (lim != Limit::none) {
        limit = lim;
        return false;
      }
    }
    rows = std::move(next);
  }
  for (Row& r : rows) out.push_back(std::move(r.combo));
  return true;
}

// Enumerates the minimal sets S with: for every place q in S and every action in `need`[q],
// that action's `pick` places meet S. Siphons: need = producers, pick = inputs. Traps: need =
// consumers, pick = outputs.
struct BitsHash {
  std::size_t operator()(const Bits& b) const {
    std::uint64_t h = 0x9e3779b97f4a7c15ull;
    for (std::uint64_t w : b) h = (h ^ w) * 0x100000001b3ull ^ (h >> 31);
    return static_cast<std::size_t>(h);
  }
};

class MinimalSets {
 public:
  MinimalSets(std::size_t places, const std::vector<std::vector<std::uint32_t>>& need,
              const std::vector<std::vector<PlaceId>>& pick, std::size_t max_steps, Budget& b)
      : n_(places), need_(need), pick_(pick), max_steps_(max_steps), budget_(b) {}

  bool run(std::vector<Bits>& out, Limit& limit) {
    // Each minimal set is searched for from its smallest place only, so a branch never adds
    // a place below its seed.
    for (std::size_t p = 0; p < n_ && ok_; ++p) {
      Bits s = make_bits(n_);
      set_bit(s, p);
      seed_ = static_cast<PlaceId>(p);
      search(s);
    }
    if (!ok_) {
      limit = limit_;
      return false;
    }
    // Keep the minimal ones only.
    for (std::size_t i = 0; i < found_.size(); ++i) {
      bool minimal = true;
      for (std::size_t j = 0; j < found_.size() && minimal; ++j) {
        if (i != j && subset_of(found_[j], found_[i]) && found_[j] != found_[i]) minimal = false;
      }
      if (minimal) out.push_back(found_[i]);
    }
    return true;
  }

 private:
  void search(const Bits& s) {
    if (!ok_) return;
    if (++steps_ > max_steps_) {
      ok_ = false;
      limit_ = Limit::siphons;
      return;
    }
    budget_.charge(found_.size() + n_ / 64 + 1);
    if ((steps_ & 63) == 0) {
      const Limit lim = budget_.tick("siphons", steps_);
      if (lim != Limit::none) {
        ok_ = false;
        limit_ = lim;
        return;
      }
    }
    if (!seen_.insert(s).second) return;
    for (const Bits& f : found_) {
      if (subset_of(f, s)) return;  // anything grown from here contains f: not minimal
    }
    for (std::size_t q = 0; q < n_; ++q) {
      if (!test_bit(s, q)) continue;
      for (std::uint32_t a : need_[q]) {
        const auto& choices = pick_[a];
        const bool met =
            std::any_of(choices.begin(), choices.end(), [&](PlaceId p) { return test_bit(s, p); });
        if (met) continue;
        for (PlaceId p : choices) {
          if (p < seed_) continue;
          Bits t = s;
          set_bit(t, p);
          search(t);
        }
        return;  // every set containing s must take one of the choices
      }
    }
    found_.push_back(s);
  }

  std::size_t n_;
  const std::vector<std::vector<std::uint32_t>>& need_;
  const std::vector<std::vector<PlaceId>>& pick_;
  std::size_t max_steps_;
  Budget& budget_;
  std::size_t steps_ = 0;
  bool ok_ = true;
  Limit limit_ = Limit::none;
  PlaceId seed_ = 0;
  std::unordered_set<Bits, BitsHash> seen_;
  std::vector<Bits> found_;
};

std::vector<std::string> place_names(const Net& net, const Bits& s) {
  std::vector<std::string> v;
  for (PlaceId p = 0; p < net.place_count(); ++p) {
    if (test_bit(s, p)) v.push_back(net.place(p).name);
  }
  return v;
}

}  // namespace

namespace {

// The incidence matrix, dense (places x actions), or empty when it would be too large: past
// this size its memory, not its arithmetic, would decide, so large nets are left to the
// state-space search.
std::vector<std::vector<std::int64_t>> incidence(const CompiledNet& net, Budget& budget,
                                                 Limit& limit) {
  const std::size_t np = net.places;
  const std::size_t na = net.actions.size();
  constexpr std::size_t kMaxDenseEntries = std::size_t{1} << 22;
  std::vector<std::vector<std::int64_t>> c;
  if ((np + na) * (np + na) > kMaxDenseEntries) {
    limit = Limit::memory;
    return c;
  }
  if (const Limit lim = budget.memory(np * na * 8 * 2); lim != Limit::none) {
    limit = lim;
    return c;
  }
  c.assign(np, std::vector<std::int64_t>(na, 0));
  for (std::size_t a = 0; a < na; ++a) {
    for (const auto& [p, d] : net.actions[a].delta) c[p][a] = d;
  }
  return c;
}

void note(StructureReport& out, Limit& phase, Limit lim) {
  phase = lim;
  if (lim != Limit::none && out.limit == Limit::none) out.limit = lim;
}

}  // namespace

void structure_cheap(const CompiledNet& net, Budget& budget, StructureReport& out) {
  const Net& n = *net.net;
  const std::size_t np = net.places;
  const std::size_t na = net.actions.size();
  const Marking m0 = n.initial_marking();
  out.ordinary = net.ordinary && !net.has_inhibitors && !net.has_capacities;
  {
    // Free choice (extended): actions sharing an input place have the same preset.
    bool fc = true;
    std::vector<std::vector<PlaceId>> pre(na);
    for (std::size_t a = 0; a < na; ++a) {
      for (const Arc& x : net.actions[a].in) pre[a].push_back(x.place);
      std::sort(pre[a].begin(), pre[a].end());
    }
    for (std::size_t p = 0; p < np && fc; ++p) {
      const auto& cs = net.consumers[p];
      for (std::size_t i = 1; i < cs.size() && fc; ++i) fc = pre[cs[i]] == pre[cs[0]];
    }
    out.free_choice = fc;
  }
  // P-invariants: y^T C = 0.
  Limit lim = Limit::none;
  const std::vector<std::vector<std::int64_t>> c = incidence(net, budget, lim);
  if (c.empty() && np > 0) {
    note(out, out.p_invariants_limit, lim);
    return;
  }
  std::vector<std::vector<std::int64_t>> ys;
  out.p_invariants_complete = farkas(c, na, budget.options().max_invariant_rows, budget, ys, lim);
  note(out, out.p_invariants_limit, lim);
  std::vector<char> covered(np, 0);
  for (const auto& y : ys) {
    Invariant inv;
    for (PlaceId p = 0; p < np; ++p) {
      if (y[p] == 0) continue;
      inv.weights.emplace_back(n.place(p).name, y[p]);
      inv.tokens += y[p] * std::int64_t{m0[p]};
      covered[p] = 1;
    }
    out.p_invariants.push_back(std::move(inv));
  }
  out.covered_by_p_invariants =
      std::all_of(covered.begin(), covered.end(), [](char x) { return x != 0; });
}

void structure_costly(const CompiledNet& net, Budget& budget, StructureReport& out) {
  const Net& n = *net.net;
  const std::size_t np = net.places;
  const std::size_t na = net.actions.size();
  const Marking m0 = n.initial_marking();
  // T-invariants: C x = 0, i.e. x^T C^T = 0.
  {
    Limit lim = Limit::none;
    std::vector<std::vector<std::int64_t>> ct;
    {
      const std::vector<std::vector<std::int64_t>> c = incidence(net, budget, lim);
      if (!c.empty() || np == 0) {
        ct.assign(na, std::vector<std::int64_t>(np, 0));
        for (std::size_t p = 0; p < np; ++p) {
          for (std::size_t a = 0; a < na; ++a) ct[a][p] = c[p][a];
        }
      }
    }
    if (lim == Limit::none) {
      std::vector<std::vector<std::int64_t>> xs;
      out.t_invariants_complete =
          farkas(ct, np, budget.options().max_invariant_rows, budget, xs, lim);
      for (const auto& x : xs) {
        Invariant inv;
        for (std::size_t a = 0; a < na; ++a) {
          if (x[a] != 0) inv.weights.emplace_back(net.actions[a].name, x[a]);
        }
        out.t_invariants.push_back(std::move(inv));
      }
    }
    note(out, out.t_invariants_limit, lim);
  }
  // Siphons and traps.
  std::vector<std::vector<PlaceId>> inputs(na);
  std::vector<std::vector<PlaceId>> outputs(na);
  for (std::size_t a = 0; a < na; ++a) {
    for (const Arc& x : net.actions[a].in) inputs[a].push_back(x.place);
    for (const Arc& x : net.actions[a].out) outputs[a].push_back(x.place);
  }
  std::vector<Bits> siphons;
  std::vector<Bits> traps;
  // The search remembers every set it visits and recurses once per added place: bound both.
  constexpr std::size_t kMaxSiphonPlaces = 4096;
  constexpr std::size_t kMaxSiphonBytes = std::size_t{64} << 20;
  const std::size_t per_step = ((np + 63) / 64) * 8 + 64;
  const std::size_t steps = std::min(budget.options().max_siphon_steps, kMaxSiphonBytes / per_step);
  if (np <= kMaxSiphonPlaces) {
    Limit lim = budget.memory(steps * per_step);
    if (lim == Limit::none) {
      MinimalSets ms(np, net.producers, inputs, steps, budget);
      out.siphons_complete = ms.run(siphons, lim);
    }
    note(out, out.siphons_limit, lim);
    lim = budget.memory(steps * per_step);
    if (lim == Limit::none) {
      MinimalSets mt(np, net.consumers, outputs, steps, budget);
      out.traps_complete = mt.run(traps, lim);
    }
    note(out, out.traps_limit, lim);
  } else {
    note(out, out.siphons_limit, Limit::siphons);
    note(out, out.traps_limit, Limit::siphons);
  }
  for (const Bits& s : siphons) out.siphons.push_back(place_names(n, s));
  for (const Bits& t : traps) out.traps.push_back(place_names(n, t));

  // Commoner: the largest trap inside each minimal siphon is initially marked.
  bool all_marked = true;
  for (const Bits& s : siphons) {
    Bits trap = s;
    for (bool changed = true; changed;) {
      changed = false;
      for (std::size_t q = 0; q < np; ++q) {
        if (!test_bit(trap, q)) continue;
        for (std::uint32_t a : net.consumers[q]) {
          const bool back = std::any_of(outputs[a].begin(), outputs[a].end(),
                                        [&](PlaceId p) { return test_bit(trap, p); });
          if (!back) {
            trap[q >> 6] &= ~(std::uint64_t{1} << (q & 63));
            changed = true;
            break;
          }
        }
      }
    }
    bool marked = false;
    for (std::size_t q = 0; q < np; ++q) marked = marked || (test_bit(trap, q) && m0[q] > 0);
    if (!marked) {
      all_marked = false;
      out.siphons_without_marked_trap.push_back(place_names(n, s));
    }
  }
  if (!all_marked) {
    out.commoner = Verdict::violated;
  } else if (out.siphons_complete) {
    out.commoner = Verdict::holds;
  } else {
    out.commoner = Verdict::unknown;
  }
}

}  // namespace cellvisor::petri::detail
