// User-stated properties on hand-made nets whose answers are known: every CTL operator, the
// corner cases of deadlocks and of no fairness, running() on two-phase tasks, limits, and a
// replay of every counterexample and witness.
#include <gtest/gtest.h>

#include <cellvisor/petri/property.hpp>
#include <nlohmann/json.hpp>
#include <random>

using namespace cellvisor::petri;
using nlohmann::json;

namespace {

Net ring(int n, Tokens tokens = 1) {
  Net net;
  for (int i = 0; i < n; ++i)
    net.add_place({"p" + std::to_string(i), i == 0 ? tokens : 0, {}, false});
  for (int i = 0; i < n; ++i) {
    Transition t;
    t.name = "t" + std::to_string(i) + std::to_string((i + 1) % n);
    t.in = {{static_cast<PlaceId>(i), 1}};
    t.out = {{static_cast<PlaceId>((i + 1) % n), 1}};
    net.add_transition(t);
  }
  return net;
}

// p0 can loop on itself forever (t_loop) or end in `done`, a deadlock.
Net loop_or_end() {
  Net net;
  const PlaceId p0 = net.add_place({"p0", 1, {}, false});
  const PlaceId done = net.add_place({"done", 0, {}, false});
  Transition loop{"t_loop", {{p0, 1}}, {{p0, 1}}, {}, {}, 0, false, {}};
  Transition end{"t_end", {{p0, 1}}, {{done, 1}}, {}, {}, 0, false, {}};
  net.add_transition(loop);
  net.add_transition(end);
  return net;
}

PropertyAnswer check(const Net& net, const json& j, const AnalysisOptions& o = {}) {
  return check_properties(net, {parse_formula(net, j, "/p")}, o).at(0);
}

Verdict verdict(const Net& net, const json& j) {
  return check(net, j).answer.verdict;
}

// Fires the sequence in the engine (a task as start then complete, "x (start)" and "x (fail)"
// as their phases) and returns the marking it ends in, with the tasks still in flight.
struct Replayed {
  Marking marking;
  std::vector<std::uint32_t> in_flight;
};
Replayed replay(const Net& net, const std::vector<std::string>& steps) {
  PetriNet pn(net);
  for (const std::string& s : steps) {
    auto strip = [&](const std::string& suffix) -> std::optional<TransitionId> {
      if (s.size() <= suffix.size() ||
          s.compare(s.size() - suffix.size(), suffix.size(), suffix) != 0)
        return std::nullopt;
      return net.find_transition(s.substr(0, s.size() - suffix.size()));
    };
    if (auto st = strip(" (start)")) {
      pn.start(*st);
    } else if (auto f = strip(" (fail)")) {
      if (pn.in_flight(*f) == 0) pn.start(*f);
      pn.fail(*f);
    } else {
      const auto t = net.find_transition(s);
      if (!t) throw NetError("no transition " + s);
      if (!net.transition(*t).task) {
        pn.fire(*t);
      } else {
        if (pn.in_flight(*t) == 0) pn.start(*t);
        pn.complete(*t);
      }
    }
  }
  Replayed r{pn.marking(), {}};
  for (TransitionId t = 0; t < net.transition_count(); ++t) r.in_flight.push_back(pn.in_flight(t));
  return r;
}

TEST(Property, InvariantHoldsOrFailsWithTheShortestReplayableCounterexample) {
  const Net net = ring(4);
  EXPECT_EQ(verdict(net, {{"invariant", {{"==", {json{{"sum", {"p0", "p1", "p2", "p3"}}}, 1}}}}}),
            Verdict::holds);
  const json p = {{"<=", {"p2", 0}}};
  const PropertyAnswer a = check(net, {{"invariant", p}});
  ASSERT_EQ(a.answer.verdict, Verdict::violated);
  ASSERT_TRUE(a.answer.has_counterexample);
  EXPECT_FALSE(a.witness);
  EXPECT_EQ(a.answer.counterexample, (std::vector<std::string>{"t01", "t12"}));
  const Replayed r = replay(net, a.answer.counterexample);
  EXPECT_FALSE(parse_formula(net, p, "").holds(net, r.marking, r.in_flight));
  EXPECT_EQ(a.answer.reached, (std::vector<std::pair<std::string, Tokens>>{{"p2", 1}}));
}

TEST(Property, PossiblyGivesAShortestWitness) {
  const Net net = ring(5);
  const json p = {{">=", {"p3", 1}}};
  const PropertyAnswer a = check(net, {{"possibly", p}});
  ASSERT_EQ(a.answer.verdict, Verdict::holds);
  EXPECT_TRUE(a.witness);
  EXPECT_EQ(a.answer.counterexample.size(), 3u);
  const Replayed r = replay(net, a.answer.counterexample);
  EXPECT_TRUE(parse_formula(net, p, "").holds(net, r.marking, r.in_flight));
  EXPECT_EQ(verdict(net, {{"EF", {{">=", {"p3", 2}}}}}), Verdict::violated);
}

TEST(Property, NextOperators) {
  const Net net = ring(3);
  EXPECT_EQ(verdict(net, {{"EX", {{"==", {"p1", 1}}}}}), Verdict::holds);
  EXPECT_EQ(verdict(net, {{"AX", {{"==", {"p1", 1}}}}}), Verdict::holds);
  EXPECT_EQ(verdict(net, {{"EX", {{"==", {"p2", 1}}}}}), Verdict::violated);
  const Net le = loop_or_end();
  EXPECT_EQ(verdict(le, {{"EX", {{"==", {"done", 1}}}}}), Verdict::holds);
  EXPECT_EQ(verdict(le, {{"AX", {{"==", {"done", 1}}}}}), Verdict::violated);
  // A deadlock has no next state: EX and AX are false there, whatever they ask.
  EXPECT_EQ(verdict(le, {{"AX", {{"EX", true}}}}), Verdict::violated);
  EXPECT_EQ(verdict(le, {{"EF", {{"not", {{"EX", true}}}}}}), Verdict::holds);
  EXPECT_EQ(verdict(le, {{"EF", {{"AX", true}}}}), Verdict::holds);
  EXPECT_EQ(verdict(le, {{"AG", {{"AX", true}}}}), Verdict::violated);
}

TEST(Property, InevitablyAssumesNoFairness) {
  const Net ringed = ring(3);
  EXPECT_EQ(verdict(ringed, {{"inevitably", {{"==", {"p2", 1}}}}}), Verdict::holds);
  // t_loop may be chosen forever: no fairness makes t_end fire, so `done` is not inevitable,
  // though it is always possible.
  const Net le = loop_or_end();
  const json done = {{"==", {"done", 1}}};
  const PropertyAnswer loops = check(le, {{"inevitably", done}});
  EXPECT_EQ(loops.answer.verdict, Verdict::violated);
  // The counterexample is the loop: t_loop for ever, from step 1.
  EXPECT_EQ(loops.answer.counterexample, (std::vector<std::string>{"t_loop"}));
  EXPECT_NE(loops.answer.detail.find("repeats from step 1"), std::string::npos)
      << loops.answer.detail;
  EXPECT_EQ(verdict(le, {{"possibly", done}}), Verdict::holds);
  EXPECT_EQ(verdict(le, {{"always_possible", done}}), Verdict::holds);
  // A path ending in a deadlock that never saw p ends without p.
  EXPECT_EQ(verdict(le, {{"AF", {{"==", {"p0", 0}}}}}), Verdict::violated);
  Net line;
  const PlaceId a = line.add_place({"a", 1, {}, false});
  const PlaceId b = line.add_place({"b", 0, {}, false});
  line.add_place({"c", 0, {}, false});
  line.add_transition({"ab", {{a, 1}}, {{b, 1}}, {}, {}, 0, false, {}});
  EXPECT_EQ(verdict(line, {{"AF", {{"==", {"b", 1}}}}}), Verdict::holds);
  const PropertyAnswer never = check(line, {{"AF", {{"==", {"c", 1}}}}});
  EXPECT_EQ(never.answer.verdict, Verdict::violated);
  EXPECT_EQ(never.answer.counterexample, (std::vector<std::string>{"ab"}));
  EXPECT_NE(never.answer.detail.find("ends in a deadlock"), std::string::npos)
      << never.answer.detail;
  EXPECT_EQ(never.answer.reached, (std::vector<std::pair<std::string, Tokens>>{{"b", 1}}));
}

TEST(Property, GloballyOnPathsThatLoopOrEndInADeadlock) {
  const Net le = loop_or_end();
  EXPECT_EQ(verdict(le, {{"EG", {{"==", {"p0", 1}}}}}), Verdict::holds);  // loop forever
  EXPECT_EQ(verdict(le, {{"AG", {{"==", {"p0", 1}}}}}), Verdict::violated);
  // The maximal path p0 -> done keeps "p0 + done == 1" all the way to its deadlock.
  EXPECT_EQ(verdict(le, {{"EG", {{"==", {json{{"sum", {"p0", "done"}}}, 1}}}}}), Verdict::holds);
  const Net r = ring(3);
  EXPECT_EQ(verdict(r, {{"EG", {{"==", {"p2", 0}}}}}), Verdict::violated);
  EXPECT_EQ(verdict(r, {{"EG", true}}), Verdict::holds);
  // always_possible fails once the loop is left: back to p0 is impossible from done.
  const PropertyAnswer a = check(le, {{"always_possible", {{"==", {"p0", 1}}}}});
  ASSERT_EQ(a.answer.verdict, Verdict::violated);
  EXPECT_EQ(a.answer.counterexample, (std::vector<std::string>{"t_end"}));
}

TEST(Property, UntilOperators) {
  const Net r = ring(3);
  const json p0 = {{"==", {"p0", 1}}}, p1 = {{"==", {"p1", 1}}}, p2 = {{"==", {"p2", 1}}};
  EXPECT_EQ(verdict(r, {{"EU", {p0, p1}}}), Verdict::holds);
  EXPECT_EQ(verdict(r, {{"EU", {p0, p2}}}), Verdict::violated);  // p1 comes between
  EXPECT_EQ(verdict(r, {{"AU", {json{{"or", {p0, p1}}}, p2}}}), Verdict::holds);
  EXPECT_EQ(verdict(r, {{"AU", {p0, p2}}}), Verdict::violated);
  const Net le = loop_or_end();
  const json lp0 = {{"==", {"p0", 1}}}, done = {{"==", {"done", 1}}};
  EXPECT_EQ(verdict(le, {{"EU", {lp0, done}}}), Verdict::holds);
  EXPECT_EQ(verdict(le, {{"AU", {lp0, done}}}), Verdict::violated);  // the loop never ends
}

// Every top operator's verdict comes with the sequence that shows it, where one exists; each
// is replayed on the engine and the marking it ends in checked against the formula's arguments.
TEST(Property, EveryVerdictThatAPathCanShowComesWithOneThatReplays) {
  const Net r = ring(4);
  auto holds_at_end = [](const Net& net, const PropertyAnswer& a, const json& p) {
    const Replayed end = replay(net, a.answer.counterexample);
    return parse_formula(net, p, "").holds(net, end.marking, end.in_flight);
  };
  const json p1 = {{">=", {"p1", 1}}}, p2 = {{">=", {"p2", 1}}}, p3 = {{">=", {"p3", 1}}};
  const json p01 = {{">=", {json{{"sum", {"p0", "p1"}}}, 1}}};
  struct Case {
    json formula;
    Verdict verdict;
    std::vector<std::string> steps;
    json at_end;  // holds where the sequence ends
  };
  const Case cases[] = {
      {{{"EX", p1}}, Verdict::holds, {"t01"}, p1},
      {{{"AX", p2}}, Verdict::violated, {"t01"}, {{"not", p2}}},
      {{{"EU", {p01, p2}}}, Verdict::holds, {"t01", "t12"}, p2},
      // p0 or p1 until p3 fails at p2, where neither holds.
      {{{"AU", {p01, p3}}}, Verdict::violated, {"t01", "t12"}, {{"not", {{"or", {p01, p3}}}}}},
      // The ring keeps one token for ever: a lasso back to the start.
      {{{"EG", {{"==", {json{{"sum", {"p0", "p1", "p2", "p3"}}}, 1}}}}},
       Verdict::holds,
       {"t01", "t12", "t23", "t30"},
       {{">=", {"p0", 1}}}},
      // not EF p2 fails: the witness of EF p2 is its counterexample.
      {{{"not", {{"EF", p2}}}}, Verdict::violated, {"t01", "t12"}, p2},
      {{{"not", {{"AX", p1}}}}, Verdict::violated, {}, {{">=", {"p0", 1}}}},
  };
  for (const Case& c : cases) {
    const PropertyAnswer a = check(r, c.formula);
    ASSERT_EQ(a.answer.verdict, c.verdict) << c.formula.dump();
    EXPECT_EQ(a.answer.counterexample, c.steps) << c.formula.dump();
    if (c.steps.empty()) {
      // not AX p1 is violated because AX p1 holds: no single path shows that.
      EXPECT_FALSE(a.answer.has_counterexample) << c.formula.dump();
      continue;
    }
    ASSERT_TRUE(a.answer.has_counterexample) << c.formula.dump();
    EXPECT_EQ(a.witness, c.verdict == Verdict::holds) << c.formula.dump();
    EXPECT_TRUE(holds_at_end(r, a, c.at_end)) << c.formula.dump();
  }
  // A[p0 U done] fails on loop_or_end by looping for ever without done.
  const Net le = loop_or_end();
  const PropertyAnswer au = check(le, {{"AU", {json{{"==", {"p0", 1}}}, json{{"==", {"done", 1}}}}}});
  ASSERT_EQ(au.answer.verdict, Verdict::violated);
  EXPECT_EQ(au.answer.counterexample, (std::vector<std::string>{"t_loop"}));
  EXPECT_NE(au.answer.detail.find("repeats from step 1"), std::string::npos) << au.answer.detail;
  // EG (p0 + done == 1) holds along t_end to the deadlock or along the loop; either is shown.
  const PropertyAnswer eg = check(le, {{"EG", {{"==", {json{{"sum", {"p0", "done"}}}, 1}}}}});
  ASSERT_EQ(eg.answer.verdict, Verdict::holds);
  EXPECT_TRUE(eg.witness);
  EXPECT_FALSE(eg.answer.counterexample.empty());
}

TEST(Property, StatePredicatesAndEnabled) {
  const Net le = loop_or_end();
  EXPECT_EQ(verdict(le, {{"enabled", "t_end"}}), Verdict::holds);
  EXPECT_EQ(
      verdict(
          le,
          {{"and", {json{{"enabled", {"t_loop", "t_end"}}}, json{{"not", {{">", {"done", 0}}}}}}}}),
      Verdict::holds);
  EXPECT_EQ(verdict(le, {{"or", {false, json{{"!=", {"p0", 1}}}}}}), Verdict::violated);
  EXPECT_EQ(verdict(le, {{"invariant",
                          {{"or", {json{{"enabled", "t_loop"}}, json{{"==", {"done", 1}}}}}}}}),
            Verdict::holds);
  EXPECT_EQ(verdict(le, {{"invariant", {{"enabled", "t_end"}}}}), Verdict::violated);
  EXPECT_EQ(verdict(le, {{"<", {1, 2}}}), Verdict::holds);
}

TEST(Property, RunningSeesTheTasksInFlight) {
  Net net;
  const PlaceId idle = net.add_place({"robot.idle", 1, {}, true});
  const PlaceId raw = net.add_place({"raw", 2, {}, false});
  const PlaceId held = net.add_place({"robot.holding", 0, {}, false});
  Transition pick{"pick", {{idle, 1}, {raw, 1}}, {{held, 1}}, {}, {}, 0, true, {}};
  Transition drop{"drop", {{held, 1}}, {{idle, 1}}, {}, {}, 0, false, {}};
  net.add_transition(pick);
  net.add_transition(drop);
  // While pick runs the robot is neither idle nor holding: only the two-phase model shows it.
  const json nowhere = {
      {"and", {json{{"==", {"robot.idle", 0}}}, json{{"==", {"robot.holding", 0}}}}}};
  EXPECT_EQ(verdict(net, {{"possibly", nowhere}}), Verdict::violated);
  const PropertyAnswer a =
      check(net, {{"possibly", {{"and", {json{{"running", "pick"}}, nowhere}}}}});
  ASSERT_EQ(a.answer.verdict, Verdict::holds);
  EXPECT_EQ(a.answer.counterexample, (std::vector<std::string>{"pick (start)"}));
  const Replayed r = replay(net, a.answer.counterexample);
  EXPECT_EQ(r.in_flight[0], 1u);
  EXPECT_TRUE(parse_formula(net, {{"running", "pick"}}, "").holds(net, r.marking, r.in_flight));
  EXPECT_EQ(
      verdict(net, {{"invariant", {{"<=", {json{{"sum", {"robot.idle", "robot.holding"}}}, 1}}}}}),
      Verdict::holds);
  EXPECT_NE(check(net, {{"invariant", {{"not", {{"running", "pick"}}}}}})
                .answer.method.find("two phases"),
            std::string::npos);
  try {
    parse_formula(net, {{"running", "drop"}}, "/properties/x");
    FAIL();
  } catch (const PropertyError& e) {
    EXPECT_EQ(e.pointer(), "/properties/x/running");
  }
}

TEST(Property, AStateLimitLeavesOnlyWhatThePartialGraphSettles) {
  // An unbounded net: t_make adds a token to p for ever.
  Net net;
  const PlaceId p = net.add_place({"p", 0, {}, false});
  net.add_transition({"t_make", {}, {{p, 1}}, {}, {}, 0, false, {}});
  AnalysisOptions o;
  o.max_states = 20;
  const PropertyAnswer bad = check(net, {{"invariant", {{"<=", {"p", 5}}}}}, o);
  ASSERT_EQ(bad.answer.verdict, Verdict::violated);
  EXPECT_EQ(bad.answer.counterexample.size(), 6u);
  const PropertyAnswer open = check(net, {{"invariant", {{"<=", {"p", 50}}}}}, o);
  EXPECT_EQ(open.answer.verdict, Verdict::unknown);
  EXPECT_EQ(open.answer.limit, Limit::states);
  EXPECT_NE(open.answer.detail.find("cut short"), std::string::npos);
  EXPECT_EQ(check(net, {{"possibly", {{">=", {"p", 3}}}}}, o).answer.verdict, Verdict::holds);
  EXPECT_EQ(check(net, {{"inevitably", {{">=", {"p", 3}}}}}, o).answer.verdict, Verdict::unknown);
  const auto b = upper_bounds(net, {{p}}, o);
  EXPECT_EQ(b[0].answer.verdict, Verdict::unknown);
  const auto rb = upper_bounds(ring(3, 2), {{0}, {0, 1, 2}});
  EXPECT_EQ(rb[0].bound, 2u);
  EXPECT_EQ(rb[1].bound, 2u);
  EXPECT_EQ(rb[1].answer.verdict, Verdict::holds);
}

TEST(Property, DeviceEventsAreInputsAndTheirPlacesAreNotDecided) {
  // `see` waits for an event kept in `ev`; the model lets it fire whenever `waiting` allows.
  Net net;
  const PlaceId waiting = net.add_place({"waiting", 2, {}, false});
  const PlaceId ev = net.add_place({"events.eye.seen", 0, {}, false});
  const PlaceId seen = net.add_place({"seen", 0, {}, false});
  const TransitionId see =
      net.add_transition({"see", {{waiting, 1}, {ev, 1}}, {{seen, 1}}, {}, {}, 0, false, {}});
  AnalysisOptions o;
  o.inputs.push_back({"event \"seen\" of device \"eye\"", {see}, ev});
  const auto ok = check(net, {{"possibly", {{"==", {"seen", 2}}}}}, o);
  EXPECT_EQ(ok.answer.verdict, Verdict::holds);
  EXPECT_EQ(ok.answer.counterexample, (std::vector<std::string>{"see", "see"}));
  EXPECT_EQ(check(net, {{"possibly", {{"==", {"seen", 2}}}}}).answer.verdict, Verdict::violated);
  const auto open = check(net, {{"invariant", {{"<=", {"events.eye.seen", 1}}}}}, o);
  EXPECT_EQ(open.answer.verdict, Verdict::unknown);
  EXPECT_NE(open.answer.detail.find("keeps event \"seen\" of device \"eye\""), std::string::npos)
      << open.answer.detail;
}

// Ten independent toggles beside a three-step chain that can mark `bad`: 4,096 markings in
// all, of which the stubborn sets keeping `bad` (or q0 and q1) need only a few.
Net toggles_and_a_chain() {
  Net net;
  for (int i = 0; i < 10; ++i) {
    const PlaceId p = net.add_place({"p" + std::to_string(i), 1, {}, false});
    const PlaceId q = net.add_place({"q" + std::to_string(i), 0, {}, false});
    net.add_transition({"on" + std::to_string(i), {{p, 1}}, {{q, 1}}, {}, {}, 0, false, {}});
    net.add_transition({"off" + std::to_string(i), {{q, 1}}, {{p, 1}}, {}, {}, 0, false, {}});
  }
  PlaceId at = net.add_place({"c0", 1, {}, false});
  for (int i = 1; i <= 3; ++i) {
    const PlaceId next = net.add_place({i == 3 ? "bad" : "c" + std::to_string(i), 0, {}, false});
    net.add_transition(
        {"step" + std::to_string(i), {{at, 1}}, {{next, 1}}, {}, {}, 0, false, {}});
    at = next;
  }
  return net;
}

// Ten identical toggles: a property that reads toggles 0 and 1 is the same on every marking
// that permutes the other eight, so the graph up to those symmetries decides what needs no
// firing sequence (an invariant that holds, a "possibly" that does not) on 4 x 9 x 4 = 144
// orbit representatives instead of 4,096 markings, with the full graph's answers; the verdicts
// that need a sequence are found on a graph whose sequences are real.
TEST(Property, SymmetriesFixingTheReadPlacesGiveTheSameAnswersOnFewerStates) {
  const Net net = toggles_and_a_chain();
  AnalysisOptions symmetry;
  symmetry.property_reduction = false;
  AnalysisOptions full = symmetry;
  full.property_symmetry = false;
  const json at_most_two = {{"invariant", {{"<=", {json{{"sum", {"q0", "q1"}}}, 2}}}}};
  const json three_of_two = {{"possibly", {{">=", {json{{"sum", {"q0", "q1"}}}, 3}}}}};
  for (const json& f : {at_most_two, three_of_two}) {
    const PropertyAnswer r = check(net, f, symmetry);
    const PropertyAnswer u = check(net, f, full);
    EXPECT_EQ(r.answer.verdict, u.answer.verdict) << f.dump();
    EXPECT_EQ(u.states, 4096u) << f.dump();
    EXPECT_EQ(r.states, 144u) << f.dump();
    EXPECT_NE(r.answer.method.find("up to symmetry"), std::string::npos) << r.answer.method;
  }
  EXPECT_EQ(check(net, at_most_two, symmetry).answer.verdict, Verdict::holds);
  EXPECT_EQ(check(net, three_of_two, symmetry).answer.verdict, Verdict::violated);
  // A violated invariant and a possibility that holds need their sequence: the full graph's,
  // real and shortest, replayed on the engine.
  const json never_both = {{"invariant", {{"<=", {json{{"sum", {"q0", "q1"}}}, 1}}}}};
  const json bad_reached = {{"possibly", {{">=", {"bad", 1}}}}};
  for (const json& f : {never_both, bad_reached}) {
    const PropertyAnswer r = check(net, f, symmetry);
    const PropertyAnswer u = check(net, f, full);
    EXPECT_EQ(r.answer.verdict, u.answer.verdict) << f.dump();
    EXPECT_EQ(r.answer.counterexample, u.answer.counterexample) << f.dump();
    EXPECT_EQ(r.answer.method.find("symmetry"), std::string::npos) << r.answer.method;
    const Formula p = parse_formula(net, f.begin().value(), "");
    const Replayed end = replay(net, r.answer.counterexample);
    EXPECT_EQ(p.holds(net, end.marking, end.in_flight), r.witness) << f.dump();
  }
  // enabled() reads the places around a transition: not reduced by symmetry.
  const json off_enabled = {{"invariant", {{"not", {{"enabled", "off3"}}}}}};
  EXPECT_EQ(check(net, off_enabled, symmetry).states, 4096u);
}

TEST(Property, StubbornSetsKeepingTheReadPlacesGiveTheSameAnswersOnFewerStates) {
  const Net net = toggles_and_a_chain();
  AnalysisOptions full;
  full.property_reduction = false;
  full.property_symmetry = false;
  const json never_bad = {{"invariant", {{"==", {"bad", 0}}}}};
  const json both_on_then_bad = {
      {"possibly", {{"and", {json{{">=", {"q0", 1}}}, json{{">=", {"q1", 1}}},
                             json{{">=", {"bad", 1}}}}}}}};
  const json at_most_two = {{"invariant", {{"<=", {json{{"sum", {"q0", "q1"}}}, 2}}}}};
  const json off_enabled = {{"invariant", {{"not", {{"enabled", "off3"}}}}}};
  for (const json& f : {never_bad, both_on_then_bad, at_most_two, off_enabled}) {
    const PropertyAnswer r = check(net, f);
    const PropertyAnswer u = check(net, f, full);
    EXPECT_EQ(r.answer.verdict, u.answer.verdict) << f.dump();
    EXPECT_EQ(u.states, 4096u) << f.dump();
    EXPECT_LT(r.states, 200u) << f.dump();
    EXPECT_NE(r.answer.method.find("stubborn sets"), std::string::npos) << r.answer.method;
    if (r.answer.has_counterexample) {
      // A witness satisfies the predicate, a counterexample violates it: replayed on the engine.
      const Formula p = parse_formula(net, f.begin().value(), "");
      const Replayed end = replay(net, r.answer.counterexample);
      EXPECT_EQ(p.holds(net, end.marking, end.in_flight), r.witness) << f.dump();
    }
  }
  EXPECT_EQ(check(net, never_bad).answer.verdict, Verdict::violated);
  EXPECT_EQ(check(net, both_on_then_bad).answer.verdict, Verdict::holds);
  EXPECT_EQ(check(net, at_most_two).answer.verdict, Verdict::holds);
  EXPECT_EQ(check(net, off_enabled).answer.verdict, Verdict::violated);
  // Only the three steps of the chain are needed to show `bad` can be marked.
  EXPECT_EQ(check(net, never_bad).answer.counterexample,
            (std::vector<std::string>{"step1", "step2", "step3"}));
}

// Random small nets (inhibitor arcs, weights, capacities, cycles, tasks with fail arcs):
// every AG and EF answer on the reduced graph is the full graph's, and every sequence replays.
TEST(Property, TheReductionAgreesWithTheFullGraphOnRandomNets) {
  std::mt19937 rng(20261217);
  auto pick = [&](int n) { return static_cast<int>(rng() % static_cast<unsigned>(n)); };
  int decided = 0, reduced_smaller = 0;
  for (int round = 0; round < 300; ++round) {
    Net net;
    const int places = 3 + pick(5);
    for (int i = 0; i < places; ++i) {
      Place pl{"p" + std::to_string(i), static_cast<Tokens>(pick(3) == 0 ? 1 + pick(2) : 0), {},
               false};
      if (pick(5) == 0) pl.capacity = static_cast<Tokens>(1 + pick(2));
      if (pl.capacity && pl.initial > *pl.capacity) pl.initial = *pl.capacity;
      net.add_place(pl);
    }
    const int transitions = 2 + pick(7);
    for (int t = 0; t < transitions; ++t) {
      Transition tr{"t" + std::to_string(t), {}, {}, {}, {}, 0, false, {}};
      const int ins = 1 + pick(2), outs = pick(3);
      for (int k = 0; k < ins; ++k) {
        const auto p = static_cast<PlaceId>(pick(places));
        if (std::none_of(tr.in.begin(), tr.in.end(), [&](const Arc& a) { return a.place == p; }))
          tr.in.push_back({p, static_cast<Tokens>(1 + pick(3) / 2)});
      }
      for (int k = 0; k < outs; ++k) {
        const auto p = static_cast<PlaceId>(pick(places));
        if (std::none_of(tr.out.begin(), tr.out.end(), [&](const Arc& a) { return a.place == p; }))
          tr.out.push_back({p, 1});
      }
      if (pick(4) == 0) tr.inhibit.push_back({static_cast<PlaceId>(pick(places)), 1});
      if (pick(5) == 0) {
        tr.task = true;
        if (pick(2) == 0) tr.fail_out.push_back({static_cast<PlaceId>(pick(places)), 1});
      }
      net.add_transition(tr);
    }
    // A predicate over one or two places, or an enabled(t).
    json pred;
    const std::string a = "p" + std::to_string(pick(places));
    const std::string b = "p" + std::to_string(pick(places));
    switch (pick(3)) {
      case 0: pred = {{">=", {a, 1 + pick(2)}}}; break;
      case 1: pred = {{"<=", {json{{"sum", {a, b}}}, pick(3)}}}; break;
      default: pred = {{"enabled", "t" + std::to_string(pick(transitions))}}; break;
    }
    const json f = pick(2) == 0 ? json{{"invariant", pred}} : json{{"possibly", pred}};
    AnalysisOptions lim;
    lim.max_states = 5000;
    AnalysisOptions full = lim;
    full.property_reduction = false;
    full.property_symmetry = false;
    const PropertyAnswer r = check(net, f, lim);
    const PropertyAnswer u = check(net, f, full);
    if (u.answer.verdict == Verdict::unknown || r.answer.verdict == Verdict::unknown) continue;
    ++decided;
    if (r.states < u.states) ++reduced_smaller;
    ASSERT_EQ(r.answer.verdict, u.answer.verdict) << "round " << round << ": " << f.dump();
    if (r.answer.has_counterexample) {
      const Formula p = parse_formula(net, pred, "");
      const Replayed end = replay(net, r.answer.counterexample);
      EXPECT_EQ(p.holds(net, end.marking, end.in_flight), r.witness)
          << "round " << round << ": " << f.dump();
    }
  }
  EXPECT_GT(decided, 150);
  EXPECT_GT(reduced_smaller, 10);
}

TEST(Property, ErrorsNameThePointer) {
  const Net net = ring(3);
  auto pointer_of = [&](const json& j) {
    try {
      parse_formula(net, j, "/properties/zone");
    } catch (const PropertyError& e) {
      return e.pointer() + " | " + e.what();
    }
    return std::string("accepted");
  };
  EXPECT_EQ(pointer_of({{"invariant", {{"<=", {"nope", 1}}}}}),
            "/properties/zone/invariant/<=/0 | /properties/zone/invariant/<=/0: no place \"nope\"");
  EXPECT_NE(pointer_of({{"enabled", {"t01", "t99"}}}).find("/properties/zone/enabled/1"),
            std::string::npos);
  EXPECT_NE(pointer_of({{"sometimes", true}}).find("unknown operator \"sometimes\""),
            std::string::npos);
  EXPECT_NE(pointer_of({{"EU", {true}}}).find("two formulas"), std::string::npos);
  EXPECT_NE(pointer_of(json::array()).find("expected true, false"), std::string::npos);
  EXPECT_NE(pointer_of({{"<=", {"p0", json(std::uint64_t{1} << 63)}}})
                .find("/properties/zone/<=/1: a constant above"),
            std::string::npos);
  EXPECT_NE(pointer_of({{"<=", {"p0", -(std::int64_t{1} << 50)}}}).find("a constant outside"),
            std::string::npos);
}

TEST(Property, TheJsonFormRoundTrips) {
  const Net net = ring(3);
  const json j = {
      {"AG",
       {{"or", {json{{"<=", {json{{"sum", {"p0", "p1"}}}, 1}}}, json{{"enabled", {"t01"}}}}}}}};
  const Formula f = parse_formula(net, j, "");
  const Formula g = parse_formula(net, formula_to_json(net, f), "");
  EXPECT_EQ(f.to_string(net), g.to_string(net));
  EXPECT_EQ(f.to_string(net), "AG ((p0 + p1 <= 1) or (enabled(t01)))");
}

}  // namespace
