// Symmetries of the analysed net: permutations of places and actions that map every arc to an
// arc of the same kind and weight and keep initial tokens, capacities, resource flags and the
// final markings. Found by colour refinement and individualisation (without backtracking: an
// attempt that does not end in an automorphism is dropped, which only loses reduction).
// Markings are then replaced by a representative of their orbit, the lexicographically least
// one that greedy application of the generators reaches: any representative is sound, a
// canonical one merely merges more.
#include <algorithm>
#include <array>
#include <functional>
#include <map>
#include <numeric>

#include "analysis_internal.hpp"

namespace cellvisor::petri::detail {

namespace {

// Vertices 0..P-1 are places, P..P+A-1 actions. Edges carry a label (kind and weight).
struct Graph {
  std::size_t places = 0;
  std::size_t size = 0;
  std::vector<std::vector<std::pair<std::uint32_t, std::uint64_t>>> adj;  // (vertex, label)
};

Graph make_graph(const CompiledNet& net) {
  Graph g;
  g.places = net.places;
  g.size = net.places + net.actions.size();
  g.adj.resize(g.size);
  auto link = [&](PlaceId p, std::uint32_t a, std::uint64_t kind, Tokens w) {
    const std::uint32_t av = static_cast<std::uint32_t>(net.places + a);
    const std::uint64_t label = (kind << 32) | w;
    g.adj[p].emplace_back(av, label);
    g.adj[av].emplace_back(p, label);
  };
  for (std::uint32_t a = 0; a < net.actions.size(); ++a) {
    const Action& act = net.actions[a];
    for (const Arc& x : act.in) link(x.place, a, 1, x.weight);
    for (const Arc& x : act.out) link(x.place, a, 2, x.weight);
    for (const Arc& x : act.inhibit) link(x.place, a, 3, x.weight);
  }
  return g;
}

using Colouring = std::vector<std::uint32_t>;

// One round of refinement of several colourings at once, with shared colour names, so that
// colourings that stay alike get alike names. Returns false if nothing was split.
bool refine_round(const Graph& g, std::vector<Colouring*>& cs) {
  std::map<std::vector<std::uint64_t>, std::uint32_t> names;
  std::vector<Colouring> next(cs.size());
  bool split = false;
  for (std::size_t k = 0; k < cs.size(); ++k) {
    const Colouring& c = *cs[k];
    next[k].resize(g.size);
    for (std::size_t v = 0; v < g.size; ++v) {
      std::vector<std::pair<std::uint64_t, std::uint32_t>> around;
      around.reserve(g.adj[v].size());
      for (const auto& [w, label] : g.adj[v]) around.emplace_back(label, c[w]);
      std::sort(around.begin(), around.end());
      std::vector<std::uint64_t> sig;
      sig.reserve(1 + 2 * around.size());
      sig.push_back(c[v]);
      for (const auto& [label, colour] : around) {
        sig.push_back(label);
        sig.push_back(colour);
      }
      const auto it = names.emplace(std::move(sig), static_cast<std::uint32_t>(names.size())).first;
      next[k][v] = it->second;
    }
  }
  for (std::size_t k = 0; k < cs.size(); ++k) {
    const auto classes = [](const Colouring& c) {
      std::vector<std::uint32_t> s(c.begin(), c.end());
      std::sort(s.begin(), s.end());
      return static_cast<std::size_t>(std::unique(s.begin(), s.end()) - s.begin());
    };
    split = split || classes(next[k]) != classes(*cs[k]);
    *cs[k] = std::move(next[k]);
  }
  return split;
}

void refine(const Graph& g, std::vector<Colouring*> cs) {
  for (std::size_t i = 0; i < g.size + 1 && refine_round(g, cs); ++i) {
  }
}

bool is_automorphism(const CompiledNet& net, const std::vector<std::uint32_t>& map) {
  // Arcs as sorted (action, place, kind, weight) tuples, compared before and after mapping.
  auto arcs = [&](bool mapped) {
    std::vector<std::array<std::uint64_t, 4>> v;
    for (std::uint32_t a = 0; a < net.actions.size(); ++a) {
      const Action& act = net.actions[a];
      const std::uint64_t av = mapped ? map[net.places + a] : net.places + a;
      auto add = [&](const std::vector<Arc>& list, std::uint64_t kind) {
        for (const Arc& x : list)
          v.push_back({av, mapped ? map[x.place] : x.place, kind, x.weight});
      };
      add(act.in, 1);
      add(act.out, 2);
      add(act.inhibit, 3);
    }
    std::sort(v.begin(), v.end());
    return v;
  };
  std::vector<char> hit(map.size(), 0);
  for (std::size_t v = 0; v < map.size(); ++v) {
    if (map[v] >= map.size() || hit[map[v]]) return false;  // not a permutation
    hit[map[v]] = 1;
    if ((v < net.places) != (map[v] < net.places)) return false;
  }
  return arcs(false) == arcs(true);
}

}  // namespace

Symmetries find_symmetries(const CompiledNet& net, const std::vector<PartialMarking>& finals) {
  Symmetries s;
  const std::size_t np = net.places;
  const std::size_t na = net.actions.size();
  s.place_orbit.resize(np);
  std::iota(s.place_orbit.begin(), s.place_orbit.end(), 0u);
  s.action_orbit.resize(na);
  std::iota(s.action_orbit.begin(), s.action_orbit.end(), 0u);
  // Each attempt refines the whole net once per individualised vertex: keep it to small nets.
  constexpr std::size_t kMaxVertices = 1000;
  if (np + na > kMaxVertices || np < 2) return s;

  const Graph g = make_graph(net);
  // Initial colours: what a symmetry must keep.
  Colouring base(g.size);
  {
    std::map<std::vector<std::int64_t>, std::uint32_t> names;
    const Net& n = *net.net;
    for (std::size_t v = 0; v < g.size; ++v) {
      std::vector<std::int64_t> key;
      if (v < np) {
        const Place& p = n.place(static_cast<PlaceId>(v));
        key = {0, p.initial, p.capacity ? std::int64_t{*p.capacity} : -1, p.resource ? 1 : 0};
        for (std::size_t f = 0; f < finals.size(); ++f) {
          for (const auto& [fp, k] : finals[f].tokens) {
            if (fp == v) key.insert(key.end(), {static_cast<std::int64_t>(f), k});
          }
        }
      } else {
        const Action& a = net.actions[v - np];
        // A failure route's code is part of what the action is: routes of different codes are
        // never symmetric to each other.
        const std::string& code =
            a.fail_route < 0
                ? std::string()
                : net.net->transition(a.transition).fail_routes[std::size_t(a.fail_route)].code;
        key = {1, a.fail ? 1 : 0, static_cast<std::int64_t>(std::hash<std::string>{}(code))};
        for (const CapCheck& c : a.caps) key.insert(key.end(), {c.in, c.out, c.capacity});
      }
      names.emplace(key, static_cast<std::uint32_t>(names.size()));
      base[v] = names[key];
    }
  }
  refine(g, {&base});

  // Union-find for the orbits the generators produce.
  std::vector<std::uint32_t> uf(g.size);
  std::iota(uf.begin(), uf.end(), 0u);
  auto find = [&](std::uint32_t x) {
    while (uf[x] != x) x = uf[x] = uf[uf[x]];
    return x;
  };

  std::vector<std::vector<std::uint32_t>> gens;  // full vertex maps
  constexpr std::size_t kMaxAttempts = 128;
  std::size_t attempts = 0;
  // Classes of places, in order of their first member.
  std::map<std::uint32_t, std::vector<std::uint32_t>> classes;
  for (std::uint32_t p = 0; p < np; ++p) classes[base[p]].push_back(p);
  std::vector<std::vector<std::uint32_t>> ordered;
  for (auto& [c, members] : classes) {
    if (members.size() > 1) ordered.push_back(members);
  }
  std::sort(ordered.begin(), ordered.end());
  const std::uint32_t fresh = static_cast<std::uint32_t>(g.size) * 4 + 1000000;
  for (const auto& members : ordered) {
    const std::uint32_t p0 = members[0];
    std::vector<std::vector<std::uint32_t>> stars;
    for (std::size_t i = 1; i < members.size() && attempts < kMaxAttempts; ++i, ++attempts) {
      const std::uint32_t q = members[i];
      if (find(p0) == find(q)) continue;  // the generators found so far already join them
      Colouring a = base;
      Colouring b = base;
      std::uint32_t tag = fresh;
      a[p0] = b[q] = tag++;
      refine(g, {&a, &b});
      bool ok = true;
      // Individualise until every class is a single vertex, preferring to fix a vertex where
      // both colourings allow it.
      for (std::size_t guard = 0; ok && guard < g.size; ++guard) {
        std::map<std::uint32_t, std::pair<std::vector<std::uint32_t>, std::vector<std::uint32_t>>>
            by;
        for (std::uint32_t v = 0; v < g.size; ++v) {
          by[a[v]].first.push_back(v);
          by[b[v]].second.push_back(v);
        }
        const std::vector<std::uint32_t>* ca = nullptr;
        const std::vector<std::uint32_t>* cb = nullptr;
        for (const auto& [c, pr] : by) {
          if (pr.first.size() != pr.second.size()) {
            ok = false;
            break;
          }
          if (pr.first.size() > 1 && ca == nullptr) {
            ca = &pr.first;
            cb = &pr.second;
          }
        }
        if (!ok || ca == nullptr) break;
        const std::uint32_t x = (*ca)[0];
        std::uint32_t y = (*cb)[0];
        if (std::find(cb->begin(), cb->end(), x) != cb->end()) {
          y = x;
        } else {
          for (std::uint32_t c : *cb) {
            if (std::find(ca->begin(), ca->end(), c) == ca->end()) {
              y = c;
              break;
            }
          }
        }
        a[x] = b[y] = tag++;
        refine(g, {&a, &b});
      }
      if (!ok) continue;
      std::vector<std::uint32_t> map(g.size);
      std::map<std::uint32_t, std::uint32_t> colour_b;
      for (std::uint32_t v = 0; v < g.size; ++v) colour_b[b[v]] = v;
      bool discrete = colour_b.size() == g.size;
      for (std::uint32_t v = 0; v < g.size && discrete; ++v) {
        const auto it = colour_b.find(a[v]);
        if (it == colour_b.end()) {
          discrete = false;
        } else {
          map[v] = it->second;
        }
      }
      if (!discrete || !is_automorphism(net, map)) continue;
      stars.push_back(map);
      for (std::uint32_t v = 0; v < g.size; ++v) uf[find(v)] = find(map[v]);
    }
    // Conjugates s_i s_j s_i: for star transpositions (p0 i), (p0 j) these are (i j), which
    // makes greedy sorting reach the least marking of the orbit.
    for (std::size_t i = 0; i < stars.size(); ++i) {
      gens.push_back(stars[i]);
      for (std::size_t j = i + 1; j < stars.size(); ++j) {
        std::vector<std::uint32_t> c(g.size);
        for (std::uint32_t v = 0; v < g.size; ++v) c[v] = stars[i][stars[j][stars[i][v]]];
        gens.push_back(std::move(c));
      }
    }
  }
  for (const auto& m : gens) {
    Symmetries::Generator gen;
    gen.image.resize(np);
    for (std::uint32_t p = 0; p < np; ++p) {
      gen.image[p] = m[p];
      if (m[p] != p) gen.moved.push_back(p);
    }
    if (gen.moved.empty()) continue;
    gen.preimage.resize(np);
    for (std::uint32_t p = 0; p < np; ++p) gen.preimage[m[p]] = p;
    s.generators.push_back(std::move(gen));
  }
  for (std::uint32_t p = 0; p < np; ++p) s.place_orbit[p] = find(p);
  for (std::uint32_t a = 0; a < na; ++a) {
    s.action_orbit[a] = find(static_cast<std::uint32_t>(np + a));
  }
  return s;
}

void Symmetries::canonicalize(Tokens* m) const {
  // Greedy descent: apply any generator that makes the marking lexicographically smaller.
  // The image is compared on the moved places only, smallest first, which decides at once.
  for (bool improved = true; improved;) {
    improved = false;
    for (const Generator& g : generators) {
      bool smaller = false;
      for (PlaceId p : g.moved) {
        const Tokens now = m[p];
        const Tokens then = m[g.preimage[p]];
        if (then != now) {
          smaller = then < now;
          break;
        }
      }
      if (!smaller) continue;
      scratch_.assign(m, m + image_size());
      for (PlaceId p : g.moved) m[g.image[p]] = scratch_[p];
      improved = true;
    }
  }
}

}  // namespace cellvisor::petri::detail
