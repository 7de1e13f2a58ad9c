#include <gtest/gtest.h>

#include <algorithm>
#include <cellvisor/petri/analysis.hpp>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <random>
#include <set>
#include <string>

using namespace cellvisor::petri;

namespace {

PlaceId place(Net& n, const std::string& name, Tokens initial = 0, bool resource = false) {
  Place p;
  p.name = name;
  p.initial = initial;
  p.resource = resource;
  return n.add_place(std::move(p));
}

TransitionId trans(Net& n, const std::string& name, std::vector<Arc> in, std::vector<Arc> out) {
  Transition t;
  t.name = name;
  t.in = std::move(in);
  t.out = std::move(out);
  return n.add_transition(std::move(t));
}

std::string s(int i) {
  return std::to_string(i);
}

// Dijkstra's philosophers: each takes the left fork, then the right one, eats and puts both
// back. With `fixed`, the last philosopher reaches for the right fork first, which breaks the
// circular wait.
Net philosophers(int n, bool fixed) {
  Net net;
  for (int i = 0; i < n; ++i) {
    place(net, "think" + s(i), 1);
    place(net, "fork" + s(i), 1, true);
    place(net, "one" + s(i));
    place(net, "eat" + s(i));
  }
  auto think = [&](int i) { return *net.find_place("think" + s(i)); };
  auto fork = [&](int i) { return *net.find_place("fork" + s((i + n) % n)); };
  auto one = [&](int i) { return *net.find_place("one" + s(i)); };
  auto eat = [&](int i) { return *net.find_place("eat" + s(i)); };
  for (int i = 0; i < n; ++i) {
    const bool swap = fixed && i == n - 1;
    const PlaceId first = swap ? fork(i + 1) : fork(i);
    trans(net, "take_first" + s(i), {{think(i), 1}, {first, 1}}, {{one(i), 1}});
  }
  for (int i = 0; i < n; ++i) {
    const bool swap = fixed && i == n - 1;
    const PlaceId second = swap ? fork(i) : fork(i + 1);
    trans(net, "take_second" + s(i), {{one(i), 1}, {second, 1}}, {{eat(i), 1}});
    trans(net, "release" + s(i), {{eat(i), 1}}, {{think(i), 1}, {fork(i), 1}, {fork(i + 1), 1}});
  }
  return net;
}

bool has_invariant(const std::vector<Invariant>& v,
                   std::vector<std::pair<std::string, std::int64_t>> want) {
  std::sort(want.begin(), want.end());
  return std::any_of(v.begin(), v.end(), [&](const Invariant& inv) {
    auto w = inv.weights;
    std::sort(w.begin(), w.end());
    return w == want;
  });
}

}  // namespace

TEST(Analysis, PhilosophersDeadlockWithTheShortestCounterexample) {
  const Net net = philosophers(5, false);
  const AnalysisReport r = analyze(net);
  EXPECT_TRUE(r.state_space.complete);
  EXPECT_EQ(r.deadlock_free.verdict, Verdict::violated);
  EXPECT_EQ(r.deadlock_free.method, "reachability graph");
  // All five take their first fork: five firings, one per philosopher, and nothing shorter.
  ASSERT_EQ(r.deadlock_free.counterexample.size(), 5u);
  std::set<std::string> fired(r.deadlock_free.counterexample.begin(),
                              r.deadlock_free.counterexample.end());
  EXPECT_EQ(fired, (std::set<std::string>{"take_first0", "take_first1", "take_first2",
                                          "take_first3", "take_first4"}));
  std::vector<std::pair<std::string, Tokens>> everyone_holds_one;
  for (int i = 0; i < 5; ++i) everyone_holds_one.emplace_back("one" + s(i), 1);
  EXPECT_EQ(r.deadlock_free.reached, everyone_holds_one);
  // The deadlock makes every transition non-live, yet none is dead.
  EXPECT_EQ(r.live.verdict, Verdict::violated);
  EXPECT_EQ(r.no_dead_transitions.verdict, Verdict::holds);
  EXPECT_TRUE(r.dead_transitions.empty());
  // Forks are resources, and each is guarded by a P-invariant.
  EXPECT_EQ(r.resources_safe.verdict, Verdict::holds);
  EXPECT_TRUE(has_invariant(r.structure.p_invariants,
                            {{"fork1", 1}, {"one1", 1}, {"eat1", 1}, {"eat0", 1}}));
  EXPECT_TRUE(r.structure.covered_by_p_invariants);
  EXPECT_EQ(r.bounded.verdict, Verdict::holds);
  for (const PlaceBound& b : r.bounds) {
    EXPECT_EQ(b.bound, Tokens{1}) << b.place;
    EXPECT_TRUE(b.exact);
  }
  // The circular wait shows as a siphon (the forks and the eating states) whose traps are
  // not marked once emptied.
  EXPECT_FALSE(r.structure.siphons.empty());
}

TEST(Analysis, FixedPhilosophersAreDeadlockFreeAndLive) {
  const Net net = philosophers(5, true);
  const AnalysisReport r = analyze(net);
  EXPECT_TRUE(r.state_space.complete);
  EXPECT_EQ(r.deadlock_free.verdict, Verdict::holds);
  EXPECT_TRUE(r.deadlock_free.counterexample.empty());
  EXPECT_EQ(r.live.verdict, Verdict::holds);
  for (const TransitionStatus& t : r.transitions) {
    EXPECT_EQ(t.live, Verdict::holds) << t.name;
    EXPECT_EQ(t.dead, Verdict::violated) << t.name;
  }
  EXPECT_EQ(r.resources_safe.verdict, Verdict::holds);
  EXPECT_EQ(r.final_reachable.verdict, Verdict::not_applicable);
}

TEST(Analysis, ReductionKeepsTheDeadlockAndExploresFewerStates) {
  const Net net = philosophers(6, false);
  AnalysisOptions full;
  full.coverability = false;
  AnalysisOptions reduced = full;
  reduced.reduction = true;
  const AnalysisReport a = analyze(net, full);
  const AnalysisReport b = analyze(net, reduced);
  EXPECT_TRUE(b.state_space.reduced);
  EXPECT_TRUE(b.state_space.complete);
  EXPECT_LT(b.state_space.states, a.state_space.states);
  EXPECT_EQ(b.deadlock_free.verdict, Verdict::violated);
  // The sequence found in the reduced graph is replaced by the shortest one.
  EXPECT_EQ(b.deadlock_free.counterexample.size(), 6u);
  EXPECT_EQ(b.deadlock_free.reached, a.deadlock_free.reached);
  // What the reduction does not preserve is left open rather than guessed.
  EXPECT_EQ(b.live.verdict, Verdict::unknown);
  EXPECT_EQ(b.live.limit, Limit::reduction);
  EXPECT_EQ(to_string(b.live.limit), "the reduction (not preserved by it)");

  const AnalysisReport c = analyze(philosophers(6, true), reduced);
  EXPECT_EQ(c.deadlock_free.verdict, Verdict::holds);
  EXPECT_EQ(c.deadlock_free.method, "reachability graph (stubborn-set reduced)");
}

