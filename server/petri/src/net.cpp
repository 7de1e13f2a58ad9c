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
  conditions_.emplace_back();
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
  if (t.fail_routes.size() > 0x7fff)
    throw NetError("transition " + quoted(t.name) + ": more than 32767 failure routes");
  for (std::size_t i = 0; i < t.fail_routes.size(); ++i) {
    const FailureRoute& r = t.fail_routes[i];
    if (r.code.empty())
      throw NetError("transition " + quoted(t.name) + ": a failure route without a code");
    for (std::size_t j = 0; j < i; ++j)
      if (t.fail_routes[j].code == r.code)
        throw NetError("transition " + quoted(t.name) + ": two routes for failure code " +
                       quoted(r.code));
    if (r.out.empty())
      throw NetError("transition " + quoted(t.name) + ": the route for failure code " +
                     quoted(r.code) + " produces nothing");
    check_arcs(t.name, r.out, ("fail (" + r.code + ")").c_str(), places_);
  }
  if (!t.task && t.can_fail_into_net()) {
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

  // The flat form the engine fires from.
  Code code{};
  code.task = t.task;
  code.take_begin = static_cast<std::uint32_t>(effects_.size());
  for (const Arc& a : t.in) {
    const Tokens back = weight_on(t.out, a.place);
    if (back < a.weight) effects_.push_back({a.place, a.weight - back});
  }
  code.give_begin = static_cast<std::uint32_t>(effects_.size());
  for (const Arc& a : t.out) {
    const Tokens taken = weight_on(t.in, a.place);
    if (taken < a.weight) effects_.push_back({a.place, a.weight - taken});
  }
  code.effect_end = static_cast<std::uint32_t>(effects_.size());
  auto flat = [&](const std::vector<Arc>& arcs, std::uint32_t& begin, std::uint32_t& end) {
    begin = static_cast<std::uint32_t>(arcs_.size());
    arcs_.insert(arcs_.end(), arcs.begin(), arcs.end());
    end = static_cast<std::uint32_t>(arcs_.size());
  };
  flat(t.in, code.in_begin, code.in_end);
  flat(t.out, code.out_begin, code.out_end);
  for (const Arc& a : t.in) conditions_[a.place].push_back({id, CondKind::input, a.weight});
  for (const Arc& a : t.inhibit)
    conditions_[a.place].push_back({id, CondKind::inhibitor, a.weight});
  for (const CapacityCheck& c : caps) {
    const std::uint64_t room = std::uint64_t{c.capacity} + c.in;
    if (room < c.out) {
      ++code.never;
    } else {
      conditions_[c.place].push_back({id, CondKind::capacity, room - c.out});
    }
  }
  code_.push_back(code);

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
  words_.clear();
  first_ = npos;
  stale_ = false;
  levels_ = 0;
  std::size_t words = std::max<std::size_t>(1, (n + 63) / 64);
  for (;;) {
    level_begin_[levels_++] = static_cast<std::uint32_t>(words_.size());
    words_.resize(words_.size() + words, 0);
    if (words == 1) break;
    words = (words + 63) / 64;
  }
  level_begin_[levels_] = static_cast<std::uint32_t>(words_.size());
}

namespace {

// From bit idx of level l of a rank set down to the rank it leads to: below a set bit a word is
// never zero, so each step is the first set bit of the word below.
std::uint32_t down(const std::uint64_t* words, const std::uint32_t* level_begin, std::uint32_t l,
                   std::uint32_t idx) {
  while (l-- > 0)
    idx = (idx << 6) | static_cast<std::uint32_t>(__builtin_ctzll(words[level_begin[l] + idx]));
  return idx;
}

}  // namespace

std::uint32_t PetriNet::RankSet::next(std::uint32_t after) const {
  return after == npos ? npos : at_or_after(after + 1);
}

