#include <gtest/gtest.h>

#include <algorithm>
#include <cellvisor/petri/net.hpp>
#include <random>
#include <string>

using namespace cellvisor::petri;

namespace {

PlaceId place(Net& n, std::string name, Tokens initial = 0, std::optional<Tokens> cap = {}) {
  Place p;
  p.name = std::move(name);
  p.initial = initial;
  p.capacity = cap;
  return n.add_place(std::move(p));
}

TransitionId trans(Net& n, std::string name, std::vector<Arc> in, std::vector<Arc> out,
                   int priority = 0) {
  Transition t;
  t.name = std::move(name);
  t.in = std::move(in);
  t.out = std::move(out);
  t.priority = priority;
  return n.add_transition(std::move(t));
}

TransitionId task(Net& n, std::string name, std::vector<Arc> in, std::vector<Arc> out,
                  std::vector<Arc> fail_out = {}) {
  Transition t;
  t.name = std::move(name);
  t.in = std::move(in);
  t.out = std::move(out);
  t.fail_out = std::move(fail_out);
  t.task = true;
  return n.add_transition(std::move(t));
}

template <class F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const NetError& e) {
    return e.what();
  }
  return "<no NetError>";
}

// An independent statement of the enabling rule, recomputed from nothing but the marking and
// the started task occurrences: the reference the incremental engine is checked against.
std::vector<TransitionId> enabled_from_scratch(const Net& net, const Marking& m,
                                               const std::vector<std::uint32_t>& in_flight) {
  std::vector<std::uint64_t> reserved(net.place_count(), 0);
  for (TransitionId t = 0; t < net.transition_count(); ++t) {
    for (const Arc& a : net.transition(t).out) {
      if (net.place(a.place).capacity) reserved[a.place] += std::uint64_t{a.weight} * in_flight[t];
    }
  }
  std::vector<TransitionId> out;
  for (TransitionId t = 0; t < net.transition_count(); ++t) {
    const Transition& tr = net.transition(t);
    bool ok = true;
    for (const Arc& a : tr.in) ok = ok && m[a.place] >= a.weight;
    for (const Arc& a : tr.inhibit) ok = ok && m[a.place] < a.weight;
    for (const Arc& a : tr.out) {
      const auto& cap = net.place(a.place).capacity;
      if (!cap) continue;
      std::int64_t consumed = 0;
      for (const Arc& b : tr.in) {
        if (b.place == a.place) consumed = b.weight;
      }
      const std::int64_t after = std::int64_t{m[a.place]} +
                                 static_cast<std::int64_t>(reserved[a.place]) - consumed + a.weight;
      ok = ok && after <= std::int64_t{*cap};
    }
    if (ok) out.push_back(t);
  }
  std::stable_sort(out.begin(), out.end(), [&](TransitionId a, TransitionId b) {
    return net.transition(a).priority > net.transition(b).priority;
  });
  return out;
}

// Up to `count` arcs, each to a place drawn by `draw_place` (one drawn again is skipped) with a
// weight from 1 to max_weight.
template <class DrawPlace>
std::vector<Arc> random_arcs(std::mt19937& rng, std::uint32_t count, Tokens max_weight,
                             DrawPlace draw_place) {
  std::vector<Arc> v;
  for (std::uint32_t i = 0; i < count; ++i) {
    const PlaceId p = draw_place();
    if (std::any_of(v.begin(), v.end(), [&](const Arc& a) { return a.place == p; })) continue;
    v.push_back({p, 1 + static_cast<Tokens>(rng() % max_weight)});
  }
  return v;
}

}  // namespace

TEST(PetriNetValidation, RejectsBadPlacesNamingThem) {
  Net n;
  place(n, "raw", 2, 4);
  EXPECT_EQ(error_of([&] { place(n, "raw"); }), "place \"raw\": duplicate name");
  EXPECT_EQ(error_of([&] { place(n, "tray", 5, 3); }),
            "place \"tray\": initial tokens 5 exceed the capacity 3");
  EXPECT_EQ(error_of([&] { place(n, ""); }), "place #1: the name is empty");
  EXPECT_EQ(n.place_count(), 1u);
}