TEST(Analysis, UnboundedProducerIsRefutedByKarpMiller) {
  Net net;
  const PlaceId idle = place(net, "producer", 1);
  const PlaceId buf = place(net, "buffer");
  const PlaceId used = place(net, "consumed");
  trans(net, "produce", {{idle, 1}}, {{idle, 1}, {buf, 1}});
  trans(net, "consume", {{buf, 2}}, {{used, 1}});
  AnalysisOptions opt;
  opt.max_states = 500;
  const AnalysisReport r = analyze(net, opt);
  EXPECT_FALSE(r.state_space.complete);
  EXPECT_EQ(r.state_space.limit, Limit::states);
  EXPECT_TRUE(r.coverability.built);
  EXPECT_TRUE(r.coverability.complete);
  EXPECT_EQ(r.bounded.verdict, Verdict::violated);
  EXPECT_EQ(r.bounded.method, "coverability tree");
  EXPECT_EQ(r.bounded.counterexample, std::vector<std::string>{"produce"});
  EXPECT_NE(r.bounded.detail.find("\"buffer\""), std::string::npos);
  EXPECT_TRUE(r.bounds[buf].unbounded);
  EXPECT_TRUE(r.bounds[used].unbounded);
  EXPECT_EQ(r.bounds[idle].bound, Tokens{1});
  EXPECT_TRUE(r.bounds[idle].exact);
  // No transition dies (the tree sees both enabled), the producer never stops.
  EXPECT_EQ(r.deadlock_free.verdict, Verdict::unknown);
  EXPECT_EQ(r.deadlock_free.limit, Limit::states);
  EXPECT_TRUE(r.dead_transitions.empty());
}

TEST(Analysis, MutualExclusionIsProvedByAPInvariantWithoutTheStateSpace) {
  Net net;
  const PlaceId mutex = place(net, "mutex", 1, true);
  for (int i = 0; i < 2; ++i) {
    const PlaceId idle = place(net, "idle" + s(i), 1);
    const PlaceId cs = place(net, "critical" + s(i));
    trans(net, "enter" + s(i), {{idle, 1}, {mutex, 1}}, {{cs, 1}});
    trans(net, "leave" + s(i), {{cs, 1}}, {{idle, 1}, {mutex, 1}});
  }
  AnalysisOptions opt;
  opt.max_states = 1;  // the search stops at once
  opt.coverability = false;
  const AnalysisReport r = analyze(net, opt);
  EXPECT_FALSE(r.state_space.complete);
  ASSERT_TRUE(
      has_invariant(r.structure.p_invariants, {{"mutex", 1}, {"critical0", 1}, {"critical1", 1}}));
  for (const Invariant& inv : r.structure.p_invariants) {
    if (inv.weights.size() == 3) {
      EXPECT_EQ(inv.tokens, 1);
    }
  }
  EXPECT_EQ(r.resources_safe.verdict, Verdict::holds);
  EXPECT_EQ(r.resources_safe.method, "P-invariant");
  // mutex + critical0 + critical1 = 1 also bounds each critical section by one.
  EXPECT_EQ(r.bounds[*net.find_place("critical0")].bound, Tokens{1});
  EXPECT_EQ(r.bounded.verdict, Verdict::holds);
  EXPECT_TRUE(has_invariant(r.structure.t_invariants, {{"enter0", 1}, {"leave0", 1}}));

  // And with the full graph: both critical sections are never occupied together.
  const AnalysisReport full = analyze(net);
  EXPECT_TRUE(full.state_space.complete);
  EXPECT_EQ(full.state_space.states, 3u);
  EXPECT_EQ(full.live.verdict, Verdict::holds);
}

TEST(Analysis, ADoubleTokenOnAResourceIsShownWithItsSequence) {
  Net net;
  const PlaceId robot = place(net, "robot.idle", 1, true);
  const PlaceId a = place(net, "a", 1);
  trans(net, "return_twice", {{a, 1}}, {{robot, 1}});
  const AnalysisReport r = analyze(net);
  EXPECT_EQ(r.resources_safe.verdict, Verdict::violated);
  EXPECT_EQ(r.resources_safe.counterexample, std::vector<std::string>{"return_twice"});
  EXPECT_EQ(r.resources_safe.reached,
            (std::vector<std::pair<std::string, Tokens>>{{"robot.idle", 2}}));
}

TEST(Analysis, DeadTransitionIsListed) {
  Net net;
  const PlaceId a = place(net, "a", 1);
  const PlaceId b = place(net, "b");
  const PlaceId never = place(net, "never_marked");
  trans(net, "go", {{a, 1}}, {{b, 1}});
  trans(net, "back", {{b, 1}}, {{a, 1}});
  trans(net, "ghost", {{never, 1}, {a, 1}}, {{b, 1}});
  const AnalysisReport r = analyze(net);
  EXPECT_EQ(r.dead_transitions, std::vector<std::string>{"ghost"});
  EXPECT_EQ(r.no_dead_transitions.verdict, Verdict::violated);
  EXPECT_EQ(r.transitions[2].dead, Verdict::holds);
  EXPECT_EQ(r.transitions[2].live, Verdict::violated);
  EXPECT_EQ(r.transitions[0].live, Verdict::holds);
  EXPECT_EQ(r.live.verdict, Verdict::violated);
  EXPECT_NE(r.live.detail.find("\"ghost\""), std::string::npos);
  EXPECT_EQ(r.deadlock_free.verdict, Verdict::holds);

  // When the graph cannot close (a counter grows forever) the coverability tree still proves
  // it dead, as the net has no inhibitor arcs or capacities.
  Net grow;
  const PlaceId ga = place(grow, "a", 1);
  const PlaceId gb = place(grow, "b");
  const PlaceId count = place(grow, "count");
  const PlaceId gnever = place(grow, "never_marked");
  trans(grow, "go", {{ga, 1}}, {{gb, 1}, {count, 1}});
  trans(grow, "back", {{gb, 1}}, {{ga, 1}});
  trans(grow, "ghost", {{gnever, 1}, {ga, 1}}, {{gb, 1}});
  AnalysisOptions opt;
  opt.max_states = 50;
  const AnalysisReport k = analyze(grow, opt);
  EXPECT_FALSE(k.state_space.complete);
  EXPECT_TRUE(k.coverability.complete);
  EXPECT_EQ(k.dead_transitions, std::vector<std::string>{"ghost"});
  EXPECT_EQ(k.no_dead_transitions.verdict, Verdict::violated);
  EXPECT_EQ(k.no_dead_transitions.method, "coverability tree");
  EXPECT_EQ(k.transitions[0].dead, Verdict::violated);  // seen firing
  EXPECT_TRUE(k.bounds[count].unbounded);
  EXPECT_EQ(k.bounds[gb].bound, Tokens{1});
}