std::uint32_t PetriNet::RankSet::at_or_after(std::uint32_t pos) const {
  // Up from pos's word until a word has a bit at or after the position, then down its bits.
  for (std::uint32_t l = 0; l < levels_; ++l) {
    const std::uint32_t wi = pos >> 6;
    if (wi >= level_begin_[l + 1] - level_begin_[l]) return npos;
    const std::uint64_t w = words_[level_begin_[l] + wi] & (~std::uint64_t{0} << (pos & 63));
    if (w != 0)
      return down(words_.data(), level_begin_, l,
                  (wi << 6) | static_cast<std::uint32_t>(__builtin_ctzll(w)));
    pos = wi + 1;
  }
  return npos;
}

void PetriNet::RankSet::search() {
  stale_ = false;
  // The bound is below every rank: the next word may hold the first, else it is the first of
  // the whole set, found from the top level down without a mask.
  const std::uint32_t wi = first_ >> 6;
  if (wi < level_begin_[1]) {
    const std::uint64_t w = words_[wi] & (~std::uint64_t{0} << (first_ & 63));
    if (w != 0) {
      first_ = (wi << 6) | static_cast<std::uint32_t>(__builtin_ctzll(w));
      return;
    }
  }
  const std::uint64_t top = words_[level_begin_[levels_ - 1]];
  if (top == 0) {
    first_ = npos;
    return;
  }
  first_ = down(words_.data(), level_begin_, levels_ - 1,
                static_cast<std::uint32_t>(__builtin_ctzll(top)));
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
  order_.resize(nt);
  std::iota(order_.begin(), order_.end(), TransitionId{0});
  std::stable_sort(order_.begin(), order_.end(), [&](TransitionId a, TransitionId b) {
    return net.transitions_[a].priority > net.transitions_[b].priority;
  });
  rank_.resize(nt);
  for (std::size_t r = 0; r < nt; ++r) rank_[order_[r]] = static_cast<std::uint32_t>(r);
  enabled_plain_.reset(nt);
  enabled_tasks_.reset(nt);
  fire_.resize(nt);
  for (TransitionId t = 0; t < nt; ++t) {
    const Net::Code& c = net.code_[t];
    fire_[rank_[t]] = {c.take_begin, c.give_begin, c.effect_end, c.task ? kTask : 0u};
    (c.task ? has_tasks_ : has_plain_) = true;
  }
  cond_begin_.reserve(np + 1);
  cond_begin_.push_back(0);
  for (PlaceId p = 0; p < np; ++p) {
    for (const Net::Condition& c : net.conditions_[p]) {
      Cond k{c.bound, rank_[c.transition], net.code_[c.transition].task ? kTask : 0};
      switch (c.kind) {
        case Net::CondKind::input:
          break;
        case Net::CondKind::inhibitor:
          k.flags |= kInvert;
          break;
        case Net::CondKind::capacity:  // M + R <= bound, i.e. not M + R >= bound + 1
          k.threshold = c.bound + 1;
          k.flags |= kInvert | kUsesReserved;
          break;
      }
      conds_.push_back(k);
    }
    cond_begin_.push_back(static_cast<std::uint32_t>(conds_.size()));
  }
  for (TransitionId t = 0; t < nt; ++t) {
    const Net::Code& c = net.code_[t];
    for (std::uint32_t i = c.take_begin; i < c.effect_end; ++i) {
      const PlaceId p = net.effects_[i].place;
      for (std::uint32_t k = cond_begin_[p]; k < cond_begin_[p + 1]; ++k) {
        if ((conds_[k].flags & (kInvert | kUsesReserved)) != 0) fire_[rank_[t]].flags |= kGeneral;
      }
    }
  }
  effects_.reserve(net.effects_.size());
  for (const Net::Effect& e : net.effects_)
    effects_.push_back({e.place, e.amount, cond_begin_[e.place], cond_begin_[e.place + 1]});
  unmet_.resize(nt);
  for (TransitionId t = 0; t < nt; ++t) unmet_[rank_[t]] = net.code_[t].never;
  for (PlaceId p = 0; p < np; ++p) {
    for (std::uint32_t i = cond_begin_[p]; i < cond_begin_[p + 1]; ++i) {
      const Cond& c = conds_[i];
      const bool met = (std::uint64_t{marking_[p]} >= c.threshold) != ((c.flags & kInvert) != 0);
      if (!met) ++unmet_[c.rank];
    }
  }
  for (TransitionId t = 0; t < nt; ++t) {
    if (unmet_[rank_[t]] == 0)
      (net.code_[t].task ? enabled_tasks_ : enabled_plain_).insert(rank_[t]);
  }
}