TEST(PetriNetValidation, RejectsBadTransitionsNamingThem) {
  Net n;
  const PlaceId a = place(n, "a", 1);
  const PlaceId b = place(n, "b");
  trans(n, "move", {{a, 1}}, {{b, 1}});
  EXPECT_EQ(error_of([&] {
              trans(n, "move", {{a, 1}}, {});
            }),
            "transition \"move\": duplicate name");
  EXPECT_EQ(error_of([&] {
              trans(n, "lost", {{7, 1}}, {});
            }),
            "transition \"lost\": input arc #0 names unknown place id 7 (the net has 2 places)");
  EXPECT_EQ(error_of([&] {
              trans(n, "light", {{a, 0}}, {});
            }),
            "transition \"light\": input arc to place \"a\" has weight 0");
  EXPECT_EQ(error_of([&] {
              trans(n, "light", {}, {{b, 0}});
            }),
            "transition \"light\": output arc to place \"b\" has weight 0");
  EXPECT_EQ(error_of([&] {
              trans(n, "twice", {{a, 1}, {a, 2}}, {});
            }),
            "transition \"twice\": place \"a\" appears twice among its input arcs (use one arc "
            "with the summed weight)");
  Transition t;
  t.name = "plain";
  t.in = {{a, 1}};
  t.fail_out = {{b, 1}};
  EXPECT_EQ(error_of([&] { n.add_transition(t); }),
            "transition \"plain\": fail arcs are declared but it is not a task (only tasks can "
            "fail)");
  t.name = "inh";
  t.fail_out.clear();
  t.inhibit = {{9, 1}};
  EXPECT_NE(error_of([&] { n.add_transition(t); }).find("inhibitor arc #0 names unknown place"),
            std::string::npos);
  EXPECT_EQ(n.transition_count(), 1u);
  EXPECT_EQ(n.find_transition("move"), TransitionId{0});
  EXPECT_EQ(n.find_transition("light"), std::nullopt);
  EXPECT_EQ(n.find_place("b"), PlaceId{1});
}

TEST(PetriNetValidation, MarkingOfTheWrongSizeIsRefused) {
  Net n;
  place(n, "a");
  EXPECT_THROW(PetriNet(n, Marking{1, 2}), NetError);
}

TEST(PetriNet, WeightsDecideEnablingAndFiringMovesTokens) {
  Net n;
  const PlaceId a = place(n, "a", 3);
  const PlaceId b = place(n, "b");
  const TransitionId t = trans(n, "t", {{a, 2}}, {{b, 5}});
  PetriNet pn(n);
  EXPECT_TRUE(pn.is_enabled(t));
  pn.fire(t);
  EXPECT_EQ(pn.tokens(a), 1u);
  EXPECT_EQ(pn.tokens(b), 5u);
  EXPECT_FALSE(pn.is_enabled(t));
  EXPECT_TRUE(pn.enabled().empty());
  EXPECT_EQ(pn.next_enabled(), std::nullopt);
  EXPECT_EQ(error_of([&] { pn.fire(t); }), "fire: transition \"t\" is not enabled");
  EXPECT_EQ(pn.tokens(a), 1u);  // a refused firing changes nothing
}

TEST(PetriNet, InhibitorArcEnablesOnlyBelowItsWeight) {
  Net n;
  const PlaceId src = place(n, "src", 5);
  const PlaceId buf = place(n, "buf");
  Transition fill;
  fill.name = "fill";
  fill.in = {{src, 1}};
  fill.out = {{buf, 1}};
  fill.inhibit = {{buf, 2}};  // fill while the buffer holds fewer than 2
  const TransitionId t = n.add_transition(fill);
  PetriNet pn(n);
  pn.fire(t);
  EXPECT_TRUE(pn.is_enabled(t));
  pn.fire(t);
  EXPECT_EQ(pn.tokens(buf), 2u);
  EXPECT_FALSE(pn.is_enabled(t));
  EXPECT_EQ(pn.tokens(src), 3u);
}

TEST(PetriNet, InhibitorReleasedByAConsumer) {
  Net n;
  const PlaceId src = place(n, "src", 5);
  const PlaceId buf = place(n, "buf");
  const PlaceId sink = place(n, "sink");
  Transition fill;
  fill.name = "fill";
  fill.in = {{src, 1}};
  fill.out = {{buf, 1}};
  fill.inhibit = {{buf, 1}};
  const TransitionId f = n.add_transition(fill);
  const TransitionId d = trans(n, "drain", {{buf, 1}}, {{sink, 1}});
  PetriNet pn(n);
  EXPECT_EQ(pn.enabled(), std::vector<TransitionId>{f});
  pn.fire(f);
  EXPECT_EQ(pn.enabled(), std::vector<TransitionId>{d});
  pn.fire(d);
  EXPECT_EQ(pn.enabled(), std::vector<TransitionId>{f});
}