TEST(Analysis, FinalMarkingsAllowTheCellToStop) {
  // Two parts go raw -> done through a robot; stopping with both done is the goal.
  Net net;
  const PlaceId raw = place(net, "raw", 2);
  const PlaceId robot = place(net, "robot", 1, true);
  const PlaceId held = place(net, "held");
  const PlaceId done = place(net, "done");
  const PlaceId scrap = place(net, "scrap");
  trans(net, "pick", {{raw, 1}, {robot, 1}}, {{held, 1}});
  Transition place_t;
  place_t.name = "place";
  place_t.task = true;
  place_t.in = {{held, 1}};
  place_t.out = {{done, 1}, {robot, 1}};
  place_t.fail_out = {{scrap, 1}};  // a failed placement drops the part and loses the robot
  net.add_transition(place_t);

  AnalysisOptions opt;
  opt.final_markings.push_back(PartialMarking::by_name(net, {{"done", 2}}));
  const AnalysisReport r = analyze(net, opt);
  EXPECT_TRUE(r.state_space.complete);
  EXPECT_EQ(r.deadlock_free.verdict, Verdict::violated);
  EXPECT_EQ(r.deadlock_free.counterexample, (std::vector<std::string>{"pick", "place (fail)"}));
  EXPECT_EQ(r.final_reachable.verdict, Verdict::violated);
  EXPECT_EQ(r.final_reachable.counterexample, (std::vector<std::string>{"pick", "place (fail)"}));

  // Without the failure route the only dead marking is the final one.
  Net ok;
  const PlaceId raw2 = place(ok, "raw", 2);
  const PlaceId robot2 = place(ok, "robot", 1, true);
  const PlaceId held2 = place(ok, "held");
  const PlaceId done2 = place(ok, "done");
  trans(ok, "pick", {{raw2, 1}, {robot2, 1}}, {{held2, 1}});
  trans(ok, "place", {{held2, 1}}, {{done2, 1}, {robot2, 1}});
  AnalysisOptions opt2;
  opt2.final_markings.push_back(PartialMarking::by_name(ok, {{"done", 2}, {"robot", 1}}));
  const AnalysisReport q = analyze(ok, opt2);
  EXPECT_EQ(q.deadlock_free.verdict, Verdict::holds);
  EXPECT_EQ(q.final_reachable.verdict, Verdict::holds);
  EXPECT_EQ(q.state_space.states, 5u);
  EXPECT_EQ(q.bounds[done2].bound, Tokens{2});
  EXPECT_THROW(PartialMarking::by_name(ok, {{"nowhere", 1}}), NetError);
}

// A recovery sub-net is part of the net the analysis explores: each failure route is one more
// way the task can end, and a route into a dead end is found with the route named.
TEST(Analysis, FailureRoutesAreExploredWithTheirCodes) {
  auto cell = [](bool give_up_returns_the_robot) {
    Net net;
    const PlaceId raw = place(net, "raw", 1);
    const PlaceId robot = place(net, "robot", 1, true);
    const PlaceId done = place(net, "done");
    const PlaceId retry = place(net, "retry");
    const PlaceId scrap = place(net, "scrap");
    Transition mill;
    mill.name = "mill";
    mill.task = true;
    mill.in = {{raw, 1}, {robot, 1}};
    mill.out = {{done, 1}, {robot, 1}};
    mill.fail_routes = {{"timeout", {{retry, 1}, {robot, 1}}}, {"following_error", {{scrap, 1}}}};
    if (give_up_returns_the_robot) mill.fail_routes[1].out.push_back({robot, 1});
    net.add_transition(mill);
    trans(net, "again", {{retry, 1}}, {{raw, 1}});
    AnalysisOptions opt;
    opt.final_markings.push_back(
        PartialMarking::by_name(net, {{"raw", 0}, {"retry", 0}, {"robot", 1}}));
    return analyze(net, opt);
  };
  const AnalysisReport lost = cell(false);
  EXPECT_EQ(lost.deadlock_free.verdict, Verdict::violated);
  EXPECT_EQ(lost.deadlock_free.counterexample,
            (std::vector<std::string>{"mill (fail: following_error)"}));
  const AnalysisReport sound = cell(true);
  EXPECT_EQ(sound.deadlock_free.verdict, Verdict::holds);
  EXPECT_EQ(sound.final_reachable.verdict, Verdict::holds);
  // The first marking, done, retry (the timeout route's) and scrap (the following error's).
  EXPECT_EQ(sound.state_space.states, 4u);
}

TEST(Analysis, InhibitorsAndCapacitiesShapeTheStateSpace) {
  Net net;
  const PlaceId src = place(net, "src", 1);
  Place buf;
  buf.name = "buf";
  buf.capacity = 3;
  const PlaceId b = net.add_place(buf);
  const PlaceId out = place(net, "out");
  trans(net, "fill", {{src, 1}}, {{src, 1}, {b, 1}});  // unbounded but for the capacity
  Transition drain;
  drain.name = "drain";
  drain.in = {{b, 1}};
  drain.out = {{out, 1}};
  drain.inhibit = {{out, 2}};
  net.add_transition(drain);
  const AnalysisReport r = analyze(net);
  EXPECT_TRUE(r.state_space.complete);
  EXPECT_EQ(r.bounds[b].bound, Tokens{3});
  EXPECT_EQ(r.bounds[out].bound, Tokens{2});
  EXPECT_EQ(r.bounded.verdict, Verdict::holds);
  // fill stays enabled until the buffer is full; then with out = 2 nothing can drain.
  EXPECT_EQ(r.deadlock_free.verdict, Verdict::violated);
  EXPECT_EQ(r.deadlock_free.reached,
            (std::vector<std::pair<std::string, Tokens>>{{"src", 1}, {"buf", 3}, {"out", 2}}));
}

TEST(Analysis, CommonerDecidesAFreeChoiceNetWithoutTheGraph) {
  // A free-choice cycle with a choice: a -> (left | right) -> b -> a.
  Net net;
  const PlaceId a = place(net, "a", 1);
  const PlaceId b = place(net, "b");
  trans(net, "left", {{a, 1}}, {{b, 1}});
  trans(net, "right", {{a, 1}}, {{b, 1}});
  trans(net, "back", {{b, 1}}, {{a, 1}});
  AnalysisOptions opt;
  opt.max_states = 1;
  opt.coverability = false;
  const AnalysisReport r = analyze(net, opt);
  EXPECT_TRUE(r.structure.free_choice);
  EXPECT_TRUE(r.structure.ordinary);
  EXPECT_EQ(r.structure.commoner, Verdict::holds);
  EXPECT_EQ(r.live.verdict, Verdict::holds);
  EXPECT_EQ(r.live.method, "Commoner's theorem (free-choice net)");
  EXPECT_EQ(r.deadlock_free.verdict, Verdict::holds);
  EXPECT_EQ(r.structure.siphons, (std::vector<std::vector<std::string>>{{"a", "b"}}));
  EXPECT_EQ(r.structure.traps, (std::vector<std::vector<std::string>>{{"a", "b"}}));
}

TEST(Analysis, LimitsAndCancellationAreReported) {
  const Net net = philosophers(8, true);
  AnalysisOptions opt;
  opt.max_states = 100;
  opt.coverability = false;
  const AnalysisReport r = analyze(net, opt);
  EXPECT_FALSE(r.state_space.complete);
  EXPECT_EQ(r.state_space.limit, Limit::states);
  EXPECT_EQ(r.live.verdict, Verdict::unknown);
  EXPECT_EQ(r.live.limit, Limit::states);
  EXPECT_FALSE(r.live.proved());

  AnalysisOptions cancel;
  int calls = 0;
  cancel.progress_every = 50;
  cancel.progress = [&](const AnalysisProgress& p) {
    if (p.phase != "reachability") return true;
    ++calls;
    return p.states < 200;
  };
  const AnalysisReport c = analyze(net, cancel);
  EXPECT_GE(calls, 2);
  EXPECT_EQ(c.state_space.limit, Limit::cancelled);
  EXPECT_EQ(c.live.limit, Limit::cancelled);
  // Cancelled means stopped: the siphons and traps that could have proved deadlock freedom
  // (they run after the graph) are cut short too, and say so.
  EXPECT_EQ(c.deadlock_free.verdict, Verdict::unknown);
  EXPECT_EQ(c.deadlock_free.limit, Limit::cancelled);
  EXPECT_EQ(c.structure.siphons_limit, Limit::cancelled);
  EXPECT_EQ(c.structure.traps_limit, Limit::cancelled);
  EXPECT_FALSE(c.coverability.built);
  // The P-invariants ran before the graph and are whole.
  EXPECT_EQ(c.structure.p_invariants_limit, Limit::none);
  EXPECT_TRUE(c.structure.p_invariants_complete);
}

