// The Petri-net engine: pure (no I/O, no clock), a value type. The supervisor owns time and
// devices and tells the engine what happened; the engine says what may happen next.
#pragma once

#include <algorithm>
#include <bit>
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

// Where a task's failure with one code goes ("timeout", "following_error", ...): the tokens
// produced instead of the outputs, so a recovery sub-net can handle that failure.
struct FailureRoute {
  std::string code;
  std::vector<Arc> out;
};

struct Transition {
  std::string name;
  std::vector<Arc> in;        // consumed on fire (or on start, for a task)
  std::vector<Arc> out;       // produced on fire (or on complete, for a task)
  std::vector<Arc> inhibit;   // enabled only while tokens(place) < weight
  std::vector<Arc> fail_out;  // produced when a task fails with a code that has no route
  int priority = 0;           // higher first; ties go to declaration order
  bool task = false;          // two-phase: start() then complete() or fail()
  std::vector<FailureRoute> fail_routes;  // per failure code, ahead of fail_out

  // What a failure with `code` produces: its route's arcs, else fail_out; empty when the
  // failure is not routed into the net.
  const std::vector<Arc>& failure_out(std::string_view code) const {
    for (const FailureRoute& r : fail_routes)
      if (r.code == code) return r.out;
    return fail_out;
  }
  bool can_fail_into_net() const { return !fail_out.empty() || !fail_routes.empty(); }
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

  // What enabling asks of one place, for one transition: an input arc (M >= bound), an
  // inhibitor arc (M < bound) or a capacity (M + R <= bound, R being what started tasks will
  // deliver). PetriNet keeps, per transition, the number of these that fail, so a change of
  // one place costs a look at its own conditions only.
  enum class CondKind : std::uint32_t { input, inhibitor, capacity };
  struct Condition {
    TransitionId transition;
    CondKind kind;
    std::uint64_t bound;
  };
  // A place and how many tokens one firing takes from it or gives to it (never zero).
  struct Effect {
    PlaceId place;
    Tokens amount;
  };
  // Per transition, ranges into the flat arrays below, so the firing path reads contiguous
  // memory and never the Transition's own vectors.
  struct Code {
    std::uint32_t take_begin, give_begin, effect_end;  // into effects_ (fire): takes, then gives
    std::uint32_t in_begin, in_end;                    // into arcs_ (start)
    std::uint32_t out_begin, out_end;                  // into arcs_ (complete)
    std::uint32_t never;                               // capacities no marking can satisfy
    bool task;
  };

  std::vector<Place> places_;
  std::vector<Transition> transitions_;
  std::map<std::string, PlaceId, std::less<>> place_index_;
  std::map<std::string, TransitionId, std::less<>> transition_index_;
  std::vector<std::vector<CapacityCheck>> capacity_checks_;  // per transition
  std::vector<std::vector<TransitionId>> dependents_;        // per place, kept up to date by add_*
  std::vector<std::vector<Condition>> conditions_;           // per place
  std::vector<Code> code_;                                   // per transition
  std::vector<Effect> effects_;
  std::vector<Arc> arcs_;
};

enum class FailRoute { fail_arcs, fault };