TEST(PetriNet, CapacityCountsWhatTheTransitionTakesAndGives) {
  Net n;
  const PlaceId src = place(n, "src", 10);
  const PlaceId tray = place(n, "tray", 1, 3);
  const PlaceId out = place(n, "out");
  const TransitionId load2 = trans(n, "load2", {{src, 2}}, {{tray, 2}});
  // Takes one from the full tray and puts two back: M - 1 + 2 <= 3 needs M <= 2.
  const TransitionId swap = trans(n, "swap", {{tray, 1}}, {{tray, 2}});
  const TransitionId unload = trans(n, "unload", {{tray, 1}}, {{out, 1}});
  PetriNet pn(n);
  EXPECT_TRUE(pn.is_enabled(load2));  // 1 + 2 <= 3
  EXPECT_TRUE(pn.is_enabled(swap));
  pn.fire(load2);
  EXPECT_EQ(pn.tokens(tray), 3u);
  EXPECT_FALSE(pn.is_enabled(load2));
  EXPECT_FALSE(pn.is_enabled(swap));  // 3 - 1 + 2 > 3
  pn.fire(unload);
  EXPECT_TRUE(pn.is_enabled(swap));  // 2 - 1 + 2 <= 3: the consumer reopened the producer
  EXPECT_FALSE(pn.is_enabled(load2));
  pn.fire(unload);
  EXPECT_TRUE(pn.is_enabled(load2));
}

TEST(PetriNet, TaskCapacityIsReservedAtStart) {
  Net n;
  const PlaceId raw = place(n, "raw", 3);
  const PlaceId done = place(n, "done", 0, 2);
  const PlaceId shipped = place(n, "shipped");
  const TransitionId make = task(n, "make", {{raw, 1}}, {{done, 1}});
  const TransitionId ship = trans(n, "ship", {{done, 1}}, {{shipped, 1}});
  PetriNet pn(n);
  pn.start(make);
  pn.start(make);
  // Two occurrences in flight hold both slots of "done" although it is still empty.
  EXPECT_EQ(pn.tokens(done), 0u);
  EXPECT_FALSE(pn.is_enabled(make));
  pn.complete(make);
  EXPECT_FALSE(pn.is_enabled(make));
  pn.fire(ship);
  EXPECT_TRUE(pn.is_enabled(make));
  pn.complete(make);
  EXPECT_EQ(pn.tokens(done), 1u);
  EXPECT_LE(pn.tokens(done), 2u);
}

TEST(PetriNet, FailingTaskReleasesItsReservation) {
  Net n;
  const PlaceId raw = place(n, "raw", 2);
  const PlaceId done = place(n, "done", 0, 1);
  const TransitionId make = task(n, "make", {{raw, 1}}, {{done, 1}});
  PetriNet pn(n);
  pn.start(make);
  EXPECT_FALSE(pn.is_enabled(make));
  EXPECT_EQ(pn.fail(make), FailRoute::fault);
  EXPECT_TRUE(pn.is_enabled(make));
  EXPECT_EQ(pn.tokens(raw), 1u);  // the failed occurrence's input is gone, nothing produced
  EXPECT_EQ(pn.tokens(done), 0u);
}

TEST(PetriNet, ConflictGoesToPriorityThenDeclarationOrder) {
  Net n;
  const PlaceId shared = place(n, "shared", 1);
  const PlaceId x = place(n, "x");
  const TransitionId first = trans(n, "first", {{shared, 1}}, {{x, 1}});
  const TransitionId second = trans(n, "second", {{shared, 1}}, {{x, 1}});
  const TransitionId urgent = trans(n, "urgent", {{shared, 1}}, {{x, 1}}, 5);
  const TransitionId lazy = trans(n, "lazy", {{shared, 1}}, {{x, 1}}, -1);
  const TransitionId urgent2 = trans(n, "urgent2", {{shared, 1}}, {{x, 1}}, 5);
  PetriNet pn(n);
  EXPECT_EQ(pn.enabled(), (std::vector<TransitionId>{urgent, urgent2, first, second, lazy}));
  EXPECT_EQ(pn.next_enabled(), urgent);
  pn.fire(*pn.next_enabled());
  EXPECT_EQ(pn.tokens(x), 1u);
  EXPECT_TRUE(pn.enabled().empty());
}