TEST(Analysis, ReportsAsJsonAndText) {
  const Net net = philosophers(3, false);
  const AnalysisReport r = analyze(net);
  const nlohmann::json j = r.to_json();
  EXPECT_EQ(j["properties"]["deadlock_free"]["verdict"], "violated");
  EXPECT_EQ(j["properties"]["deadlock_free"]["proved"], true);
  EXPECT_EQ(j["properties"]["deadlock_free"]["counterexample"]["firing_sequence"].size(), 3u);
  EXPECT_EQ(j["properties"]["deadlock_free"]["counterexample"]["marking"]["one0"], 1);
  EXPECT_EQ(j["state_space"]["states"], r.state_space.states);
  EXPECT_EQ(j["bounds"].size(), net.place_count());
  EXPECT_EQ(j["transitions"].size(), net.transition_count());
  const std::string text = r.to_text();
  EXPECT_NE(text.find("Deadlock-free: violated (proved by reachability graph)"), std::string::npos)
      << text;
  EXPECT_NE(text.find("counterexample: take_first0 -> take_first1 -> take_first2"),
            std::string::npos)
      << text;
  EXPECT_NE(text.find("fork0 + one0 + eat0 + eat2 = 1"), std::string::npos) << text;
}

namespace {

// Small random nets with weights, inhibitor arcs, capacities and failing tasks, kept small
// enough that the full reachability graph closes quickly.
Net random_net(std::mt19937& rng, bool bounded_by_capacities = true) {
  Net n;
  const std::uint32_t np = 2 + rng() % 6;
  const std::uint32_t nt = 1 + rng() % 7;
  for (std::uint32_t p = 0; p < np; ++p) {
    Place pl;
    pl.name = "p" + s(static_cast<int>(p));
    pl.initial = rng() % 3;
    if (bounded_by_capacities) {
      pl.capacity = 1 + rng() % 4;  // keeps every net bounded
      pl.initial = std::min(pl.initial, *pl.capacity);
    }
    n.add_place(pl);
  }
  auto arcs = [&](std::uint32_t k) {
    std::vector<Arc> v;
    for (std::uint32_t i = rng() % (k + 1); i > 0; --i) {
      const PlaceId p = rng() % np;
      if (std::none_of(v.begin(), v.end(), [&](const Arc& a) { return a.place == p; })) {
        v.push_back({p, 1 + static_cast<Tokens>(rng() % 2)});
      }
    }
    return v;
  };
  for (std::uint32_t t = 0; t < nt; ++t) {
    Transition tr;
    tr.name = "t" + s(static_cast<int>(t));
    tr.in = arcs(2);
    tr.out = arcs(2);
    if (bounded_by_capacities && rng() % 4 == 0) tr.inhibit = arcs(1);
    tr.task = rng() % 4 == 0;
    // A failure hands the inputs back (fail arcs are not held back by capacities, so other
    // targets could overfill a place and the graph would not close).
    if (tr.task && !tr.in.empty() && rng() % 2 == 0) tr.fail_out = tr.in;
    n.add_transition(tr);
  }
  return n;
}

// Plays one firing of an analysis counterexample on the engine: a task is started and then
// completed, or failed for "<task> (fail)".
void replay(const Net& net, PetriNet& engine, const std::string& name) {
  const bool fail = name.size() > 7 && name.substr(name.size() - 7) == " (fail)";
  const TransitionId t = *net.find_transition(fail ? name.substr(0, name.size() - 7) : name);
  if (!net.transition(t).task) {
    engine.fire(t);
    return;
  }
  engine.start(t);
  if (fail) {
    engine.fail(t);
  } else {
    engine.complete(t);
  }
}

}  // namespace

TEST(AnalysisProperty, ReductionFindsExactlyTheDeadlocksOfTheFullGraph) {
  std::mt19937 rng(7);
  int with_deadlock = 0;
  for (int round = 0; round < 400; ++round) {
    const Net net = random_net(rng);
    AnalysisOptions full;
    full.coverability = false;
    full.max_states = 50000;
    AnalysisOptions red = full;
    red.reduction = true;
    const AnalysisReport a = analyze(net, full);
    const AnalysisReport b = analyze(net, red);
    ASSERT_TRUE(a.state_space.complete);
    ASSERT_TRUE(b.state_space.complete);
    ASSERT_LE(b.state_space.states, a.state_space.states);
    ASSERT_EQ(a.deadlock_free.verdict, b.deadlock_free.verdict) << "round " << round;
    if (a.deadlock_free.verdict == Verdict::violated) {
      ++with_deadlock;
      // Both give a shortest sequence, so both have the same length.
      ASSERT_EQ(a.deadlock_free.counterexample.size(), b.deadlock_free.counterexample.size())
          << "round " << round;
      // And the sequence leads the engine into that dead marking.
      PetriNet engine(net);
      for (const auto& name : b.deadlock_free.counterexample) {
        ASSERT_NO_THROW(replay(net, engine, name)) << "round " << round << " " << name;
      }
      EXPECT_TRUE(engine.enabled().empty()) << "round " << round;
      std::vector<std::pair<std::string, Tokens>> reached;
      for (PlaceId p = 0; p < net.place_count(); ++p) {
        if (engine.tokens(p) != 0) reached.emplace_back(net.place(p).name, engine.tokens(p));
      }
      EXPECT_EQ(reached, b.deadlock_free.reached) << "round " << round;
    }
  }
  EXPECT_GT(with_deadlock, 50);  // the generator does produce both kinds
  EXPECT_LT(with_deadlock, 390);
}

TEST(AnalysisProperty, InvariantsAnnihilateTheIncidenceMatrix) {
  std::mt19937 rng(11);
  std::size_t seen_p = 0;
  std::size_t seen_t = 0;
  for (int round = 0; round < 200; ++round) {
    const Net net = random_net(rng);
    AnalysisOptions o;
    o.max_states = 10;
    const AnalysisReport r = analyze(net, o);
    // The effect of one firing on a place, by transition name ("(fail)" for the fail route).
    auto effect = [&](const std::string& tname, PlaceId p) {
      const bool fail = tname.size() > 7 && tname.substr(tname.size() - 7) == " (fail)";
      const Transition& t =
          net.transition(*net.find_transition(fail ? tname.substr(0, tname.size() - 7) : tname));
      std::int64_t d = 0;
      for (const Arc& a : t.in) d -= a.place == p ? a.weight : 0;
      for (const Arc& a : fail ? t.fail_out : t.out) d += a.place == p ? a.weight : 0;
      return d;
    };
    for (const Invariant& inv : r.structure.p_invariants) {
      ++seen_p;
      for (TransitionId t = 0; t < net.transition_count(); ++t) {
        std::vector<std::string> routes{net.transition(t).name};
        if (!net.transition(t).fail_out.empty())
          routes.push_back(net.transition(t).name + " (fail)");
        for (const auto& route : routes) {
          std::int64_t sum = 0;
          for (const auto& [pname, w] : inv.weights)
            sum += w * effect(route, *net.find_place(pname));
          ASSERT_EQ(sum, 0) << "round " << round << " " << route;
        }
      }
      for (const auto& [pname, w] : inv.weights) ASSERT_GT(w, 0);
    }
    for (const Invariant& inv : r.structure.t_invariants) {
      ++seen_t;
      for (PlaceId p = 0; p < net.place_count(); ++p) {
        std::int64_t sum = 0;
        for (const auto& [tname, w] : inv.weights) sum += w * effect(tname, p);
        ASSERT_EQ(sum, 0) << "round " << round << " place " << p;
      }
    }
  }
  EXPECT_GT(seen_p, 20u);
  EXPECT_GT(seen_t, 20u);
}

