// Analysis of a net before the cell moves: the reachability graph (optionally reduced), the
// Karp-Miller coverability tree, structural invariants, siphons and traps, and the properties
// built on them, each with a counterexample when it fails and a note of how it was decided.
//
// Pure and bounded: no I/O, and every search stops at AnalysisOptions' limits (states, seconds,
// memory, or the progress callback asking to stop); an answer cut short says so and by which
// limit. In analysis a task transition is one atomic firing (start and completion together);
// a task with fail arcs has a second, alternative firing, named "<task> (fail)". Priorities are
// not used: at run time device timing and events decide which enabled transition goes first,
// so every interleaving is explored.
#pragma once

#include <cellvisor/petri/formula.hpp>
#include <cellvisor/petri/net.hpp>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <initializer_list>
#include <nlohmann/json_fwd.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace cellvisor::petri {

// A marking that constrains only some places: each listed place must hold exactly that many
// tokens, the others are free.
struct PartialMarking {
  std::vector<std::pair<PlaceId, Tokens>> tokens;

  // Builds one from place names; throws NetError naming an unknown place.
  static PartialMarking by_name(const Net& net,
                                std::initializer_list<std::pair<std::string_view, Tokens>> places);
  bool matches(const Marking& m) const;
};

// What stopped a search early. `reduction`: the answer needs the full graph, and the graph
// was built with the stubborn-set reduction, which does not preserve it. `overflow`: a firing
// would put more than 4294967295 tokens on one place (counts are 32 bits and never wrap).
enum class Limit {
  none,
  states,
  seconds,
  memory,
  cancelled,
  invariants,
  siphons,
  reduction,
  overflow
};
std::string_view to_string(Limit l);

struct AnalysisProgress {
  std::string_view phase;  // "reachability", "coverability", "invariants", "siphons"
  std::size_t states = 0;  // states (or tree nodes) so far in this phase
  std::size_t edges = 0;
  double seconds = 0;  // since analyze() began
};

// Something the net does not control: a device event. Its transitions fire only when it comes,
// and it may never come, or come more often than they consume it. With a place, arrivals are
// kept there as tokens (the transitions consume one each); nothing bounds that place.
struct Input {
  std::string name;                       // for messages: "event part_seen of device eye"
  std::vector<TransitionId> transitions;  // the transitions that wait for it
  std::optional<PlaceId> place;           // where arrivals are kept, if they are
};

struct AnalysisOptions {
  std::size_t max_states = 2'000'000;  // per search (reachability graph, coverability tree)
  double max_seconds = 30.0;           // for the whole analysis
  std::size_t max_memory_bytes = std::size_t{1} << 30;  // for the stored state space
  // Called now and then during long searches; returning false stops the analysis (the
  // answers still open are then cut short by Limit::cancelled).
  std::function<bool(const AnalysisProgress&)> progress;
  std::size_t progress_every = 1 << 16;  // states between two progress calls
  // Markings where the cell is allowed to stop (a finished batch). Empty: it should never stop.
  std::vector<PartialMarking> final_markings;
  // Stubborn-set reduction of the reachability graph. It keeps every deadlock, so deadlock
  // freedom is still proved, but bounds, liveness and final-marking reachability then come
  // from the coverability tree and the structure only.
  bool reduction = false;
  // Symmetry reduction: markings that differ only by a permutation of identical parts of the
  // net (identical workpieces, say) are stored once. It keeps deadlocks, bounds, resource
  // safety and dead transitions; liveness and final-marking reachability are then left open.
  // The permutations are found automatically (nets up to 1000 places and transitions), must
  // keep initial tokens, capacities, resource flags and the final markings, and may be none.
  // Combines with `reduction`.
  bool symmetry = false;
  // Build the coverability tree when the graph does not settle boundedness (graph cut short,
  // or reduced). Turn off to save time when the state space is known to be small.
  bool coverability = true;
  std::size_t max_invariant_rows = 20'000;  // Farkas algorithm working rows
  std::size_t max_siphon_steps = 200'000;   // siphon and trap enumeration search steps
  // T-invariants, siphons and traps run after the state space. When the full graph is
  // complete they decide nothing it has not, so they get at most this many times the graph's
  // time (and at least structure_min_seconds) and are reported cut short by max seconds past
  // it; when the graph is not complete they have the rest of max_seconds.
  double structure_time_factor = 10;
  double structure_min_seconds = 0.5;
  // Inputs the net does not control (device events). The search treats an input's transitions
  // as able to fire whenever the rest of their inputs allow (the event may have come): arcs from
  // an input's place are left out. `waits_for_inputs` then says whether a marking can be
  // reached where only they are enabled, and each input place is unbounded.
  std::vector<Input> inputs;
  // Properties the user states (a cell's "properties" and "zones"), decided after the soundness
  // answers on a reachability graph of their own under the same limits (property.hpp).
  std::vector<NamedFormula> properties;
  // Decide AG p and EF p (p a state predicate: invariants, zones, "possibly") on a graph
  // reduced by stubborn sets guided by the question: a marking where p holds (EF), or fails
  // (AG), is found if and only if one is reachable. Their firing sequences are then real ones,
  // but not always the shortest.
  bool property_reduction = true;
  // Decide AG p and EF p (p over token counts only) on orbit representatives under the net's
  // symmetries that fix every place p reads, so p is the same on every marking of an orbit:
  // AG p that holds and EF p that is violated are proved there (they need no firing sequence);
  // the other two verdicts are found again on a graph whose sequences are real ones.
  bool property_symmetry = true;
};