TEST(PetriNet, NextEnabledCanAskForTasksOrPlainTransitions) {
  Net n;
  const PlaceId p = place(n, "p", 1);
  const PlaceId q = place(n, "q");
  const TransitionId plain_low = trans(n, "plain_low", {{p, 1}}, {{q, 1}}, -3);
  Transition tk;
  tk.name = "tk";
  tk.in = {{p, 1}};
  tk.out = {{q, 1}};
  tk.task = true;
  tk.priority = 2;
  const TransitionId t = n.add_transition(tk);
  PetriNet pn(n);
  EXPECT_EQ(pn.next_enabled(), t);
  EXPECT_EQ(pn.next_enabled(true), t);
  EXPECT_EQ(pn.next_enabled(false), plain_low);
  EXPECT_EQ(pn.enabled(), (std::vector<TransitionId>{t, plain_low}));
}

TEST(PetriNetTask, TwoPhaseProducesOnCompletion) {
  Net n;
  const PlaceId raw = place(n, "raw", 1);
  const PlaceId idle = place(n, "robot.idle", 1);
  const PlaceId holding = place(n, "robot.holding");
  const TransitionId pick = task(n, "pick", {{raw, 1}, {idle, 1}}, {{holding, 1}});
  PetriNet pn(n);
  EXPECT_EQ(error_of([&] { pn.fire(pick); }),
            "fire: transition \"pick\" is a task; use start() and then complete() or fail()");
  pn.start(pick);
  EXPECT_EQ(pn.tokens(raw), 0u);
  EXPECT_EQ(pn.tokens(idle), 0u);
  EXPECT_EQ(pn.tokens(holding), 0u);
  EXPECT_EQ(pn.in_flight(pick), 1u);
  EXPECT_EQ(pn.total_in_flight(), 1u);
  pn.complete(pick);
  EXPECT_EQ(pn.tokens(holding), 1u);
  EXPECT_EQ(pn.in_flight(pick), 0u);
  EXPECT_EQ(pn.total_in_flight(), 0u);
  EXPECT_EQ(error_of([&] { pn.complete(pick); }),
            "complete: transition \"pick\" has no started occurrence in flight");
  EXPECT_EQ(error_of([&] { pn.fail(pick); }),
            "fail: transition \"pick\" has no started occurrence in flight");
}

TEST(PetriNetTask, StartIsRefusedForPlainAndDisabledTransitions) {
  Net n;
  const PlaceId a = place(n, "a");
  const TransitionId t = trans(n, "plain", {}, {{a, 1}});
  const TransitionId k = task(n, "job", {{a, 1}}, {});
  PetriNet pn(n);
  EXPECT_EQ(error_of([&] { pn.start(t); }),
            "start: transition \"plain\" is not a task; use fire()");
  EXPECT_EQ(error_of([&] { pn.start(k); }), "start: transition \"job\" is not enabled");
  EXPECT_EQ(error_of([&] { pn.fire(99); }), "fire: unknown transition id 99");
}

TEST(PetriNetTask, ConcurrentOccurrencesOfOneTask) {
  // Two robots share one task: the task may be started again while the first occurrence runs,
  // and each completion produces exactly one occurrence's outputs.
  Net n;
  const PlaceId parts = place(n, "parts", 3);
  const PlaceId robots = place(n, "robots.idle", 2);
  const PlaceId done = place(n, "done");
  const TransitionId work = task(n, "work", {{parts, 1}, {robots, 1}}, {{done, 1}, {robots, 1}});
  PetriNet pn(n);
  pn.start(work);
  EXPECT_TRUE(pn.is_enabled(work));
  pn.start(work);
  EXPECT_EQ(pn.in_flight(work), 2u);
  EXPECT_FALSE(pn.is_enabled(work));  // both robots busy although a part is waiting
  EXPECT_EQ(pn.tokens(parts), 1u);
  pn.complete(work);
  EXPECT_EQ(pn.tokens(done), 1u);
  EXPECT_EQ(pn.in_flight(work), 1u);
  EXPECT_TRUE(pn.is_enabled(work));
  pn.start(work);
  EXPECT_EQ(pn.in_flight(work), 2u);
  EXPECT_EQ(pn.tokens(parts), 0u);
  pn.complete(work);
  pn.complete(work);
  EXPECT_EQ(pn.tokens(done), 3u);
  EXPECT_EQ(pn.tokens(robots), 2u);
  EXPECT_EQ(pn.total_in_flight(), 0u);
  EXPECT_THROW(pn.complete(work), NetError);
}