TEST(Analysis, EdgeCasesOfTinyNets) {
  // No places, no transitions: one marking, dead at once.
  const Net empty;
  const AnalysisReport e = analyze(empty);
  EXPECT_EQ(e.state_space.states, 1u);
  EXPECT_TRUE(e.state_space.complete);
  EXPECT_EQ(e.deadlock_free.verdict, Verdict::violated);
  EXPECT_TRUE(e.deadlock_free.has_counterexample);
  EXPECT_TRUE(e.deadlock_free.counterexample.empty());  // the initial marking itself
  EXPECT_EQ(e.bounded.verdict, Verdict::holds);
  EXPECT_TRUE(e.to_json()["properties"]["deadlock_free"].contains("counterexample"));
  EXPECT_NE(e.to_text().find("counterexample: (the initial marking)"), std::string::npos);

  // A source transition fills its place forever.
  Net source;
  const PlaceId p = place(source, "bin");
  trans(source, "arrive", {}, {{p, 1}});
  AnalysisOptions o;
  o.max_states = 100;
  const AnalysisReport s1 = analyze(source, o);
  EXPECT_EQ(s1.bounded.verdict, Verdict::violated);
  EXPECT_EQ(s1.bounded.counterexample, std::vector<std::string>{"arrive"});
  EXPECT_TRUE(s1.bounds[p].unbounded);
  EXPECT_EQ(s1.deadlock_free.verdict, Verdict::holds);  // ordinary, no siphon at all

  // A final marking that is the initial one: stopping at once is allowed.
  Net idle;
  place(idle, "ready", 1);
  AnalysisOptions f;
  f.final_markings.push_back(PartialMarking::by_name(idle, {{"ready", 1}}));
  const AnalysisReport i = analyze(idle, f);
  EXPECT_EQ(i.deadlock_free.verdict, Verdict::holds);
  EXPECT_EQ(i.final_reachable.verdict, Verdict::holds);
  EXPECT_EQ(i.resources_safe.verdict, Verdict::not_applicable);
}

TEST(AnalysisProperty, CoverabilityBoundsMatchTheFullGraph) {
  // With the reduction on, bounds come from the Karp-Miller tree; without it, from the full
  // graph. On bounded nets both must agree exactly.
  std::mt19937 rng(23);
  int compared = 0;
  for (int round = 0; round < 300; ++round) {
    const Net net = random_net(rng);
    AnalysisOptions full;
    full.max_states = 50000;
    AnalysisOptions red = full;
    red.reduction = true;
    const AnalysisReport a = analyze(net, full);
    const AnalysisReport b = analyze(net, red);
    ASSERT_TRUE(a.state_space.complete);
    ASSERT_TRUE(b.coverability.built);
    if (!b.coverability.complete) continue;
    ++compared;
    ASSERT_EQ(b.bounded.verdict, Verdict::holds) << "round " << round;
    for (PlaceId p = 0; p < net.place_count(); ++p) {
      ASSERT_EQ(b.bounds[p].bound, a.bounds[p].bound) << "round " << round << " place " << p;
      ASSERT_EQ(b.bounds[p].method, "coverability tree");
    }
    ASSERT_EQ(a.resources_safe.verdict, b.resources_safe.verdict);
  }
  EXPECT_GT(compared, 250);
}

TEST(AnalysisProperty, KarpMillerAgreesWithTheGraphOnPlainNets) {
  // Without capacities and inhibitors many random nets are unbounded: the tree must call
  // exactly those unbounded whose graph cannot close, and give exact bounds for the others.
  std::mt19937 rng(29);
  int unbounded = 0;
  int bounded = 0;
  for (int round = 0; round < 300; ++round) {
    const Net net = random_net(rng, false);
    AnalysisOptions full;
    full.max_states = 1000;
    const AnalysisReport a = analyze(net, full);
    AnalysisOptions red = full;
    red.reduction = true;
    const AnalysisReport b = analyze(net, red);  // bounds from the tree
    ASSERT_TRUE(b.coverability.complete) << "round " << round;
    if (b.bounded.verdict == Verdict::violated) {
      ++unbounded;
      ASSERT_FALSE(a.state_space.complete) << "round " << round;
      // The sequence really runs on the engine, and repeating its pumping tail grows tokens.
      ASSERT_TRUE(b.bounded.has_counterexample);
      const auto& seq = b.bounded.counterexample;
      std::size_t tail = 0;
      ASSERT_EQ(std::sscanf(b.bounded.detail.c_str(), "repeating the last %zu", &tail), 1);
      ASSERT_GE(seq.size(), tail);
      PetriNet engine(net);
      auto run = [&](const std::string& name) { replay(net, engine, name); };
      for (const auto& name : seq) ASSERT_NO_THROW(run(name)) << "round " << round << " " << name;
      const Marking before = engine.marking();
      for (std::size_t k = seq.size() - tail; k < seq.size(); ++k) ASSERT_NO_THROW(run(seq[k]));
      bool grew = false;
      for (PlaceId p = 0; p < net.place_count(); ++p) {
        ASSERT_GE(engine.tokens(p), before[p]);
        grew = grew || engine.tokens(p) > before[p];
      }
      ASSERT_TRUE(grew) << "round " << round;
      continue;
    }
    ++bounded;
    ASSERT_EQ(b.bounded.verdict, Verdict::holds) << "round " << round;
    if (!a.state_space.complete) continue;  // bounded, but more states than the limit
    for (PlaceId p = 0; p < net.place_count(); ++p) {
      ASSERT_EQ(b.bounds[p].bound, a.bounds[p].bound) << "round " << round << " place " << p;
    }
  }
  EXPECT_GT(unbounded, 30);
  EXPECT_GT(bounded, 30);
}

TEST(Analysis, ANetWithoutTransitionsIsDeadEvenWhenTheGraphIsCutShort) {
  Net net;
  place(net, "p", 1);
  AnalysisOptions o;
  o.max_states = 0;  // not even the initial marking is expanded
  const AnalysisReport r = analyze(net, o);
  EXPECT_FALSE(r.state_space.complete);
  EXPECT_EQ(r.structure.commoner, Verdict::holds);  // {p} is a siphon and a marked trap
  EXPECT_NE(r.deadlock_free.verdict, Verdict::holds);
}

