// Shared pieces of the analysis: the net compiled into atomic actions, the search budget and
// the stored reachability graph.
#pragma once

#include <cellvisor/petri/analysis.hpp>
#include <cellvisor/petri/net.hpp>
#include <chrono>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace cellvisor::petri::detail {

// The most tokens a place can hold (Tokens is 32 bits). A firing that would put more there is
// an overflow, reported as such: never wrapped, never taken as a special value.
constexpr std::uint64_t kMaxTokens = 0xffffffffull;

struct CapCheck {
  PlaceId place;
  Tokens in;
  Tokens out;
  Tokens capacity;
};

// One atomic firing of the analysed net: a plain transition, a task's start-and-complete, or
// a task's start-and-fail.
struct Action {
  TransitionId transition = 0;
  bool fail = false;
  std::int16_t fail_route = -1;  // failing into this route of fail_routes; -1: into fail_out
  std::string name;
  std::vector<Arc> in;
  std::vector<Arc> out;
  std::vector<Arc> inhibit;
  std::vector<CapCheck> caps;
  std::vector<std::pair<PlaceId, std::int64_t>> delta;  // non-zero effects, by place
};

struct CompiledNet {
  const Net* net = nullptr;
  std::size_t places = 0;
  std::vector<Action> actions;
  std::vector<std::vector<std::uint32_t>> consumers;  // per place: actions with an input arc
  std::vector<std::vector<std::uint32_t>> producers;  // per place: actions with an output arc
  std::vector<std::vector<std::uint32_t>> inhibited;  // per place: actions it inhibits
  std::vector<std::vector<std::uint32_t>> capped;     // per place: actions checking its capacity
  // Places that an inhibitor arc or a capacity reads: more tokens there can disable an action,
  // so the coverability tree must never accelerate them to omega.
  std::vector<char> upper_read;
  bool has_inhibitors = false;
  bool has_capacities = false;
  bool ordinary = true;  // all weights 1

  // Works on 32-bit markings (the graph) and on 64-bit ones (the coverability tree, where
  // omega is a value no count can take).
  template <class Count>
  bool enabled(const Action& a, const Count* m) const {
    for (const Arc& x : a.in) {
      if (m[x.place] < x.weight) return false;
    }
    for (const Arc& x : a.inhibit) {
      if (m[x.place] >= x.weight) return false;
    }
    for (const CapCheck& c : a.caps) {
      if (std::uint64_t{m[c.place]} + c.out > std::uint64_t{c.capacity} + c.in) return false;
    }
    return true;
  }
  // Applies the action in place. Returns the place whose count would exceed kMaxTokens, if
  // any; m is then unchanged.
  std::optional<PlaceId> fire(const Action& a, Tokens* m) const {
    for (const auto& [p, d] : a.delta) {
      if (d > 0 && std::uint64_t{m[p]} + static_cast<std::uint64_t>(d) > kMaxTokens) return p;
    }
    for (const auto& [p, d] : a.delta) m[p] = static_cast<Tokens>(std::int64_t{m[p]} + d);
    return std::nullopt;
  }
  // Appends the actions enabled at m, in id order, to `out`. Only the actions that read a
  // marked place, or read none, are examined, so a large net with few tokens costs little.
  void enabled_actions(const Tokens* m, std::vector<std::uint32_t>& out,
                       std::vector<std::uint32_t>& stamp, std::uint32_t& epoch) const;

  bool cut_short() const { return limit != Limit::none; }
  Limit limit = Limit::none;  // compilation stopped by the budget: nothing else can be said
  std::vector<std::uint32_t> sourceless;  // actions with no input arc, always candidates
};

class Budget;
// Compiles the net into actions, under the budget's time and memory limits (a huge net stops
// here, with CompiledNet::limit set, rather than before the budget starts).
CompiledNet compile(const Net& net, Budget& budget);

// The limits shared by all phases of one analyze() call.
class Budget {
 public:
  explicit Budget(const AnalysisOptions& o)
      : options_(o), start_(std::chrono::steady_clock::now()) {}
  double elapsed() const {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  }
  // Call every step of a search; returns the limit reached, if any.
  Limit step(std::string_view phase, std::size_t states, std::size_t edges, std::size_t bytes);
  // For searches that are not over states (invariants, siphons): time and cancellation only.
  Limit tick(std::string_view phase, std::size_t work, std::size_t edges = 0);
  // Counts work done between two step()/tick() calls (e.g. arcs examined), so that a step
  // that costs much gets the clock looked at sooner.
  void charge(std::size_t units) { work_ += units; }
  // The memory limit for one structure of `bytes`, checked outside a search.
  Limit memory(std::size_t bytes) const {
    return bytes > options_.max_memory_bytes ? Limit::memory : Limit::none;
  }
  const AnalysisOptions& options() const { return options_; }
  // A deadline for the phases that follow, `seconds` from now, within the overall one; a phase
  // it stops reports Limit::seconds. end_phase_deadline() lifts it.
  void phase_deadline(double seconds) {
    phase_deadline_ = elapsed() + seconds;
    phase_out_of_time_ = seconds <= 0;
    work_ = std::size_t{1} << 16;  // the next tick looks at the clock
  }
  void end_phase_deadline() {
    phase_deadline_ = -1;
    phase_out_of_time_ = false;
  }
  bool cancelled() const { return cancelled_; }