TEST(PetriNetTask, FailRoutesToFailArcsOrReportsAFault) {
  Net n;
  const PlaceId raw = place(n, "raw", 2);
  const PlaceId idle = place(n, "idle", 1);
  const PlaceId ok = place(n, "ok");
  const PlaceId scrap = place(n, "scrap");
  const TransitionId drill =
      task(n, "drill", {{raw, 1}, {idle, 1}}, {{ok, 1}, {idle, 1}}, {{scrap, 1}, {idle, 1}});
  const TransitionId weld = task(n, "weld", {{raw, 1}}, {{ok, 1}});
  PetriNet pn(n);
  pn.start(drill);
  EXPECT_FALSE(pn.is_enabled(drill));
  EXPECT_EQ(pn.fail(drill), FailRoute::fail_arcs);
  EXPECT_EQ(pn.tokens(scrap), 1u);
  EXPECT_EQ(pn.tokens(ok), 0u);
  EXPECT_EQ(pn.tokens(idle), 1u);
  EXPECT_TRUE(pn.is_enabled(drill));
  pn.start(weld);
  EXPECT_EQ(pn.fail(weld), FailRoute::fault);
  EXPECT_EQ(pn.tokens(ok), 0u);
  EXPECT_EQ(pn.tokens(raw), 0u);
  EXPECT_EQ(pn.in_flight(weld), 0u);
}

TEST(PetriNetTask, AFailureGoesByTheRouteOfItsCodeElseByTheFailArcs) {
  Net n;
  const PlaceId raw = place(n, "raw", 3);
  const PlaceId idle = place(n, "idle", 1);
  const PlaceId ok = place(n, "ok");
  const PlaceId retry = place(n, "retry");
  const PlaceId scrap = place(n, "scrap");
  Transition t;
  t.name = "mill";
  t.task = true;
  t.in = {{raw, 1}, {idle, 1}};
  t.out = {{ok, 1}, {idle, 1}};
  t.fail_out = {{scrap, 1}, {idle, 1}};
  t.fail_routes = {{"timeout", {{retry, 1}, {idle, 1}}}};
  const TransitionId mill = n.add_transition(t);
  EXPECT_EQ(&n.transition(mill).failure_out("timeout"), &n.transition(mill).fail_routes[0].out);
  EXPECT_EQ(&n.transition(mill).failure_out("following_error"), &n.transition(mill).fail_out);
  PetriNet pn(n);
  pn.start(mill);
  EXPECT_EQ(pn.fail(mill, "timeout"), FailRoute::fail_arcs);
  EXPECT_EQ(pn.tokens(retry), 1u);
  EXPECT_EQ(pn.tokens(scrap), 0u);
  EXPECT_EQ(pn.tokens(idle), 1u);
  pn.start(mill);
  EXPECT_EQ(pn.fail(mill, "following_error"), FailRoute::fail_arcs);  // no route: the fail arcs
  EXPECT_EQ(pn.tokens(scrap), 1u);
  EXPECT_EQ(pn.tokens(retry), 1u);

  // Only a route and no fail arcs: another code is not routed into the net.
  Net m;
  const PlaceId a = place(m, "a", 1);
  const PlaceId b = place(m, "b");
  const PlaceId c = place(m, "c");
  Transition u;
  u.name = "go";
  u.task = true;
  u.in = {{a, 1}};
  u.out = {{b, 1}};
  u.fail_routes = {{"timeout", {{c, 1}}}};
  const TransitionId go = m.add_transition(u);
  PetriNet pm(m);
  pm.start(go);
  EXPECT_EQ(pm.fail(go, "refused"), FailRoute::fault);
  EXPECT_EQ(pm.tokens(c), 0u);
}

