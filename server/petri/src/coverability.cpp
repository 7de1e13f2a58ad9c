// The Karp-Miller coverability tree. Acceleration to omega is sound only where more tokens can
// never disable anything, so places read by an inhibitor arc or a capacity are never
// accelerated; a net whose unboundedness lies there does not close and ends at a limit.
#include <algorithm>
#include <cstring>

#include "analysis_internal.hpp"

namespace cellvisor::petri::detail {

namespace {

// Tree markings are 64 bits wide: every count fits in 32, so omega is a value no count can
// take (a place that really holds 4294967295 tokens is not "unbounded").
using Count = std::uint64_t;
constexpr Count kOmega = ~Count{0};

std::uint64_t hash_marking(const Count* m, std::size_t n) {
  std::uint64_t h = 0x9e3779b97f4a7c15ull ^ n;
  for (std::size_t i = 0; i < n; ++i) {
    h ^= m[i] + 0x9e3779b97f4a7c15ull + (h << 6) + (h >> 2);
  }
  h ^= h >> 33;
  h *= 0xff51afd7ed558ccdull;
  h ^= h >> 33;
  return h;
}

}  // namespace

CoverabilityResult coverability(const CompiledNet& net, Budget& budget) {
  CoverabilityResult r;
  const std::size_t np = net.places;
  const std::size_t width = std::max<std::size_t>(np, 1);
  std::vector<Count> marks;
  std::vector<std::uint32_t> parent;
  std::vector<std::uint32_t> via;
  std::vector<std::uint32_t> slots(1024, 0);
  std::size_t used = 0;
  r.max_finite.assign(np, 0);
  r.omega.assign(np, 0);
  r.enabled_somewhere.assign(net.actions.size(), 0);
  bool witness = false;

  auto at = [&](std::uint32_t s) { return marks.data() + std::size_t{s} * width; };
  auto grow = [&] {
    std::vector<std::uint32_t> bigger(slots.size() * 2, 0);
    const std::size_t mask = bigger.size() - 1;
    for (std::uint32_t v : slots) {
      if (v == 0) continue;
      std::size_t i = hash_marking(at(v - 1), np) & mask;
      while (bigger[i] != 0) i = (i + 1) & mask;
      bigger[i] = v;
    }
    slots.swap(bigger);
  };
  // Appends m as a new node unless an identical node exists anywhere in the tree: such a node
  // would only repeat the subtree already built.
  auto insert = [&](const Count* m, std::uint32_t from, std::uint32_t action) -> bool {
    if ((used + 1) * 2 > slots.size()) grow();
    const std::size_t mask = slots.size() - 1;
    std::size_t i = hash_marking(m, np) & mask;
    for (; slots[i] != 0; i = (i + 1) & mask) {
      if (np == 0 || std::memcmp(at(slots[i] - 1), m, np * sizeof(Count)) == 0) return false;
    }
    const auto id = static_cast<std::uint32_t>(parent.size());
    marks.insert(marks.end(), m, m + width);
    parent.push_back(from);
    via.push_back(action);
    slots[i] = id + 1;
    ++used;
    for (std::size_t p = 0; p < np; ++p) {
      if (m[p] == kOmega) {
        r.omega[p] = 1;
      } else {
        r.max_finite[p] = std::max(r.max_finite[p], static_cast<Tokens>(m[p]));
      }
    }
    return true;
  };
  auto path = [&](std::uint32_t from_ancestor, std::uint32_t node) {
    std::vector<std::uint32_t> actions;
    while (node != from_ancestor) {
      actions.push_back(via[node]);
      node = parent[node];
    }
    std::reverse(actions.begin(), actions.end());
    return actions;
  };

  std::vector<Count> m0(width, 0);
  for (PlaceId p = 0; p < np; ++p) m0[p] = net.net->place(p).initial;
  insert(m0.data(), 0, 0);
  std::vector<Count> cur(width);
  std::vector<Count> next(width);
  std::vector<PlaceId> strict;
  for (std::uint32_t s = 0; s < parent.size(); ++s) {
    const std::size_t mem =
        marks.capacity() * sizeof(Count) + slots.capacity() * 4 + parent.capacity() * 8;
    budget.charge(net.actions.size());
    const Limit lim = budget.step("coverability", parent.size(), 0, mem);
    if (lim != Limit::none) {
      r.limit = lim;
      break;
    }
    if (width > 0) std::memcpy(cur.data(), at(s), width * sizeof(Count));
    for (std::uint32_t a = 0; a < net.actions.size(); ++a) {
      const Action& act = net.actions[a];
      if (!net.enabled(act, cur.data())) continue;
      r.enabled_somewhere[a] = 1;
      next = cur;
      for (const auto& [p, d] : act.delta) {
        if (next[p] == kOmega) continue;
        if (d < 0) {
          next[p] -= static_cast<Count>(-d);  // enabled: never below zero
        } else if (next[p] + static_cast<Count>(d) > kMaxTokens) {
          r.limit = Limit::overflow;
          r.overflow = p;
          break;
        } else {
          next[p] += static_cast<Count>(d);
        }
      }
      if (r.limit != Limit::none) break;
      // Accelerate against every ancestor the new marking strictly covers.
      for (std::uint32_t anc = s;; anc = parent[anc]) {
        const Count* ma = at(anc);
        bool covers = true;
        strict.clear();
        for (std::size_t p = 0; p < np && covers; ++p) {
          if (next[p] < ma[p]) {
            covers = false;
          } else if (next[p] > ma[p] && next[p] != kOmega) {
            strict.push_back(static_cast<PlaceId>(p));
          }
        }
        const bool safe = std::none_of(strict.begin(), strict.end(),
                                       [&](PlaceId p) { return net.upper_read[p] != 0; });
        if (covers && !strict.empty() && safe) {
          if (!witness) {
            witness = true;
            r.prefix = path(0, anc);
            r.pump = path(anc, s);
            r.pump.push_back(a);
            r.pumped_places = strict;
          }
          for (PlaceId p : strict) next[p] = kOmega;
        }
        if (anc == 0) break;
      }
      insert(next.data(), s, a);
    }
    if (r.limit != Limit::none) break;
  }
  r.nodes = parent.size();
  r.complete = r.limit == Limit::none;
  return r;
}

}  // namespace cellvisor::petri::detail