namespace {

// `pieces` identical workpieces, each picked by robot A, placed on the stage, machined (a
// task), unloaded by robot B and put down as done.
Net identical_workpieces(int pieces) {
  Net net;
  const PlaceId ra = place(net, "robotA.idle", 1, true);
  const PlaceId rb = place(net, "robotB.idle", 1, true);
  const PlaceId st = place(net, "stage.free", 1, true);
  for (int i = 0; i < pieces; ++i) {
    const std::string w = "w" + s(i) + ".";
    const PlaceId raw = place(net, w + "raw", 1);
    const PlaceId held_a = place(net, w + "heldA");
    const PlaceId on_stage = place(net, w + "on_stage");
    const PlaceId machined = place(net, w + "machined");
    const PlaceId held_b = place(net, w + "heldB");
    const PlaceId done = place(net, w + "done");
    trans(net, w + "A_pick", {{raw, 1}, {ra, 1}}, {{held_a, 1}});
    trans(net, w + "A_place", {{held_a, 1}, {st, 1}}, {{on_stage, 1}, {ra, 1}});
    Transition m;
    m.name = w + "machine";
    m.task = true;
    m.in = {{on_stage, 1}};
    m.out = {{machined, 1}};
    net.add_transition(m);
    trans(net, w + "B_pick", {{machined, 1}, {rb, 1}}, {{held_b, 1}, {st, 1}});
    trans(net, w + "B_place", {{held_b, 1}}, {{done, 1}, {rb, 1}});
  }
  return net;
}

}  // namespace

TEST(AnalysisSymmetry, IdenticalWorkpiecesAreStoredOncePerOrbit) {
  const int n = 5;
  const Net net = identical_workpieces(n);
  AnalysisOptions full;
  PartialMarking all_done;
  for (int i = 0; i < n; ++i)
    all_done.tokens.emplace_back(*net.find_place("w" + s(i) + ".done"), 1);
  full.final_markings.push_back(all_done);
  AnalysisOptions sym = full;
  sym.symmetry = true;
  const AnalysisReport a = analyze(net, full);
  const AnalysisReport b = analyze(net, sym);
  EXPECT_TRUE(b.state_space.symmetric);
  EXPECT_GT(b.state_space.symmetries, 0u);
  EXPECT_TRUE(b.state_space.complete);
  // One state per orbit: how many pieces are held by A, on the stage (two states), held by B,
  // and how the rest split into raw and done.
  std::size_t orbits = 0;
  for (int ha = 0; ha <= 1; ++ha) {
    for (int stage = 0; stage <= 2; ++stage) {
      for (int hb = 0; hb <= 1; ++hb) orbits += n + 1 - ha - (stage > 0 ? 1 : 0) - hb;
    }
  }
  EXPECT_EQ(b.state_space.states, orbits);
  EXPECT_LT(b.state_space.states * 10, a.state_space.states);
  EXPECT_EQ(b.deadlock_free.verdict, a.deadlock_free.verdict);
  EXPECT_EQ(b.deadlock_free.verdict, Verdict::holds);
  EXPECT_EQ(b.deadlock_free.method, "reachability graph (symmetry reduced)");
  EXPECT_EQ(b.resources_safe.verdict, Verdict::holds);
  EXPECT_EQ(b.no_dead_transitions.verdict, Verdict::holds);
  for (PlaceId p = 0; p < net.place_count(); ++p) {
    EXPECT_EQ(b.bounds[p].bound, a.bounds[p].bound) << net.place(p).name;
    EXPECT_TRUE(b.bounds[p].exact);
  }
  EXPECT_EQ(b.final_reachable.verdict, Verdict::unknown);
  EXPECT_EQ(b.final_reachable.limit, Limit::reduction);
  EXPECT_EQ(b.live.limit, Limit::reduction);

  // A final marking that singles out one workpiece keeps it apart: fewer merges, same answers.
  AnalysisOptions one = sym;
  one.final_markings = {PartialMarking::by_name(net, {{"w0.done", 1}, {"w1.raw", 1}})};
  AnalysisOptions one_full = full;
  one_full.final_markings = one.final_markings;
  const AnalysisReport c = analyze(net, one);
  const AnalysisReport d = analyze(net, one_full);
  EXPECT_GT(c.state_space.states, b.state_space.states);
  EXPECT_EQ(c.deadlock_free.verdict, Verdict::violated);
  EXPECT_EQ(c.deadlock_free.verdict, d.deadlock_free.verdict);
  EXPECT_EQ(c.deadlock_free.counterexample.size(), d.deadlock_free.counterexample.size());
}

TEST(AnalysisSymmetry, PhilosophersKeepTheirDeadlockAndItsShortestSequence) {
  const Net net = philosophers(6, false);
  AnalysisOptions o;
  o.symmetry = true;
  const AnalysisReport r = analyze(net, o);
  const AnalysisReport f = analyze(net);
  EXPECT_TRUE(r.state_space.symmetric);
  EXPECT_LT(r.state_space.states, f.state_space.states);
  EXPECT_EQ(r.deadlock_free.verdict, Verdict::violated);
  EXPECT_EQ(r.deadlock_free.counterexample.size(), 6u);
  EXPECT_EQ(r.deadlock_free.reached, f.deadlock_free.reached);
  for (PlaceId p = 0; p < net.place_count(); ++p) EXPECT_EQ(r.bounds[p].bound, f.bounds[p].bound);
}

TEST(AnalysisSymmetryProperty, RandomSymmetricNetsGiveTheFullGraphsAnswers) {
  std::mt19937 rng(31);
  int reduced = 0;
  int found = 0;
  int small = 0;
  for (int round = 0; round < 150; ++round) {
    // k copies of one random component, all wired alike to a few shared places.
    Net net;
    const std::uint32_t shared = 1 + rng() % 2;
    const std::uint32_t local = 1 + rng() % 3;
    const std::uint32_t trans_per = 2 + rng() % 3;
    const std::uint32_t copies = 2 + rng() % 2;
    for (std::uint32_t i = 0; i < shared; ++i) {
      Place p;
      p.name = "shared" + s(static_cast<int>(i));
      p.initial = rng() % 3;
      p.capacity = 3;
      p.resource = rng() % 2 == 0;
      net.add_place(p);
    }
    std::vector<Tokens> init(local);
    std::vector<Tokens> cap(local);
    for (auto& x : cap) x = 1 + rng() % 2;
    for (std::uint32_t i = 0; i < local; ++i) init[i] = rng() % (cap[i] + 1);
    struct Proto {
      std::vector<std::pair<std::uint32_t, Tokens>> in, out, inh;  // index < shared: shared place
    };
    std::vector<Proto> protos(trans_per);
    auto pick = [&](std::vector<std::pair<std::uint32_t, Tokens>>& v, std::uint32_t k) {
      for (std::uint32_t j = rng() % (k + 1); j > 0; --j) {
        const std::uint32_t idx = rng() % (shared + local);
        if (std::none_of(v.begin(), v.end(), [&](const auto& e) { return e.first == idx; })) {
          v.emplace_back(idx, 1 + rng() % 2);
        }
      }
    };
    for (auto& pr : protos) {
      pick(pr.in, 2);
      pick(pr.out, 2);
      if (rng() % 4 == 0) pick(pr.inh, 1);
    }
    for (std::uint32_t c = 0; c < copies; ++c) {
      const PlaceId base = static_cast<PlaceId>(net.place_count());
      for (std::uint32_t i = 0; i < local; ++i) {
        Place p;
        p.name = "c" + s(static_cast<int>(c)) + ".l" + s(static_cast<int>(i));
        p.initial = std::min(init[i], cap[i]);
        p.capacity = cap[i];
        net.add_place(p);
      }
      auto place_of = [&](std::uint32_t idx) { return idx < shared ? idx : base + (idx - shared); };
      for (std::uint32_t t = 0; t < trans_per; ++t) {
        Transition tr;
        tr.name = "c" + s(static_cast<int>(c)) + ".t" + s(static_cast<int>(t));
        for (const auto& [idx, w] : protos[t].in) tr.in.push_back({place_of(idx), w});
        for (const auto& [idx, w] : protos[t].out) tr.out.push_back({place_of(idx), w});
        for (const auto& [idx, w] : protos[t].inh) tr.inhibit.push_back({place_of(idx), w});
        net.add_transition(tr);
      }
    }
    AnalysisOptions full;
    full.coverability = false;
    full.max_states = 20000;
    AnalysisOptions sym = full;
    sym.symmetry = true;
    const AnalysisReport a = analyze(net, full);
    const AnalysisReport b = analyze(net, sym);
    ASSERT_TRUE(a.state_space.complete);
    ASSERT_TRUE(b.state_space.complete);
    ASSERT_LE(b.state_space.states, a.state_space.states);
    reduced += b.state_space.states < a.state_space.states;
    found += b.state_space.symmetries > 0;
    small += a.state_space.states <= 2;
    ASSERT_EQ(a.deadlock_free.verdict, b.deadlock_free.verdict) << "round " << round;
    if (a.deadlock_free.verdict == Verdict::violated) {
      ASSERT_EQ(a.deadlock_free.counterexample.size(), b.deadlock_free.counterexample.size());
    }
    ASSERT_EQ(a.resources_safe.verdict, b.resources_safe.verdict) << "round " << round;
    ASSERT_EQ(a.dead_transitions, b.dead_transitions) << "round " << round;
    for (PlaceId p = 0; p < net.place_count(); ++p) {
      ASSERT_EQ(a.bounds[p].bound, b.bounds[p].bound) << "round " << round << " place " << p;
    }
    // Combined with the stubborn sets the deadlock answer still stands.
    AnalysisOptions both = sym;
    both.reduction = true;
    ASSERT_EQ(analyze(net, both).deadlock_free.verdict, a.deadlock_free.verdict)
        << "round " << round;
  }
  // Nets with one or two markings have nothing to merge; most others do.
  EXPECT_GT(reduced, (150 - small) * 2 / 3) << found << " with symmetries, " << small << " tiny";
  EXPECT_GT(found, 140);
}