 private:
  const AnalysisOptions& options_;
  std::chrono::steady_clock::time_point start_;
  std::size_t calls_ = 0;
  std::size_t work_ = 0;
  double phase_deadline_ = -1;
  bool phase_out_of_time_ = false;
  bool cancelled_ = false;
  bool out_of_time_ = false;
  std::string_view phase_;
  std::size_t reported_ = 0;
};

// A reachability graph with markings stored compactly (LEB128 per place) and its edges in
// compressed rows, since states are expanded in the order they are numbered (BFS).
struct StateGraph {
  std::size_t places = 0;
  std::vector<std::uint8_t> bytes;
  std::vector<std::uint64_t> offset{0};  // state i is bytes[offset[i], offset[i+1])
  std::vector<std::uint32_t> parent;     // BFS tree, for shortest firing sequences
  std::vector<std::uint32_t> parent_action;
  std::vector<std::uint64_t> edge_begin{0};  // edges of state i: [edge_begin[i], edge_begin[i+1])
  std::vector<std::uint32_t> edge_to;
  std::vector<std::uint32_t> edge_action;
  std::vector<Tokens> max_tokens;
  std::size_t expanded = 0;  // states whose successors are all recorded
  bool complete = false;
  bool reduced = false;
  bool symmetric = false;  // states are orbit representatives; parent_action is not a path
  Limit limit = Limit::none;
  std::size_t peak_bytes = 0;
  std::optional<std::uint32_t> target;  // the state searched for, when one was given
  std::optional<PlaceId> overflow;      // with Limit::overflow: the place that would overflow

  std::size_t size() const { return offset.size() - 1; }
  std::size_t edges() const { return edge_to.size(); }
  void decode(std::uint32_t s, Tokens* out) const;
  Marking marking(std::uint32_t s) const;
  std::vector<std::uint32_t> path_to(std::uint32_t s) const;  // actions from the initial state
  std::size_t memory() const;
};

// Place permutations that map the net onto itself (see symmetry.cpp).
struct Symmetries {
  struct Generator {
    std::vector<PlaceId> image;     // p -> g(p)
    std::vector<PlaceId> preimage;  // g(p) -> p
    std::vector<PlaceId> moved;     // places with g(p) != p, ascending
  };
  std::vector<Generator> generators;
  std::vector<std::uint32_t> place_orbit;   // a representative vertex per place
  std::vector<std::uint32_t> action_orbit;  // a representative vertex per action

  bool any() const { return !generators.empty(); }
  std::size_t image_size() const { return place_orbit.size(); }
  // Replaces m by a representative of its orbit.
  void canonicalize(Tokens* m) const;

 private:
  mutable std::vector<Tokens> scratch_;
};

Symmetries find_symmetries(const CompiledNet& net, const std::vector<PartialMarking>& finals);

// A question for the question-guided reduction of explore(): a predicate on markings and, where
// it does not hold, an up-set: actions of which every firing sequence that makes it hold fires
// at least one.
class Goal {
 public:
  virtual ~Goal() = default;
  virtual bool holds(const Marking& m) const = 0;
  virtual void up_set(const Marking& m, std::vector<std::uint32_t>& out) const = 0;
};

// Breadth-first exploration from the initial marking. With `reduced`, only a stubborn set of
// the enabled actions is followed in each state; that keeps every deadlock. With `stop_at`, the
// search ends as soon as that marking is found (graph.target then holds its state).
// With `goal`, the search ends at the first marking where the goal holds (graph.target), and
// each other state follows only the enabled actions of a stubborn set holding the goal's
// up-set: a goal marking is reachable if and only if this graph finds one (Kristensen, Schmidt
// and Valmari's question-guided stubborn sets), and its firing sequence is a real one, though
// not always the shortest.
StateGraph explore(const CompiledNet& net, Budget& budget, bool reduced,
                   const Marking* stop_at = nullptr, const Symmetries* symmetry = nullptr,
                   const Goal* goal = nullptr);

struct CoverabilityResult {
  std::size_t nodes = 0;
  bool complete = false;
  Limit limit = Limit::none;
  std::vector<Tokens> max_finite;       // per place, the most tokens in a node where it is finite
  std::vector<char> omega;              // per place, omega in some node: unbounded
  std::vector<char> enabled_somewhere;  // per action
  // The first acceleration found: the firing sequence to the node that was pumped, and the
  // sequence that, repeated, grows the places in `omega`.
  std::vector<std::uint32_t> prefix;
  std::vector<std::uint32_t> pump;
  std::vector<PlaceId> pumped_places;
  std::optional<PlaceId> overflow;  // a place whose count would pass kMaxTokens
};

// The net with the arcs from the inputs' places left out (see AnalysisOptions::inputs).
Net without_input_arcs(const Net& net, const std::vector<Input>& inputs);

CoverabilityResult coverability(const CompiledNet& net, Budget& budget);

// The structure in two parts: the cheap one (P-invariants, which bound places, free choice)
// before the state space, the costly one (T-invariants, siphons, traps, Commoner) after it.
void structure_cheap(const CompiledNet& net, Budget& budget, StructureReport& out);
void structure_costly(const CompiledNet& net, Budget& budget, StructureReport& out);

}  // namespace cellvisor::petri::detail