TEST(PetriNetValidation, FailureRoutesAreCheckedNamingTheTransitionAndCode) {
  Net n;
  const PlaceId a = place(n, "a", 1);
  const PlaceId b = place(n, "b");
  Transition t;
  t.name = "go";
  t.task = true;
  t.in = {{a, 1}};
  t.out = {{b, 1}};
  t.fail_routes = {{"timeout", {{b, 1}}}, {"timeout", {{a, 1}}}};
  EXPECT_EQ(error_of([&] { n.add_transition(t); }),
            "transition \"go\": two routes for failure code \"timeout\"");
  t.fail_routes = {{"timeout", {}}};
  EXPECT_EQ(error_of([&] { n.add_transition(t); }),
            "transition \"go\": the route for failure code \"timeout\" produces nothing");
  t.fail_routes = {{"", {{b, 1}}}};
  EXPECT_EQ(error_of([&] { n.add_transition(t); }),
            "transition \"go\": a failure route without a code");
  t.fail_routes = {{"timeout", {{7, 1}}}};
  EXPECT_NE(error_of([&] { n.add_transition(t); }).find("names unknown place"), std::string::npos);
  t.fail_routes = {{"timeout", {{b, 1}}}};
  t.task = false;
  EXPECT_EQ(error_of([&] { n.add_transition(t); }),
            "transition \"go\": fail arcs are declared but it is not a task (only tasks can "
            "fail)");
  EXPECT_EQ(n.transition_count(), 0u);
}

TEST(PetriNetLarge, RingOfTenThousandTransitions) {
  // 10,000 places in a ring, one transition between each neighbour pair, 100 tokens spread
  // around; the token count is conserved and the incremental set matches a recomputation.
  constexpr std::uint32_t kN = 10000;
  Net n;
  for (std::uint32_t i = 0; i < kN; ++i) place(n, "p" + std::to_string(i), i % 100 == 0 ? 1 : 0);
  for (std::uint32_t i = 0; i < kN; ++i) {
    trans(n, "t" + std::to_string(i), {{i, 1}}, {{(i + 1) % kN, 1}}, static_cast<int>(i % 3));
  }
  PetriNet pn(n);
  EXPECT_EQ(pn.enabled().size(), 100u);
  std::vector<std::uint32_t> fired(kN, 0);
  for (int step = 0; step < 200000; ++step) {
    const auto t = pn.next_enabled();
    ASSERT_TRUE(t.has_value());
    // No enabled transition outranks the chosen one.
    ASSERT_EQ(*t, pn.enabled().front()) << "step " << step;
    pn.fire(*t);
    ++fired[*t];
    if (step % 20000 == 0) {
      ASSERT_EQ(pn.enabled(),
                enabled_from_scratch(n, pn.marking(), std::vector<std::uint32_t>(kN)));
    }
  }
  std::uint64_t total = 0;
  for (Tokens k : pn.marking()) total += k;
  EXPECT_EQ(total, 100u);
  EXPECT_EQ(pn.enabled(), enabled_from_scratch(n, pn.marking(), std::vector<std::uint32_t>(kN)));
}