void PetriNet::set_reserved(PlaceId p, Tokens r) {
  const std::uint64_t r0 = reserved_[p];
  reserved_[p] = r;
  const std::uint64_t m = marking_[p];
  const Cond* c = conds_.data() + cond_begin_[p];
  const Cond* end = conds_.data() + cond_begin_[p + 1];
  for (; c != end; ++c) {
    if (!(c->flags & kUsesReserved)) continue;
    const bool before = m + r0 >= c->threshold;
    const bool after = m + r >= c->threshold;
    if (before != after) changed(*c, after != ((c->flags & kInvert) != 0));
  }
}

void PetriNet::add_tokens(PlaceId p, Tokens w, const char* op, TransitionId t) {
  if (marking_[p] > 0xffffffffu - w) {
    throw NetError(std::string(op) + ": transition \"" + name_of(t) + "\" would put " +
                   std::to_string(std::uint64_t{marking_[p]} + w) + " tokens on place \"" +
                   net_->places_[p].name + "\" (at most 4294967295)");
  }
  set_marking(p, marking_[p] + w);
}

void PetriNet::deposit(PlaceId p, Tokens n) {
  if (p >= marking_.size()) throw NetError("deposit: unknown place id " + std::to_string(p));
  if (marking_[p] > 0xffffffffu - n) {
    throw NetError("deposit: place \"" + net_->places_[p].name + "\" would hold " +
                   std::to_string(std::uint64_t{marking_[p]} + n) + " tokens (at most 4294967295)");
  }
  set_marking(p, marking_[p] + n);
  settle();
}

const char* PetriNet::name_of(TransitionId t) const {
  return net_->transitions_[t].name.c_str();
}