TEST(AnalysisSymmetry, IsolatedAndAsymmetricPlacesAreHandled) {
  Net net;
  place(net, "spare1", 1);
  place(net, "spare2", 1);
  place(net, "spare3", 2);
  const PlaceId a = place(net, "a", 1);
  const PlaceId b = place(net, "b");
  trans(net, "ab", {{a, 1}}, {{b, 1}});
  trans(net, "ba", {{b, 1}}, {{a, 1}});
  AnalysisOptions o;
  o.symmetry = true;
  const AnalysisReport r = analyze(net, o);
  const AnalysisReport f = analyze(net);
  EXPECT_EQ(r.state_space.states, f.state_space.states);  // nothing reachable to merge
  for (PlaceId p = 0; p < net.place_count(); ++p) EXPECT_EQ(r.bounds[p].bound, f.bounds[p].bound);
  EXPECT_EQ(r.deadlock_free.verdict, Verdict::holds);
}

TEST(AnalysisEdge, TheLargestTokenCountIsACountNotOmega) {
  // 4294967295 tokens on a place is a marking like any other: the coverability tree (built
  // here because the graph is reduced) must not read it as omega.
  Net net;
  const PlaceId big = place(net, "big", 4294967295u);
  const PlaceId a = place(net, "a", 1);
  const PlaceId b = place(net, "b");
  trans(net, "look", {{big, 1}, {a, 1}}, {{big, 1}, {b, 1}});
  trans(net, "back", {{b, 1}}, {{a, 1}});
  AnalysisOptions opt;
  opt.reduction = true;
  const AnalysisReport r = analyze(net, opt);
  ASSERT_TRUE(r.coverability.built);
  EXPECT_TRUE(r.coverability.complete);
  EXPECT_EQ(r.bounded.verdict, Verdict::holds) << r.to_text();
  EXPECT_FALSE(r.bounds[big].unbounded);
  EXPECT_EQ(r.bounds[big].bound, Tokens{4294967295u});
  EXPECT_TRUE(r.bounds[big].exact);
  EXPECT_EQ(r.to_text().find("\"\""), std::string::npos) << r.to_text();
}

TEST(AnalysisEdge, ATokenCountBeyond32BitsIsAnOverflowWithThePlaceNamed) {
  // A bounded net whose one firing would put 2^32 tokens on "full": neither the graph nor the
  // tree may wrap the count, and neither may call it a memory limit.
  Net net;
  const PlaceId full = place(net, "full", 4294967295u);
  const PlaceId one = place(net, "one", 1);
  trans(net, "add", {{one, 1}}, {{full, 1}});
  const AnalysisReport r = analyze(net);
  EXPECT_EQ(r.state_space.limit, Limit::overflow);
  EXPECT_FALSE(r.state_space.complete);
  ASSERT_TRUE(r.coverability.built);
  EXPECT_EQ(r.coverability.limit, Limit::overflow);
  EXPECT_EQ(r.deadlock_free.verdict, Verdict::unknown);
  EXPECT_EQ(r.deadlock_free.limit, Limit::overflow);
  // Bounded it is, by its P-invariant full + one = 2^32, which needs no search.
  EXPECT_EQ(r.bounded.verdict, Verdict::holds);
  EXPECT_EQ(r.bounded.method, "P-invariants");
  const std::string text = r.to_text();
  EXPECT_NE(text.find("cut short by token count overflow"), std::string::npos) << text;
  EXPECT_EQ(text.find("max memory"), std::string::npos) << text;

  // A producer that would pass 2^32 and nothing else to bound it: the answer names the place.
  Net producer;
  const PlaceId idle = place(producer, "idle", 1);
  const PlaceId buffer = place(producer, "buffer", 4294967290u);
  trans(producer, "produce", {{idle, 1}}, {{idle, 1}, {buffer, 1}});
  AnalysisOptions opt;
  opt.coverability = false;
  const AnalysisReport p = analyze(producer, opt);
  EXPECT_EQ(p.state_space.states, 6u);
  EXPECT_EQ(p.bounded.verdict, Verdict::unknown);
  EXPECT_EQ(p.bounded.limit, Limit::overflow);
  EXPECT_EQ(p.bounded.detail,
            "place \"buffer\" would hold more than 4294967295 tokens (token counts are 32 bits; "
            "the search stopped there)");
  EXPECT_EQ(p.bounds[buffer].seen, 4294967295u);
}

namespace {

// One token running round a ring of n places and n transitions.
Net ring(std::uint32_t n) {
  Net net;
  for (std::uint32_t i = 0; i < n; ++i) place(net, "p" + s(static_cast<int>(i)), i == 0 ? 1 : 0);
  for (std::uint32_t i = 0; i < n; ++i) {
    trans(net, "t" + s(static_cast<int>(i)), {{i, 1}}, {{(i + 1) % n, 1}});
  }
  return net;
}

}  // namespace

TEST(AnalysisEdge, AMillionPlaceRingRespectsTheMemoryAndTimeBudgets) {
  const Net net = ring(1'000'000);
  {
    // Compiling the net's actions is under the budget too: 32 MiB do not hold them.
    AnalysisOptions opt;
    opt.max_memory_bytes = std::size_t{32} << 20;
    const AnalysisReport r = analyze(net, opt);
    EXPECT_FALSE(r.state_space.built);
    EXPECT_EQ(r.state_space.limit, Limit::memory);
    for (const Answer* a : {&r.bounded, &r.deadlock_free, &r.live, &r.final_reachable}) {
      EXPECT_EQ(a->verdict, Verdict::unknown);
      EXPECT_EQ(a->limit, Limit::memory);
      EXPECT_NE(a->detail.find("while compiling the net (1000000 places"), std::string::npos)
          << a->detail;
    }
  }
  {
    AnalysisOptions opt;
    opt.max_seconds = 1;
    const AnalysisReport r = analyze(net, opt);
    EXPECT_EQ(r.deadlock_free.verdict, Verdict::unknown);
    EXPECT_EQ(r.deadlock_free.limit, Limit::seconds) << r.to_text();
    EXPECT_EQ(r.live.limit, Limit::seconds);
    // The budget, not the net's size, decides how long it takes (before, compiling alone was
    // O(places x transitions) and ran for minutes).
    EXPECT_LT(r.seconds, 15.0);
  }
}

