#include "cellvisor/petri/net.hpp"

#include <algorithm>
#include <bit>
#include <numeric>

namespace cellvisor::petri {

namespace {

std::string quoted(std::string_view s) {
  std::string out;
  out.reserve(s.size() + 2);
  out += '"';
  out += s;
  out += '"';
  return out;
}

// Checks one arc list of a transition; `kind` names the list in the message.
void check_arcs(const std::string& tname, const std::vector<Arc>& arcs, const char* kind,
                const std::vector<Place>& places) {
  for (std::size_t i = 0; i < arcs.size(); ++i) {
    const Arc& a = arcs[i];
    if (a.place >= places.size()) {
      throw NetError("transition " + quoted(tname) + ": " + kind + " arc #" + std::to_string(i) +
                     " names unknown place id " + std::to_string(a.place) + " (the net has " +
                     std::to_string(places.size()) + " places)");
    }
    if (a.weight == 0) {
      throw NetError("transition " + quoted(tname) + ": " + kind + " arc to place " +
                     quoted(places[a.place].name) + " has weight 0");
    }
    for (std::size_t j = 0; j < i; ++j) {
      if (arcs[j].place == a.place) {
        throw NetError("transition " + quoted(tname) + ": place " + quoted(places[a.place].name) +
                       " appears twice among its " + kind +
                       " arcs (use one arc with the summed weight)");
      }
    }
  }
}

Tokens weight_on(const std::vector<Arc>& arcs, PlaceId p) {
  for (const Arc& a : arcs) {
    if (a.place == p) return a.weight;
  }
  return 0;
}

void add_unique(std::vector<TransitionId>& v, TransitionId t) {
  if (v.empty() || v.back() != t) v.push_back(t);
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Net

PlaceId Net::add_place(Place p) {
  if (p.name.empty()) {
    throw NetError("place #" + std::to_string(places_.size()) + ": the name is empty");
  }
  if (place_index_.find(p.name) != place_index_.end()) {
    throw NetError("place " + quoted(p.name) + ": duplicate name");
  }
  if (p.capacity && p.initial > *p.capacity) {
    throw NetError("place " + quoted(p.name) + ": initial tokens " + std::to_string(p.initial) +
                   " exceed the capacity " + std::to_string(*p.capacity));
  }
  if (places_.size() >= 0xffffffffu)
    throw NetError("place " + quoted(p.name) + ": too many places");
  const auto id = static_cast<PlaceId>(places_.size());
  place_index_.emplace(p.name, id);
  places_.push_back(std::move(p));
  dependents_.emplace_back();
  return id;
}

TransitionId Net::add_transition(Transition t) {
  if (t.name.empty()) {
    throw NetError("transition #" + std::to_string(transitions_.size()) + ": the name is empty");
  }
  if (transition_index_.find(t.name) != transition_index_.end()) {
    throw NetError("transition " + quoted(t.name) + ": duplicate name");
  }
  check_arcs(t.name, t.in, "input", places_);
  check_arcs(t.name, t.out, "output", places_);
  check_arcs(t.name, t.inhibit, "inhibitor", places_);
  check_arcs(t.name, t.fail_out, "fail", places_);
  if (!t.task && !t.fail_out.empty()) {
    throw NetError("transition " + quoted(t.name) +
                   ": fail arcs are declared but it is not a task (only tasks can fail)");
  }
  if (transitions_.size() >= 0xfffffffeu) {
    throw NetError("transition " + quoted(t.name) + ": too many transitions");
  }
  const auto id = static_cast<TransitionId>(transitions_.size());

  std::vector<CapacityCheck> caps;
  for (const Arc& a : t.out) {
    const Place& p = places_[a.place];
    if (p.capacity) caps.push_back({a.place, weight_on(t.in, a.place), a.weight, *p.capacity});
  }
  // Transitions are appended in id order, so each list stays sorted and a repeat is the last entry.
  for (const Arc& a : t.in) add_unique(dependents_[a.place], id);
  for (const Arc& a : t.inhibit) add_unique(dependents_[a.place], id);
  for (const CapacityCheck& c : caps) add_unique(dependents_[c.place], id);

  transition_index_.emplace(t.name, id);
  transitions_.push_back(std::move(t));
  capacity_checks_.push_back(std::move(caps));
  return id;
}

std::optional<PlaceId> Net::find_place(std::string_view name) const {
  auto it = place_index_.find(name);
  if (it == place_index_.end()) return std::nullopt;
  return it->second;
}

std::optional<TransitionId> Net::find_transition(std::string_view name) const {
  auto it = transition_index_.find(name);
  if (it == transition_index_.end()) return std::nullopt;
  return it->second;
}

Marking Net::initial_marking() const {
  Marking m(places_.size());
  for (std::size_t i = 0; i < places_.size(); ++i) m[i] = places_[i].initial;
  return m;
}

const std::vector<TransitionId>& Net::dependents(PlaceId p) const {
  return dependents_.at(p);
}

// ---------------------------------------------------------------------------------------------
// PetriNet::RankSet

void PetriNet::RankSet::reset(std::size_t n) {
  levels_.clear();
  std::size_t words = std::max<std::size_t>(1, (n + 63) / 64);
  for (;;) {
    levels_.emplace_back(words, 0);
    if (words == 1) break;
    words = (words + 63) / 64;
  }
}

void PetriNet::RankSet::insert(std::uint32_t r) {
  for (auto& level : levels_) {
    std::uint64_t& w = level[r >> 6];
    const bool was_empty = w == 0;
    w |= std::uint64_t{1} << (r & 63);
    if (!was_empty) return;
    r >>= 6;
  }
}

void PetriNet::RankSet::erase(std::uint32_t r) {
  for (auto& level : levels_) {
    std::uint64_t& w = level[r >> 6];
    w &= ~(std::uint64_t{1} << (r & 63));
    if (w != 0) return;
    r >>= 6;
  }
}

std::uint32_t PetriNet::RankSet::first() const {
  const std::uint64_t top = levels_.back()[0];
  if (top == 0) return npos;
  std::uint32_t idx = static_cast<std::uint32_t>(std::countr_zero(top));
  for (std::size_t l = levels_.size() - 1; l-- > 0;) {
    idx = (idx << 6) | static_cast<std::uint32_t>(std::countr_zero(levels_[l][idx]));
  }
  return idx;
}

std::uint32_t PetriNet::RankSet::next(std::uint32_t after) const {
  // Walk up until a level has a set bit right of the current position, then down to the leaf.
  std::uint32_t pos = after + 1;
  std::size_t l = 0;
  for (;;) {
    const auto& level = levels_[l];
    const std::size_t wi = pos >> 6;
    if (wi < level.size()) {
      const std::uint64_t w = level[wi] & (~std::uint64_t{0} << (pos & 63));
      if (w != 0) {
        std::uint32_t idx =
            static_cast<std::uint32_t>(wi << 6) + static_cast<std::uint32_t>(std::countr_zero(w));
        while (l-- > 0) {
          idx = (idx << 6) | static_cast<std::uint32_t>(std::countr_zero(levels_[l][idx]));
        }
        return idx;
      }
    }
    if (l + 1 == levels_.size()) return npos;
    pos = static_cast<std::uint32_t>(wi + 1);
    ++l;
  }
}

// ---------------------------------------------------------------------------------------------
// PetriNet

PetriNet::PetriNet(const Net& net) : PetriNet(net, net.initial_marking()) {}

PetriNet::PetriNet(const Net& net, Marking marking) : net_(&net), marking_(std::move(marking)) {
  const std::size_t np = net.place_count();
  const std::size_t nt = net.transition_count();
  if (marking_.size() != np) {
    throw NetError("marking has " + std::to_string(marking_.size()) + " entries but the net has " +
                   std::to_string(np) + " places");
  }
  reserved_.assign(np, 0);
  in_flight_.assign(nt, 0);
  enabled_.assign(nt, 0);
  order_.resize(nt);
  std::iota(order_.begin(), order_.end(), TransitionId{0});
  std::stable_sort(order_.begin(), order_.end(), [&](TransitionId a, TransitionId b) {
    return net.transitions_[a].priority > net.transitions_[b].priority;
  });
  rank_.resize(nt);
  for (std::size_t r = 0; r < nt; ++r) rank_[order_[r]] = static_cast<std::uint32_t>(r);
  enabled_plain_.reset(nt);
  enabled_tasks_.reset(nt);
  for (TransitionId t = 0; t < nt; ++t) set_enabled(t, check_enabled(t));
}

bool PetriNet::check_enabled(TransitionId t) const {
  const Transition& tr = net_->transitions_[t];
  for (const Arc& a : tr.in) {
    if (marking_[a.place] < a.weight) return false;
  }
  for (const Arc& a : tr.inhibit) {
    if (marking_[a.place] >= a.weight) return false;
  }
  for (const Net::CapacityCheck& c : net_->capacity_checks_[t]) {
    // In 64 bits so that neither the sum nor the difference can wrap.
    const std::uint64_t after = std::uint64_t{marking_[c.place]} + reserved_[c.place] + c.out;
    if (after > std::uint64_t{c.capacity} + c.in) return false;
  }
  return true;
}

void PetriNet::set_enabled(TransitionId t, bool on) {
  if (static_cast<bool>(enabled_[t]) == on) return;
  enabled_[t] = on ? 1 : 0;
  RankSet& set = net_->transitions_[t].task ? enabled_tasks_ : enabled_plain_;
  if (on) {
    set.insert(rank_[t]);
  } else {
    set.erase(rank_[t]);
  }
}

void PetriNet::refresh_place(PlaceId p) {
  for (TransitionId d : net_->dependents_[p]) set_enabled(d, check_enabled(d));
}

void PetriNet::refresh_arcs(const std::vector<Arc>& arcs) {
  for (const Arc& a : arcs) refresh_place(a.place);
}

void PetriNet::refresh_capacity_outputs(TransitionId t) {
  for (const Net::CapacityCheck& c : net_->capacity_checks_[t]) refresh_place(c.place);
}

void PetriNet::consume(const Transition& t) {
  for (const Arc& a : t.in) marking_[a.place] -= a.weight;
}

void PetriNet::produce(const std::vector<Arc>& arcs) {
  for (const Arc& a : arcs) marking_[a.place] += a.weight;
}

void PetriNet::reserve_outputs(TransitionId t, bool take) {
  for (const Net::CapacityCheck& c : net_->capacity_checks_[t]) {
    if (take) {
      reserved_[c.place] += c.out;
    } else {
      reserved_[c.place] -= c.out;
    }
  }
}

const char* PetriNet::name_of(TransitionId t) const {
  return net_->transitions_[t].name.c_str();
}

bool PetriNet::is_enabled(TransitionId t) const {
  return t < enabled_.size() && enabled_[t] != 0;
}

std::vector<TransitionId> PetriNet::enabled() const {
  std::vector<TransitionId> out;
  std::uint32_t a = enabled_plain_.first();
  std::uint32_t b = enabled_tasks_.first();
  while (a != RankSet::npos || b != RankSet::npos) {
    if (a < b) {
      out.push_back(order_[a]);
      a = enabled_plain_.next(a);
    } else {
      out.push_back(order_[b]);
      b = enabled_tasks_.next(b);
    }
  }
  return out;
}

std::optional<TransitionId> PetriNet::next_enabled() const {
  const std::uint32_t r = std::min(enabled_plain_.first(), enabled_tasks_.first());
  if (r == RankSet::npos) return std::nullopt;
  return order_[r];
}

std::optional<TransitionId> PetriNet::next_enabled(bool want_task) const {
  const std::uint32_t r = want_task ? enabled_tasks_.first() : enabled_plain_.first();
  if (r == RankSet::npos) return std::nullopt;
  return order_[r];
}

void PetriNet::fire(TransitionId t) {
  if (t >= enabled_.size()) {
    throw NetError("fire: unknown transition id " + std::to_string(t));
  }
  const Transition& tr = net_->transitions_[t];
  if (tr.task) {
    throw NetError(std::string("fire: transition \"") + name_of(t) +
                   "\" is a task; use start() and then complete() or fail()");
  }
  if (!enabled_[t]) {
    throw NetError(std::string("fire: transition \"") + name_of(t) + "\" is not enabled");
  }
  consume(tr);
  produce(tr.out);
  refresh_arcs(tr.in);
  refresh_arcs(tr.out);
}

void PetriNet::start(TransitionId t) {
  if (t >= enabled_.size()) {
    throw NetError("start: unknown transition id " + std::to_string(t));
  }
  const Transition& tr = net_->transitions_[t];
  if (!tr.task) {
    throw NetError(std::string("start: transition \"") + name_of(t) +
                   "\" is not a task; use fire()");
  }
  if (!enabled_[t]) {
    throw NetError(std::string("start: transition \"") + name_of(t) + "\" is not enabled");
  }
  consume(tr);
  reserve_outputs(t, true);
  ++in_flight_[t];
  ++total_in_flight_;
  refresh_arcs(tr.in);
  refresh_capacity_outputs(t);
}

void PetriNet::complete(TransitionId t) {
  if (t >= enabled_.size()) {
    throw NetError("complete: unknown transition id " + std::to_string(t));
  }
  if (in_flight_[t] == 0) {
    throw NetError(std::string("complete: transition \"") + name_of(t) +
                   "\" has no started occurrence in flight");
  }
  const Transition& tr = net_->transitions_[t];
  --in_flight_[t];
  --total_in_flight_;
  reserve_outputs(t, false);
  produce(tr.out);
  refresh_arcs(tr.out);
}

FailRoute PetriNet::fail(TransitionId t) {
  if (t >= enabled_.size()) {
    throw NetError("fail: unknown transition id " + std::to_string(t));
  }
  if (in_flight_[t] == 0) {
    throw NetError(std::string("fail: transition \"") + name_of(t) +
                   "\" has no started occurrence in flight");
  }
  const Transition& tr = net_->transitions_[t];
  --in_flight_[t];
  --total_in_flight_;
  reserve_outputs(t, false);
  refresh_capacity_outputs(t);
  if (tr.fail_out.empty()) return FailRoute::fault;
  produce(tr.fail_out);
  refresh_arcs(tr.fail_out);
  return FailRoute::fail_arcs;
}

}  // namespace cellvisor::petri