bool PetriNet::is_enabled(TransitionId t) const {
  return t < unmet_.size() && unmet_[rank_[t]] == 0;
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

std::optional<TransitionId> PetriNet::next_enabled(bool want_task) const {
  const std::uint32_t r = want_task ? enabled_tasks_.first() : enabled_plain_.first();
  if (r == RankSet::npos) return std::nullopt;
  return order_[r];
}

void PetriNet::fire_error(TransitionId t, std::uint32_t effect) const {
  if (t >= fire_.size()) throw NetError("fire: unknown transition id " + std::to_string(t));
  if (fire_[rank_[t]].flags & kTask) {
    throw NetError(std::string("fire: transition \"") + name_of(t) +
                   "\" is a task; use start() and then complete() or fail()");
  }
  if (unmet_[rank_[t]] != 0) {
    throw NetError(std::string("fire: transition \"") + name_of(t) + "\" is not enabled");
  }
  const Net::Effect& e = net_->effects_[effect];
  throw NetError(std::string("fire: transition \"") + name_of(t) + "\" would put " +
                 std::to_string(std::uint64_t{marking_[e.place]} + e.amount) +
                 " tokens on place \"" + net_->places_[e.place].name + "\" (at most 4294967295)");
}

void PetriNet::fire_general(TransitionId t, std::uint32_t rank) {
  const FireCode code = fire_[rank];
  if ((code.flags & kTask) != 0 || unmet_[rank] != 0) fire_error(t, 0);
  const FireEffect* e = effects_.data();
  for (std::uint32_t i = code.give_begin; i < code.end; ++i) {
    if (marking_[e[i].place] > 0xffffffffu - e[i].amount) fire_error(t, i);
  }
  for (std::uint32_t i = code.take_begin; i < code.give_begin; ++i) {
    update(e[i], marking_[e[i].place] - e[i].amount);
  }
  for (std::uint32_t i = code.give_begin; i < code.end; ++i) {
    update(e[i], marking_[e[i].place] + e[i].amount);
  }
  settle();
}

void PetriNet::give_back(TransitionId t, const FireEffect* begin, const FireEffect* at) {
  for (const FireEffect* e = begin; e != at; ++e) update(*e, marking_[e->place] - e->amount);
  settle();
  fire_error(t, static_cast<std::uint32_t>(at - effects_.data()));
}

void PetriNet::start(TransitionId t) {
  if (t >= unmet_.size()) {
    throw NetError("start: unknown transition id " + std::to_string(t));
  }
  const Net::Code& code = net_->code_[t];
  if (!code.task) {
    throw NetError(std::string("start: transition \"") + name_of(t) +
                   "\" is not a task; use fire()");
  }
  if (unmet_[rank_[t]] != 0) {
    throw NetError(std::string("start: transition \"") + name_of(t) + "\" is not enabled");
  }
  const Arc* arcs = net_->arcs_.data();
  for (std::uint32_t i = code.in_begin; i < code.in_end; ++i) {
    const PlaceId p = arcs[i].place;
    set_marking(p, marking_[p] - arcs[i].weight);
  }
  // Enabled, so each reservation fits the capacity, which is 32 bits.
  for (const Net::CapacityCheck& c : net_->capacity_checks_[t]) {
    set_reserved(c.place, reserved_[c.place] + c.out);
  }
  ++in_flight_[t];
  ++total_in_flight_;
  settle();
}

void PetriNet::resume_in_flight(TransitionId t) {
  if (t >= unmet_.size()) {
    throw NetError("resume_in_flight: unknown transition id " + std::to_string(t));
  }
  if (!net_->code_[t].task) {
    throw NetError(std::string("resume_in_flight: transition \"") + name_of(t) +
                   "\" is not a task");
  }
  for (const Net::CapacityCheck& c : net_->capacity_checks_[t]) {
    set_reserved(c.place, reserved_[c.place] + c.out);
  }
  ++in_flight_[t];
  ++total_in_flight_;
  settle();
}

void PetriNet::complete(TransitionId t) {
  if (t >= unmet_.size()) {
    throw NetError("complete: unknown transition id " + std::to_string(t));
  }
  if (in_flight_[t] == 0) {
    throw NetError(std::string("complete: transition \"") + name_of(t) +
                   "\" has no started occurrence in flight");
  }
  const Net::Code& code = net_->code_[t];
  const Arc* arcs = net_->arcs_.data();
  for (std::uint32_t i = code.out_begin; i < code.out_end; ++i) {
    if (marking_[arcs[i].place] > 0xffffffffu - arcs[i].weight) {
      add_tokens(arcs[i].place, arcs[i].weight, "complete", t);  // throws, nothing moved
    }
  }
  --in_flight_[t];
  --total_in_flight_;
  for (const Net::CapacityCheck& c : net_->capacity_checks_[t]) {
    set_reserved(c.place, reserved_[c.place] - c.out);
  }
  for (std::uint32_t i = code.out_begin; i < code.out_end; ++i) {
    const PlaceId p = arcs[i].place;
    set_marking(p, marking_[p] + arcs[i].weight);
  }
  settle();
}

FailRoute PetriNet::fail(TransitionId t, std::string_view code) {
  if (t >= unmet_.size()) {
    throw NetError("fail: unknown transition id " + std::to_string(t));
  }
  if (in_flight_[t] == 0) {
    throw NetError(std::string("fail: transition \"") + name_of(t) +
                   "\" has no started occurrence in flight");
  }
  // A failure is rare: its arcs are read from the transition itself, not the flat code.
  const std::vector<Arc>& arcs = net_->transitions_[t].failure_out(code);
  for (const Arc& a : arcs) {
    if (marking_[a.place] > 0xffffffffu - a.weight) {
      add_tokens(a.place, a.weight, "fail", t);  // throws, nothing moved
    }
  }
  --in_flight_[t];
  --total_in_flight_;
  for (const Net::CapacityCheck& c : net_->capacity_checks_[t]) {
    set_reserved(c.place, reserved_[c.place] - c.out);
  }
  if (arcs.empty()) {
    settle();
    return FailRoute::fault;
  }
  for (const Arc& a : arcs) set_marking(a.place, marking_[a.place] + a.weight);
  settle();
  return FailRoute::fail_arcs;
}

}  // namespace cellvisor::petri