TEST(PetriNetProperty, IncrementalEnabledSetEqualsRecomputation) {
  std::mt19937 rng(20261213);
  for (int round = 0; round < 300; ++round) {
    Net n;
    const std::uint32_t np = 2 + rng() % 12;
    const std::uint32_t nt = 1 + rng() % 20;
    for (std::uint32_t p = 0; p < np; ++p) {
      std::optional<Tokens> cap;
      Tokens initial = rng() % 4;
      if (rng() % 3 == 0) {
        cap = 1 + rng() % 4;
        initial = std::min(initial, *cap);
      }
      place(n, "p" + std::to_string(p), initial, cap);
    }
    auto arcs = [&](std::uint32_t max_count) {
      const std::uint32_t count = rng() % (max_count + 1);
      return random_arcs(rng, count, 3, [&] { return static_cast<PlaceId>(rng() % np); });
    };
    for (std::uint32_t t = 0; t < nt; ++t) {
      Transition tr;
      tr.name = "t" + std::to_string(t);
      tr.in = arcs(3);
      tr.out = arcs(3);
      if (rng() % 3 == 0) tr.inhibit = arcs(2);
      tr.priority = static_cast<int>(rng() % 4) - 1;
      tr.task = rng() % 3 == 0;
      if (tr.task && rng() % 2 == 0) tr.fail_out = arcs(2);
      n.add_transition(std::move(tr));
    }
    PetriNet pn(n);
    std::vector<bool> fail_target(np, false);
    for (TransitionId t = 0; t < nt; ++t) {
      for (const Arc& a : n.transition(t).fail_out) fail_target[a.place] = true;
    }
    std::vector<std::uint32_t> in_flight(nt, 0);
    for (int step = 0; step < 200; ++step) {
      const auto expected = enabled_from_scratch(n, pn.marking(), in_flight);
      ASSERT_EQ(pn.enabled(), expected) << "round " << round << " step " << step;
      ASSERT_EQ(pn.next_enabled(),
                expected.empty() ? std::nullopt : std::optional<TransitionId>(expected.front()));
      for (TransitionId t = 0; t < nt; ++t) {
        ASSERT_EQ(pn.is_enabled(t),
                  std::find(expected.begin(), expected.end(), t) != expected.end());
        ASSERT_EQ(pn.in_flight(t), in_flight[t]);
      }
      // Either finish a running task occurrence or begin something enabled.
      std::vector<TransitionId> running;
      for (TransitionId t = 0; t < nt; ++t) {
        if (in_flight[t] > 0) running.push_back(t);
      }
      if (!running.empty() && (expected.empty() || rng() % 2 == 0)) {
        const TransitionId t = running[rng() % running.size()];
        if (rng() % 4 == 0) {
          const FailRoute r = pn.fail(t);
          ASSERT_EQ(r, n.transition(t).fail_out.empty() ? FailRoute::fault : FailRoute::fail_arcs);
        } else {
          pn.complete(t);
        }
        --in_flight[t];
        continue;
      }
      if (expected.empty()) break;
      const TransitionId t = expected[rng() % expected.size()];
      if (n.transition(t).task) {
        pn.start(t);
        ++in_flight[t];
      } else {
        pn.fire(t);
      }
      // Capacities are never exceeded, counting what running tasks will deliver (fail arcs
      // are a fault route and deliberately not held back by capacities).
      for (PlaceId p = 0; p < np; ++p) {
        if (n.place(p).capacity && !fail_target[p]) {
          ASSERT_LE(pn.tokens(p), *n.place(p).capacity);
        }
      }
    }
  }
}