TEST(AnalysisBudget, EachStructuralPhaseReportsTheLimitThatCutIt) {
  const Net net = philosophers(6, true);
  {
    AnalysisOptions opt;
    opt.max_siphon_steps = 5;
    const AnalysisReport r = analyze(net, opt);
    EXPECT_TRUE(r.state_space.complete);
    EXPECT_EQ(r.structure.siphons_limit, Limit::siphons);
    EXPECT_EQ(r.structure.traps_limit, Limit::siphons);
    EXPECT_FALSE(r.structure.siphons_complete);
    EXPECT_EQ(r.structure.p_invariants_limit, Limit::none);
    EXPECT_EQ(r.structure.t_invariants_limit, Limit::none);
    // The complete graph still decides everything.
    EXPECT_EQ(r.deadlock_free.verdict, Verdict::holds);
    const std::string text = r.to_text();
    EXPECT_NE(text.find("Siphons (cut short by max siphon steps)"), std::string::npos) << text;
    EXPECT_EQ(r.to_json()["structure"]["cut_short"]["siphons"], "max siphon steps");
  }
  {
    AnalysisOptions opt;
    opt.max_invariant_rows = 1;
    const AnalysisReport r = analyze(net, opt);
    EXPECT_EQ(r.structure.p_invariants_limit, Limit::invariants);
    EXPECT_EQ(r.structure.t_invariants_limit, Limit::invariants);
    EXPECT_NE(r.to_text().find("T-invariants (cut short by max invariant rows)"),
              std::string::npos);
  }
  {
    // The Farkas rows of a 300-place ring need more than 200 KiB: the memory budget cuts the
    // invariants, and the graph (300 small states) still completes.
    Net ring;
    for (int i = 0; i < 300; ++i) place(ring, "p" + s(i), i == 0 ? 1 : 0);
    for (int i = 0; i < 300; ++i) {
      trans(ring, "t" + s(i), {{static_cast<PlaceId>(i), 1}},
            {{static_cast<PlaceId>((i + 1) % 300), 1}});
    }
    AnalysisOptions opt;
    opt.max_memory_bytes = 200 << 10;
    const AnalysisReport r = analyze(ring, opt);
    EXPECT_EQ(r.structure.p_invariants_limit, Limit::memory);
    EXPECT_EQ(r.structure.t_invariants_limit, Limit::memory);
    EXPECT_TRUE(r.state_space.complete);
    EXPECT_EQ(r.deadlock_free.verdict, Verdict::holds);
    EXPECT_EQ(r.to_json()["structure"]["cut_short"]["t_invariants"], "max memory");
  }
  {
    // Past a complete graph the costly phases get a deadline of their own.
    AnalysisOptions opt;
    opt.structure_time_factor = 0;
    opt.structure_min_seconds = 0;
    const AnalysisReport r = analyze(net, opt);
    EXPECT_TRUE(r.state_space.complete);
    EXPECT_EQ(r.structure.t_invariants_limit, Limit::seconds);
    EXPECT_EQ(r.structure.siphons_limit, Limit::seconds);
    EXPECT_EQ(r.deadlock_free.verdict, Verdict::holds);
    EXPECT_EQ(r.live.verdict, Verdict::holds);
  }
}

// A sensor event drives `see`: kept in an event place it makes that place unbounded, and either
// way the net can reach a marking where only the event could move it.
TEST(Analysis, DeviceEventsAreInputsTheNetDoesNotControl) {
  Net n;
  const PlaceId waiting = place(n, "waiting", 2), seen = place(n, "seen"), done = place(n, "done"),
                events = place(n, "events.eye.part_seen");
  const TransitionId see = trans(n, "see", {{waiting, 1}, {events, 1}}, {{seen, 1}});
  trans(n, "pick", {{seen, 1}}, {{done, 1}});
  AnalysisOptions o;
  o.final_markings = {PartialMarking::by_name(n, {{"done", 2}})};

  // Without inputs the event place is simply never marked: a deadlock at once.
  const AnalysisReport plain = analyze(n, o);
  EXPECT_EQ(plain.deadlock_free.verdict, Verdict::violated);
  EXPECT_EQ(plain.waits_for_inputs.verdict, Verdict::not_applicable);

  o.inputs = {Input{"event part_seen of device eye", {see}, events}};
  const AnalysisReport r = analyze(n, o);
  EXPECT_EQ(r.deadlock_free.verdict, Verdict::holds) << r.to_text();
  EXPECT_EQ(r.final_reachable.verdict, Verdict::holds) << r.to_text();
  EXPECT_EQ(r.bounded.verdict, Verdict::violated);
  EXPECT_EQ(r.bounded.method, "uncontrolled input");
  EXPECT_NE(r.bounded.detail.find("place events.eye.part_seen keeps event part_seen of device eye"),
            std::string::npos)
      << r.bounded.detail;
  EXPECT_TRUE(r.bounds[events].unbounded);
  EXPECT_FALSE(r.bounds[waiting].unbounded);
  ASSERT_EQ(r.waits_for_inputs.verdict, Verdict::violated) << r.to_text();
  EXPECT_TRUE(r.waits_for_inputs.has_counterexample);
  EXPECT_TRUE(r.waits_for_inputs.counterexample.empty());  // the initial marking already waits
  EXPECT_NE(r.waits_for_inputs.detail.find("\"see\" waits for event part_seen of device eye"),
            std::string::npos);
  EXPECT_NE(r.to_text().find("Never waits only for device events: violated"), std::string::npos)
      << r.to_text();

  // Without a place (the drop or fault rule) nothing grows, but the net still waits.
  o.inputs[0].place.reset();
  Net dropped;
  place(dropped, "waiting", 2), place(dropped, "seen"), place(dropped, "done");
  const TransitionId see2 = trans(dropped, "see", {{waiting, 1}}, {{seen, 1}});
  trans(dropped, "pick", {{seen, 1}}, {{done, 1}});
  o.inputs[0].transitions = {see2};
  const AnalysisReport d = analyze(dropped, o);
  EXPECT_EQ(d.bounded.verdict, Verdict::holds);
  EXPECT_EQ(d.waits_for_inputs.verdict, Verdict::violated);

  // A net where the event transition is never the only way on does not wait for it.
  Net spare;
  const PlaceId a = place(spare, "a", 1), b = place(spare, "b");
  const TransitionId nudge = trans(spare, "nudge", {{a, 1}}, {{b, 1}});
  trans(spare, "move", {{a, 1}}, {{b, 1}});
  trans(spare, "back", {{b, 1}}, {{a, 1}});
  AnalysisOptions so;
  so.inputs = {Input{"event nudge of device eye", {nudge}, std::nullopt}};
  EXPECT_EQ(analyze(spare, so).waits_for_inputs.verdict, Verdict::holds);
}