// A net and its current marking. The enabled set is maintained incrementally: a change of a
// place's count updates the conditions on that place only (a count per transition of the
// conditions that fail), and the enabled transitions sit in rank sets in conflict order.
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
  // produces the outputs, fail produces what a failure with `code` produces (failure_out:
  // fail_arcs) or nothing (fault).
  void start(TransitionId t);
  void complete(TransitionId t);
  FailRoute fail(TransitionId t, std::string_view code = {});
  // An occurrence of task t started before this marking was restored (resume after a restart):
  // counted in flight, with its reservations, without consuming anything (its inputs are
  // already gone from the restored marking). Throws NetError for a plain transition.
  void resume_in_flight(TransitionId t);
  // Tokens that come from outside the net: a device event kept in its event place until the
  // event transition consumes it. Throws NetError past 4294967295 tokens (nothing moved).
  void deposit(PlaceId p, Tokens n = 1);
  // Number of started, not yet completed or failed, occurrences of t.
  std::uint32_t in_flight(TransitionId t) const { return in_flight_[t]; }
  std::uint32_t total_in_flight() const { return total_in_flight_; }

 private:
  // A set of ranks (positions in conflict-resolution order) with find-first in O(log64 n):
  // each level keeps one bit per non-empty word of the level below; all levels in one array.
  // The smallest rank is kept beside the words: insert() lowers it, and erase() of it looks
  // for the next one in the same word, else leaves a bound below every rank for settle() to
  // search from, once the inserts and erases of one step are done.
  class RankSet {
   public:
    void reset(std::size_t n);
    void insert(std::uint32_t r);
    void erase(std::uint32_t r);
    void settle() {
      if (stale_) [[unlikely]]
        search();
    }
    // The smallest rank, or npos (after settle()).
    std::uint32_t first() const { return first_; }
    std::uint32_t next(std::uint32_t after) const;  // smallest rank > after, or npos
    static constexpr std::uint32_t npos = 0xffffffffu;

   private:
    std::uint32_t at_or_after(std::uint32_t pos) const;  // smallest rank >= pos, or npos
    void search();

    std::uint32_t first_ = npos;  // the smallest rank; while stale_, a bound below every rank
    bool stale_ = false;
    std::vector<std::uint64_t> words_;   // level 0 first
    std::uint32_t level_begin_[7] = {};  // level l is words_[level_begin_[l], level_begin_[l+1])
    std::uint32_t levels_ = 0;
  };

  // Net::Condition in a branch-free form: met iff ((M + (R & uses_reserved)) >= threshold)
  // != invert, with the transition's kind beside it so an update never looks elsewhere.
  struct Cond {
    std::uint64_t threshold;
    std::uint32_t rank;   // of the transition it belongs to
    std::uint32_t flags;  // kInvert | kUsesReserved | kTask
  };
  // Net::Effect with the range of its place's conditions in conds_, so a firing reaches the
  // conditions without a look-up per place.
  struct FireEffect {
    PlaceId place;
    Tokens amount;
    std::uint32_t cond_begin, cond_end;
  };
  // What fire() reads of a transition, by rank: its effects' range in effects_ (the same as in
  // Net::effects_).
  struct FireCode {
    std::uint32_t take_begin, give_begin, end;
    std::uint32_t flags;  // kTask; kGeneral: a place of its effects has more than input arcs
  };
  static constexpr std::uint32_t kInvert = 1;
  static constexpr std::uint32_t kUsesReserved = 2;
  static constexpr std::uint32_t kTask = 4;
  static constexpr std::uint32_t kGeneral = 8;

  // Set the count (or the reservation) of place p and update the conditions on it.
  void set_marking(PlaceId p, Tokens m);
  void update(const FireEffect& e, Tokens m);  // set_marking(e.place, m)
  void set_reserved(PlaceId p, Tokens r);
  void changed(const Cond& c, bool now_met);
  // After the conditions of one step are updated: the enabled sets know their first ranks.
  void settle() {
    enabled_plain_.settle();
    enabled_tasks_.settle();
  }
  void add_tokens(PlaceId p, Tokens w, const char* op, TransitionId t);
  [[noreturn]] void fire_error(TransitionId t, std::uint32_t effect) const;
  // fire() of a transition that is not enabled, is a task, or touches a place with an
  // inhibitor arc or a capacity: checks, then updates every kind of condition.
  void fire_general(TransitionId t, std::uint32_t rank);
  // A give of fire() that would overflow: the gives in [begin, at) are taken back, then
  // fire_error.
  [[noreturn]] void give_back(TransitionId t, const FireEffect* begin, const FireEffect* at);
  const char* name_of(TransitionId t) const;

  const Net* net_;
  Marking marking_;
  // Tokens promised to bounded places by started tasks: counted against the capacity from
  // start() on, so a completion can never overfill a place.
  Marking reserved_;
  std::vector<std::uint32_t> in_flight_;
  std::uint32_t total_in_flight_ = 0;
  std::vector<std::uint32_t> unmet_;       // per rank: conditions that fail; enabled at 0
  std::vector<FireCode> fire_;             // per rank
  std::vector<FireEffect> effects_;
  std::vector<std::uint32_t> cond_begin_;  // per place, into conds_ (its conditions, flat)
  std::vector<Cond> conds_;
  std::vector<TransitionId> order_;  // all transitions sorted by (priority desc, id)
  std::vector<std::uint32_t> rank_;  // position of each transition in order_
  RankSet enabled_plain_;            // ranks of enabled non-task transitions
  RankSet enabled_tasks_;            // ranks of enabled task transitions
  bool has_tasks_ = false;
  bool has_plain_ = false;
};

// ---------------------------------------------------------------------------------------------
// The firing path, inline: next_enabled() and fire() are what a dispatch loop calls per step.

inline void PetriNet::RankSet::insert(std::uint32_t r) {
  if (r < first_) {
    first_ = r;
    stale_ = false;
  }
  for (std::uint32_t l = 0; l < levels_; ++l) {
    std::uint64_t& w = words_[level_begin_[l] + (r >> 6)];
    const bool was_empty = w == 0;
    w |= std::uint64_t{1} << (r & 63);
    if (!was_empty) return;
    r >>= 6;
  }
}