enum class Verdict { holds, violated, unknown, not_applicable };
std::string_view to_string(Verdict v);

// One answered question.
struct Answer {
  Verdict verdict = Verdict::unknown;
  std::string method;         // how it was decided, e.g. "reachability graph", "P-invariant"
  Limit limit = Limit::none;  // what cut it short, when the verdict is unknown
  std::string detail;         // one readable sentence
  // For a violation that a run can show: the shortest firing sequence from the initial
  // marking (transition names) and the marking it reaches (places with tokens).
  std::vector<std::string> counterexample;
  std::vector<std::pair<std::string, Tokens>> reached;
  bool has_counterexample = false;  // the two above are set (the sequence may be empty)

  bool proved() const { return verdict == Verdict::holds || verdict == Verdict::violated; }
};

struct StateSpaceStats {
  bool built = false;
  std::size_t states = 0;
  std::size_t edges = 0;
  bool complete = false;  // every reachable state (of the reduced graph, if reduced) explored
  bool reduced = false;
  bool symmetric = false;      // states are representatives of their symmetry orbits
  std::size_t symmetries = 0;  // generators of the symmetry group used
  Limit limit = Limit::none;
  double seconds = 0;
  std::size_t memory_bytes = 0;  // peak bytes held by the stored graph
};

struct CoverabilityStats {
  bool built = false;
  std::size_t nodes = 0;
  bool complete = false;
  Limit limit = Limit::none;
  double seconds = 0;
};

struct PlaceBound {
  std::string place;
  Tokens seen = 0;              // the most tokens in any explored marking
  std::optional<Tokens> bound;  // a proved upper bound (exact when method says so)
  bool exact = false;           // bound is the true maximum
  bool unbounded = false;       // proved unbounded
  std::string method;
};

struct TransitionStatus {
  std::string name;
  Verdict dead = Verdict::unknown;  // holds: it can never fire
  Verdict live = Verdict::unknown;  // holds: from every reachable marking it can fire again
};

struct Invariant {
  std::vector<std::pair<std::string, std::int64_t>> weights;  // place or transition names
  std::int64_t tokens = 0;  // P-invariants: the weighted token sum, constant in every marking
};

struct StructureReport {
  std::vector<Invariant> p_invariants;  // minimal-support semi-positive basis
  std::vector<Invariant> t_invariants;
  bool p_invariants_complete = false;
  bool t_invariants_complete = false;
  bool covered_by_p_invariants = false;  // every place in one: structurally bounded
  bool ordinary = false;                 // all arc weights 1, no inhibitor arcs, no capacities
  bool free_choice = false;              // extended free choice
  std::vector<std::vector<std::string>> siphons;  // minimal siphons
  std::vector<std::vector<std::string>> traps;    // minimal traps
  bool siphons_complete = false;
  bool traps_complete = false;
  // Minimal siphons that contain no initially marked trap: once emptied they stay empty.
  std::vector<std::vector<std::string>> siphons_without_marked_trap;
  // Every siphon contains an initially marked trap (Commoner's condition).
  Verdict commoner = Verdict::unknown;
  Limit limit = Limit::none;  // what cut a structural computation short (the first one)
  // Each phase's own: none when it ran to the end.
  Limit p_invariants_limit = Limit::none;
  Limit t_invariants_limit = Limit::none;
  Limit siphons_limit = Limit::none;
  Limit traps_limit = Limit::none;
};

// The verdict on one stated property: holds, violated (with the shortest firing sequence when
// one shows it: a counterexample, or for a possibly-property a witness) or unknown (the limit).
struct PropertyResult {
  std::string name;
  std::string formula;  // readable
  Answer answer;
  bool witness = false;  // answer.counterexample is a witness of a holding property
};

struct AnalysisReport {
  StateSpaceStats state_space;
  CoverabilityStats coverability;
  std::vector<PlaceBound> bounds;             // per place, in id order
  std::vector<TransitionStatus> transitions;  // per transition, in id order
  std::vector<std::string> dead_transitions;  // proved dead
  StructureReport structure;

  Answer bounded;          // every place bounded
  Answer deadlock_free;    // no reachable dead marking other than a final one
  Answer final_reachable;  // a final marking is reachable from every reachable marking
  Answer live;             // every transition live
  Answer no_dead_transitions;
  Answer resources_safe;  // resource places never hold more than one token
  // violated: a reachable marking, not a final one, enables only transitions that wait for an
  // input (a device event): if the event never comes the run stops there. Not applicable
  // without inputs.
  Answer waits_for_inputs;
  std::vector<PropertyResult> properties;  // AnalysisOptions::properties, in order
  double seconds = 0;

  nlohmann::json to_json() const;
  std::string to_text() const;
};

AnalysisReport analyze(const Net& net, const AnalysisOptions& options = {});

}  // namespace cellvisor::petri