// Nets past one word of ranks (64) and past two levels of them (4,096), run as a dispatch loop
// runs them: mostly the first enabled transition, sometimes another enabled one, sometimes a
// deposit from outside. The first enabled transition, which the engine keeps as it goes, must be
// the first of the recomputed set at every step, and so must the whole set.
TEST(PetriNetProperty, TheFirstEnabledOfALargeNetIsTheFirstOfTheRecomputedSet) {
  std::mt19937 rng(20261224);
  for (const std::uint32_t size : {100u, 700u, 5000u}) {
    for (int round = 0; round < (size > 1000 ? 2 : 6); ++round) {
      Net n;
      const std::uint32_t np = size;
      const std::uint32_t nt = size;
      for (std::uint32_t p = 0; p < np; ++p) {
        std::optional<Tokens> cap;
        Tokens initial = rng() % 3 == 0 ? 1 + rng() % 2 : 0;
        if (rng() % 10 == 0) {
          cap = 2 + rng() % 3;
          initial = std::min(initial, *cap);
        }
        place(n, "p" + std::to_string(p), initial, cap);
      }
      // Arcs near the transition's own place, so tokens flow along and the enabled set moves
      // across the words of ranks.
      auto arcs = [&](std::uint32_t centre, std::uint32_t max_count) {
        const std::uint32_t count = 1 + rng() % max_count;
        return random_arcs(rng, count, 2,
                           [&] { return static_cast<PlaceId>((centre + rng() % 5) % np); });
      };
      for (std::uint32_t t = 0; t < nt; ++t) {
        Transition tr;
        tr.name = "t" + std::to_string(t);
        tr.in = arcs(t, 2);
        tr.out = arcs(t + 1, 2);
        if (rng() % 8 == 0) tr.inhibit = arcs(t + 2, 1);
        tr.priority = static_cast<int>(rng() % 4) - 1;
        tr.task = rng() % 10 == 0;
        n.add_transition(std::move(tr));
      }
      PetriNet pn(n);
      std::vector<std::uint32_t> in_flight(nt, 0);
      const int steps = size > 1000 ? 400 : 1500;
      for (int step = 0; step < steps; ++step) {
        const auto expected = enabled_from_scratch(n, pn.marking(), in_flight);
        ASSERT_EQ(pn.next_enabled(),
                  expected.empty() ? std::nullopt : std::optional<TransitionId>(expected.front()))
            << "size " << size << " round " << round << " step " << step;
        if (step % 50 == 0) {
          ASSERT_EQ(pn.enabled(), expected);
        }
        std::optional<TransitionId> first_task;
        std::optional<TransitionId> first_plain;
        for (TransitionId t : expected) {
          auto& first = n.transition(t).task ? first_task : first_plain;
          if (!first) first = t;
        }
        ASSERT_EQ(pn.next_enabled(true), first_task);
        ASSERT_EQ(pn.next_enabled(false), first_plain);
        std::vector<TransitionId> running;
        for (TransitionId t = 0; t < nt; ++t) {
          if (in_flight[t] > 0) running.push_back(t);
        }
        const std::uint32_t pick = rng() % 10;
        if (!running.empty() && (expected.empty() || pick == 0)) {
          const TransitionId t = running[rng() % running.size()];
          pn.complete(t);
          --in_flight[t];
        } else if (expected.empty() || pick == 1) {
          pn.deposit(rng() % np, 1);
        } else {
          // The dispatch loop's choice, and now and then another enabled transition.
          const TransitionId t = pick == 2 ? expected[rng() % expected.size()] : expected.front();
          if (n.transition(t).task) {
            pn.start(t);
            ++in_flight[t];
          } else {
            pn.fire(t);
          }
        }
      }
    }
  }
}

// A firing with two gives whose second would overflow: the first, already given (and with it a
// transition it enabled), is taken back, so the marking and the enabled set are as before.
TEST(PetriNetOverflow, ASecondGiveThatWouldOverflowTakesTheFirstBack) {
  Net net;
  const PlaceId src = place(net, "src", 1);
  const PlaceId a = place(net, "a", 0);
  const PlaceId full = place(net, "full", 4294967295u);
  trans(net, "add", {{src, 1}}, {{a, 1}, {full, 1}}, 2);
  const TransitionId use_a = trans(net, "use_a", {{a, 1}}, {}, 1);
  const TransitionId idle = trans(net, "idle", {{full, 1}}, {{full, 1}}, 0);
  PetriNet pn(net);
  const auto before = pn.enabled();
  ASSERT_EQ(before, (std::vector<TransitionId>{0, idle}));
  EXPECT_EQ(error_of([&] { pn.fire(0); }),
            "fire: transition \"add\" would put 4294967296 tokens on place \"full\" (at most "
            "4294967295)");
  EXPECT_EQ(pn.marking(), (Marking{1, 0, 4294967295u}));
  EXPECT_EQ(pn.enabled(), before);
  EXPECT_FALSE(pn.is_enabled(use_a));
  EXPECT_EQ(pn.next_enabled(), std::optional<TransitionId>(0));
}

TEST(PetriNetOverflow, AFiringPast32BitsIsRefusedWithWordsAndChangesNothing) {
  Net net;
  Place full;
  full.name = "full";
  full.initial = 4294967295u;
  net.add_place(full);
  Place one;
  one.name = "one";
  one.initial = 1;
  net.add_place(one);
  Transition add;
  add.name = "add";
  add.in = {{1, 1}};
  add.out = {{0, 1}};
  net.add_transition(add);
  PetriNet pn(net);
  ASSERT_TRUE(pn.is_enabled(0));
  try {
    pn.fire(0);
    FAIL() << "the count wrapped";
  } catch (const NetError& e) {
    EXPECT_STREQ(e.what(),
                 "fire: transition \"add\" would put 4294967296 tokens on place \"full\" (at most "
                 "4294967295)");
  }
  EXPECT_EQ(pn.tokens(0), 4294967295u);
  EXPECT_EQ(pn.tokens(1), 1u);
  EXPECT_TRUE(pn.is_enabled(0));
}
