// The Petri-net engine: pure (no I/O, no clock), a value type. The supervisor owns time and
// devices and tells the engine what happened; the engine says what may happen next.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace cellvisor::petri {

using PlaceId = std::uint32_t;
using TransitionId = std::uint32_t;
using Tokens = std::uint32_t;
using Marking = std::vector<Tokens>;  // indexed by PlaceId

struct Arc {
  PlaceId place;
  Tokens weight = 1;
};

struct Place {
  std::string name;
  Tokens initial = 0;
  std::optional<Tokens> capacity;  // none: unbounded
  bool resource = false;           // a resource (a robot, the stage): must never hold > 1 token
};

struct Transition {
  std::string name;
  std::vector<Arc> in;        // consumed on fire (or on start, for a task)
  std::vector<Arc> out;       // produced on fire (or on complete, for a task)
  std::vector<Arc> inhibit;   // enabled only while tokens(place) < weight
  std::vector<Arc> fail_out;  // produced when a task fails, if any are declared
  int priority = 0;           // higher first; ties go to declaration order
  bool task = false;          // two-phase: start() then complete() or fail()
};

class NetError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The structure of a net, immutable once built (add_* validate their arguments and throw
// NetError naming the offending place or transition).
class Net {
 public:
  PlaceId add_place(Place p);
  TransitionId add_transition(Transition t);

  std::size_t place_count() const { return places_.size(); }
  std::size_t transition_count() const { return transitions_.size(); }
  const Place& place(PlaceId id) const { return places_.at(id); }
  const Transition& transition(TransitionId id) const { return transitions_.at(id); }
  std::optional<PlaceId> find_place(std::string_view name) const;
  std::optional<TransitionId> find_transition(std::string_view name) const;
  Marking initial_marking() const;

  // Transitions whose enabling depends on a place: readers (in, inhibit) and, for capacity
  // places, producers. Kept up to date by add_*; used for incremental enabling.
  const std::vector<TransitionId>& dependents(PlaceId p) const;

 private:
  friend class PetriNet;

  // A bounded output place of a transition, with the arc weights that decide whether the
  // transition may put its tokens there: M(p) - in + out <= cap.
  struct CapacityCheck {
    PlaceId place;
    Tokens in;
    Tokens out;
    Tokens capacity;
  };

  std::vector<Place> places_;
  std::vector<Transition> transitions_;
  std::map<std::string, PlaceId, std::less<>> place_index_;
  std::map<std::string, TransitionId, std::less<>> transition_index_;
  std::vector<std::vector<CapacityCheck>> capacity_checks_;  // per transition
  std::vector<std::vector<TransitionId>> dependents_;        // per place, kept up to date by add_*
};

enum class FailRoute { fail_arcs, fault };

// A net and its current marking. The enabled set is maintained incrementally: a firing
// re-examines only the transitions that share a place with the fired one.
class PetriNet {
 public:
  explicit PetriNet(const Net& net);  // the net must outlive this object
  PetriNet(const Net& net, Marking marking);

  const Net& net() const { return *net_; }
  const Marking& marking() const { return marking_; }
  Tokens tokens(PlaceId p) const { return marking_[p]; }

  bool is_enabled(TransitionId t) const;
  // Enabled transitions, in conflict-resolution order: priority (high first), then id.
  std::vector<TransitionId> enabled() const;
  // The first transition in that order, if any.
  std::optional<TransitionId> next_enabled() const;
  // The first enabled transition in that order with task == want_task.
  std::optional<TransitionId> next_enabled(bool want_task) const;

  // Atomic firing: consume in, produce out. Throws NetError if t is not enabled.
  void fire(TransitionId t);
  // Two-phase task transitions: start consumes the inputs (t must be enabled), complete
  // produces the outputs, fail produces the fail arcs (fail_arcs) or nothing (fault).
  void start(TransitionId t);
  void complete(TransitionId t);
  FailRoute fail(TransitionId t);
  // Number of started, not yet completed or failed, occurrences of t.
  std::uint32_t in_flight(TransitionId t) const { return in_flight_[t]; }
  std::uint32_t total_in_flight() const { return total_in_flight_; }

 private:
  // A set of ranks (positions in conflict-resolution order) with find-first in O(log64 n):
  // each level keeps one bit per non-empty word of the level below.
  class RankSet {
   public:
    void reset(std::size_t n);
    void insert(std::uint32_t r);
    void erase(std::uint32_t r);
    // The smallest rank, or npos.
    std::uint32_t first() const;
    std::uint32_t next(std::uint32_t after) const;  // smallest rank > after, or npos
    static constexpr std::uint32_t npos = 0xffffffffu;

   private:
    std::vector<std::vector<std::uint64_t>> levels_;  // levels_[0] holds the ranks themselves
  };

  void consume(const Transition& t);
  void produce(const std::vector<Arc>& arcs);
  bool check_enabled(TransitionId t) const;
  void refresh_place(PlaceId p);
  void refresh_arcs(const std::vector<Arc>& arcs);
  void refresh_capacity_outputs(TransitionId t);
  void set_enabled(TransitionId t, bool on);
  void reserve_outputs(TransitionId t, bool take);
  const char* name_of(TransitionId t) const;

  const Net* net_;
  Marking marking_;
  // Tokens promised to bounded places by started tasks: counted against the capacity from
  // start() on, so a completion can never overfill a place.
  Marking reserved_;
  std::vector<std::uint32_t> in_flight_;
  std::uint32_t total_in_flight_ = 0;
  std::vector<char> enabled_;
  std::vector<TransitionId> order_;  // all transitions sorted by (priority desc, id)
  std::vector<std::uint32_t> rank_;  // position of each transition in order_
  RankSet enabled_plain_;            // ranks of enabled non-task transitions
  RankSet enabled_tasks_;            // ranks of enabled task transitions
};

}  // namespace cellvisor::petri