inline void PetriNet::RankSet::erase(std::uint32_t r) {
  std::uint64_t& w0 = words_[r >> 6];
  w0 &= ~(std::uint64_t{1} << (r & 63));
  const std::uint64_t rest = w0;
  if (rest == 0) {
    std::uint32_t up = r >> 6;
    for (std::uint32_t l = 1; l < levels_; ++l) {
      std::uint64_t& w = words_[level_begin_[l] + (up >> 6)];
      w &= ~(std::uint64_t{1} << (up & 63));
      if (w != 0) break;
      up >>= 6;
    }
  }
  if (r == first_ && !stale_) {
    // The next smallest is most often in the same word, above r; else it is past this word.
    const std::uint64_t above = rest & (~std::uint64_t{0} << (r & 63));
    if (above != 0) {
      first_ = (r & ~63u) | static_cast<std::uint32_t>(__builtin_ctzll(above));
    } else {
      first_ = (r | 63u) + 1;
      stale_ = true;
    }
  }
}

[[gnu::always_inline]] inline void PetriNet::changed(const Cond& c, bool now_met) {
  std::uint32_t& u = unmet_[c.rank];
  RankSet& set = (c.flags & kTask) ? enabled_tasks_ : enabled_plain_;
  if (now_met) {
    if (--u == 0) set.insert(c.rank);
  } else {
    if (u++ == 0) set.erase(c.rank);
  }
}

[[gnu::always_inline]] inline void PetriNet::set_marking(PlaceId p, Tokens m) {
  update({p, 0, cond_begin_[p], cond_begin_[p + 1]}, m);
}

[[gnu::always_inline]] inline void PetriNet::update(const FireEffect& e, Tokens m) {
  const PlaceId p = e.place;
  const std::uint64_t m0 = marking_[p];
  marking_[p] = m;
  const Cond* c = conds_.data() + e.cond_begin;
  const Cond* end = conds_.data() + e.cond_end;
  for (; c != end; ++c) {
    const std::uint64_t r = (c->flags & kUsesReserved) ? reserved_[p] : 0;
    const bool before = m0 + r >= c->threshold;
    const bool after = m + r >= c->threshold;
    if (before != after) changed(*c, after != ((c->flags & kInvert) != 0));
  }
}

inline std::optional<TransitionId> PetriNet::next_enabled() const {
  const std::uint32_t r = !has_tasks_   ? enabled_plain_.first()
                          : !has_plain_ ? enabled_tasks_.first()
                                        : std::min(enabled_plain_.first(), enabled_tasks_.first());
  if (r == RankSet::npos) return std::nullopt;
  return order_[r];
}

inline void PetriNet::fire(TransitionId t) {
  // A dispatch loop fires the first enabled transition: its rank is at hand, without a look-up
  // that would wait for t.
  std::uint32_t r = enabled_plain_.first();
  if (r >= order_.size() || order_[r] != t) [[unlikely]] {
    if (t >= rank_.size()) [[unlikely]]
      fire_error(t, 0);
    r = rank_[t];
  }
  const FireCode code = fire_[r];
  if ((code.flags | unmet_[r]) != 0) [[unlikely]] {
    fire_general(t, r);
    return;
  }
  // Every condition on these places is an input arc's (met iff M >= weight): a take can only
  // break one, a give only meet one.
  const FireEffect* const takes = effects_.data() + code.take_begin;
  const FireEffect* const gives = effects_.data() + code.give_begin;
  const FireEffect* const end = effects_.data() + code.end;
  Tokens* const marking = marking_.data();
  const Cond* const conds = conds_.data();
  // Gives first: one that would overflow takes back the gives before it, so the marking is
  // left as it was.
  for (const FireEffect* e = gives; e != end; ++e) {
    const std::uint64_t m0 = marking[e->place];
    const std::uint64_t m = m0 + e->amount;
    if (m > 0xffffffffu) [[unlikely]]
      give_back(t, gives, e);
    marking[e->place] = static_cast<Tokens>(m);
    for (const Cond *c = conds + e->cond_begin, *ce = conds + e->cond_end; c != ce; ++c) {
      if (m >= c->threshold && m0 < c->threshold) changed(*c, true);
    }
  }
  for (const FireEffect* e = takes; e != gives; ++e) {
    const std::uint64_t m0 = marking[e->place];
    const std::uint64_t m = m0 - e->amount;
    marking[e->place] = static_cast<Tokens>(m);
    for (const Cond *c = conds + e->cond_begin, *ce = conds + e->cond_end; c != ce; ++c) {
      if (m < c->threshold && m0 >= c->threshold) changed(*c, false);
    }
  }
  settle();
}

}  // namespace cellvisor::petri
