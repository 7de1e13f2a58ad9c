// The light-machining cell is sound for every batch size the tests can afford, and the variant
// where Robot A may take a second workpiece while holding one is caught with the firing
// sequence that shows how.
#include <cellvisor/petri/analysis.hpp>
#include <cellvisor/server/cell.hpp>
#include <gtest/gtest.h>

#include <algorithm>
#include <map>

using namespace cellvisor;
using namespace cellvisor::server;

namespace {

const std::string kCell = std::string(CELLVISOR_SOURCE_DIR) + "/cells/light-machining.json";

petri::AnalysisReport analyse(const Cell& c) {
  petri::AnalysisOptions o;
  o.final_markings = c.finals;
  o.max_seconds = 60;
  return petri::analyze(c.net, o);
}

}  // namespace

TEST(LightMachiningAnalysis, SoundForOneToTenWorkpieces) {
  std::size_t previous_states = 0;
  for (long n = 1; n <= 10; ++n) {
    const Cell c = load_cell(kCell, {{"workpieces", n}});
    const auto r = analyse(c);
    SCOPED_TRACE("workpieces = " + std::to_string(n));
    EXPECT_TRUE(r.state_space.complete);
    EXPECT_EQ(r.bounded.verdict, petri::Verdict::holds);
    EXPECT_EQ(r.deadlock_free.verdict, petri::Verdict::holds) << r.deadlock_free.detail;
    EXPECT_EQ(r.final_reachable.verdict, petri::Verdict::holds) << r.final_reachable.detail;
    EXPECT_EQ(r.resources_safe.verdict, petri::Verdict::holds);
    // With one workpiece there is nothing to shift; otherwise every step can happen.
    EXPECT_EQ(r.dead_transitions, n == 1 ? std::vector<std::string>{"A_shift"} : std::vector<std::string>{});
    EXPECT_GT(r.state_space.states, previous_states);  // more workpieces, more states
    previous_states = r.state_space.states;
    // Each workpiece is conserved: a P-invariant over every workpiece place sums to n.
    bool conserved = false;
    for (const auto& inv : r.structure.p_invariants) {
      bool has_raw = false, has_done = false;
      for (const auto& [place, w] : inv.weights) {
        has_raw |= place == "fixture.raw" && w == 1;
        has_done |= place == "fixture.done" && w == 1;
      }
      conserved |= has_raw && has_done && inv.tokens == n;
    }
    EXPECT_TRUE(conserved);
  }
}

TEST(LightMachiningAnalysis, PickingBeforeTheStageIsFreeDeadlocksAndTheSequenceShowsHow) {
  // The broken variant: Robot A picks the next workpiece as soon as it is idle and reserves the
  // stage only to place it, so it may hold a second workpiece while the first comes back.
  const Cell c = load_cell(kCell, {{"workpieces", 3}},
                           {{"/net/transitions/A_pick_raw/in", Json{{"fixture.raw", 1}, {"fixture.ready", 1}, {"robotA.idle", 1}}},
                            {"/net/transitions/A_place_stage/in", Json{{"robotA.holding", 1}, {"stage.free_A", 1}}}});
  const auto r = analyse(c);
  ASSERT_EQ(r.deadlock_free.verdict, petri::Verdict::violated) << r.to_text();
  const auto& seq = r.deadlock_free.counterexample;
  // Shortest: the first workpiece goes out, Robot A shifts and picks the second, the first
  // comes back to the stage: Robot A holds one and cannot take the other.
  ASSERT_EQ(seq.size(), 8u);
  EXPECT_EQ(seq.back(), "S_to_A");
  EXPECT_EQ(std::count(seq.begin(), seq.end(), "A_pick_raw"), 2);
  EXPECT_EQ(seq.front(), "A_pick_raw");
  std::map<std::string, petri::Tokens> reached(r.deadlock_free.reached.begin(), r.deadlock_free.reached.end());
  EXPECT_EQ(reached["robotA.holding"], 1u);
  EXPECT_EQ(reached["stage.milled_A"], 1u);
  EXPECT_EQ(reached["robotA.idle"], 0u);
}

TEST(LightMachiningAnalysis, APickThatDoesNotTakeRobotAIsAResourceViolation) {
  // Robot A's pick no longer takes Robot A: placing then gives back a robot that was never taken.
  const Cell c = load_cell(kCell, {{"workpieces", 3}},
                           {{"/net/transitions/A_pick_raw/in",
                             Json{{"fixture.raw", 1}, {"fixture.ready", 1}, {"stage.free_A", 1}}}});
  const auto r = analyse(c);
  ASSERT_EQ(r.resources_safe.verdict, petri::Verdict::violated);
  EXPECT_EQ(r.resources_safe.counterexample, (std::vector<std::string>{"A_pick_raw", "A_place_stage"}));
  bool two_robots = false;
  for (const auto& [place, n] : r.resources_safe.reached) two_robots |= place == "robotA.idle" && n >= 2;
  EXPECT_TRUE(two_robots) << r.to_text();
}

namespace {

petri::AnalysisReport analyse_with_properties(const Cell& c) {
  petri::AnalysisOptions o;
  o.final_markings = c.finals;
  o.max_seconds = 120;
  o.properties = c.properties;
  return petri::analyze(c.net, o);
}

const petri::PropertyResult* find(const petri::AnalysisReport& r, const std::string& name) {
  for (const auto& p : r.properties)
    if (p.name == name) return &p;
  return nullptr;
}

}  // namespace

TEST(LightMachiningAnalysis, TheStageZoneAndTheStatedPropertiesAreProved) {
  for (long n : {1L, 4L}) {
    SCOPED_TRACE("workpieces = " + std::to_string(n));
    const Cell c = load_cell(kCell, {{"workpieces", n}});
    ASSERT_EQ(c.properties.size(), 3u);
    const auto r = analyse_with_properties(c);
    ASSERT_EQ(r.properties.size(), 3u);
    for (const char* name : {"stage_still_while_worked", "batch_can_finish", "zone stage"}) {
      const auto* p = find(r, name);
      ASSERT_NE(p, nullptr) << name;
      EXPECT_EQ(p->answer.verdict, petri::Verdict::holds) << name << ": " << p->answer.detail;
    }
    EXPECT_EQ(find(r, "zone stage")->formula,
              "AG (robotA.holding + robotA.returning + robotB.roughed <= 1)");
    EXPECT_NE(find(r, "stage_still_while_worked")->answer.method.find("two phases"),
              std::string::npos);
  }
}

TEST(LightMachiningAnalysis, PickingBeforeTheStageIsFreeBreaksTheStageZoneAndTheStepsShowHow) {
  // The broken variant above: Robot A may carry the next workpiece while Robot B mills one.
  const Cell c = load_cell(
      kCell, {{"workpieces", 3}},
      {{"/net/transitions/A_pick_raw/in",
        Json{{"fixture.raw", 1}, {"fixture.ready", 1}, {"robotA.idle", 1}}},
       {"/net/transitions/A_place_stage/in", Json{{"robotA.holding", 1}, {"stage.free_A", 1}}}});
  const auto r = analyse_with_properties(c);
  const auto* zone = find(r, "zone stage");
  ASSERT_NE(zone, nullptr);
  ASSERT_EQ(zone->answer.verdict, petri::Verdict::violated) << r.to_text();
  ASSERT_TRUE(zone->answer.has_counterexample);
  EXPECT_FALSE(zone->witness);
  const auto& seq = zone->answer.counterexample;
  EXPECT_EQ(seq.front(), "A_pick_raw");
  EXPECT_EQ(seq.back(), "A_pick_raw");  // the second pick while B mills the first
  EXPECT_NE(std::find(seq.begin(), seq.end(), "B_mill"), seq.end());
  // The sequence replays on the engine and ends where the zone holds two.
  petri::PetriNet pn(c.net);
  for (const auto& step : seq) {
    const auto t = c.net.find_transition(step);
    ASSERT_TRUE(t) << step;
    if (c.net.transition(*t).task) {
      pn.start(*t);
      pn.complete(*t);
    } else {
      pn.fire(*t);
    }
  }
  const auto tokens = [&](const char* p) { return pn.tokens(*c.net.find_place(p)); };
  EXPECT_EQ(tokens("robotA.holding") + tokens("robotA.returning") + tokens("robotB.roughed"), 2u);
  EXPECT_NE(r.to_text().find("Property zone stage [AG (robotA.holding + robotA.returning + "
                             "robotB.roughed <= 1)]: violated"),
            std::string::npos)
      << r.to_text();
}

namespace {

// A press whose following errors are routed into press.fault; `recovery` is the recovery
// sub-net's transitions.
std::string faulting_press(const std::string& on_fault, const std::string& recovery) {
  return R"({"cell": "press", "devices": {"press": {"type": "sim_device", "on_fault": )" +
         on_fault + R"(}},
    "net": {"places": {"raw": {"tokens": 2, "kind": "workpiece"}, "done": {"kind": "workpiece"},
                       "redo": {"kind": "workpiece"}, "press.idle": {"tokens": 1, "kind": "resource"},
                       "press.fault": {}, "press.rehome": {}},
            "transitions": {
              "press": {"in": {"raw": 1, "press.idle": 1}, "out": {"done": 1, "press.idle": 1},
                        "do": {"device": "press", "instruction": "press"},
                        "on_failure": {"following_error": {"redo": 1, "press.idle": 1}}},
              "again": {"in": {"redo": 1}, "out": {"raw": 1}},
              "reset": {"in": {"press.fault": 1, "press.idle": 1}, "out": {"press.rehome": 1},
                        "do": {"device": "press", "instruction": "reset_fault"}} )" +
         recovery + R"(},
            "final": [{"done": 2}]}})";
}

petri::AnalysisReport analyse_with_faults(const Cell& c) {
  petri::AnalysisOptions o;
  o.final_markings = c.finals;
  o.max_seconds = 60;
  return petri::analyze(analysed_net(c), o);
}

}  // namespace

// A routed device fault is one more way each step on the device can end (failed into its route,
// or done and then faulted), so the recovery sub-net is explored: one that re-homes the press
// is sound, one that never gives the press back deadlocks, with the fault in the sequence.
TEST(FaultRouteAnalysis, TheRecoverySubNetOfARoutedDeviceFaultIsExplored) {
  const std::string route = R"({"following_error": {"press.fault": 1}})";
  // A fault right after the reset finds the press waiting to be homed: reset it again.
  const std::string home =
      R"(, "home": {"in": {"press.rehome": 1}, "out": {"press.idle": 1},
                    "do": {"device": "press", "instruction": "home"}},
           "reset_again": {"in": {"press.fault": 1, "press.rehome": 1}, "out": {"press.rehome": 1},
                           "do": {"device": "press", "instruction": "reset_fault"}})";
  {
    const Cell c = parse_cell(faulting_press(route, home), "press.json");
    const petri::Net n = analysed_net(c);
    std::vector<std::string> added;
    for (petri::TransitionId t = c.net.transition_count(); t < n.transition_count(); ++t)
      added.push_back(n.transition(t).name);
    EXPECT_EQ(added, (std::vector<std::string>{
                         "press (done, then fault of press: following_error)",
                         "press (fault of press: following_error)",
                         "reset (done, then fault of press: following_error)",
                         "home (done, then fault of press: following_error)",
                         "reset_again (done, then fault of press: following_error)"}));
    // Nothing but the reset starts on the press while its fault waits in press.fault.
    const petri::Transition& press = n.transition(*n.find_transition("press"));
    ASSERT_EQ(press.inhibit.size(), 1u);
    EXPECT_EQ(n.place(press.inhibit[0].place).name, "press.fault");
    EXPECT_TRUE(n.transition(*n.find_transition("reset")).inhibit.empty());
    const auto r = analyse_with_faults(c);
    EXPECT_EQ(r.deadlock_free.verdict, petri::Verdict::holds)
        << r.deadlock_free.detail << ": "
        << ::testing::PrintToString(r.deadlock_free.counterexample);
    EXPECT_EQ(r.final_reachable.verdict, petri::Verdict::holds) << r.final_reachable.detail;
    EXPECT_EQ(r.bounded.verdict, petri::Verdict::holds) << r.bounded.detail;
    EXPECT_EQ(r.resources_safe.verdict, petri::Verdict::holds);
    // The recovery runs only after a fault: explored, it is not dead.
    EXPECT_TRUE(std::find(r.dead_transitions.begin(), r.dead_transitions.end(), "reset") ==
                r.dead_transitions.end());
    // Without the route nothing ever puts a token into press.fault.
    const Cell plain = parse_cell(faulting_press(R"("hold")", home), "press.json");
    const auto p = analyse_with_faults(plain);
    EXPECT_TRUE(std::find(p.dead_transitions.begin(), p.dead_transitions.end(), "reset") !=
                p.dead_transitions.end());
  }
  {
    // The recovery forgets that the press can fault again right after its reset: the press
    // waits to be homed, which cannot start on a faulted press, and the reset needs the press.
    std::string text = faulting_press(route, home);
    text.erase(text.find(R"(,
           "reset_again")"),
               std::string::npos);
    text += R"(}, "final": [{"done": 2}]}})";
    const Cell c = parse_cell(text, "press.json");
    const auto r = analyse_with_faults(c);
    ASSERT_EQ(r.deadlock_free.verdict, petri::Verdict::violated);
    const auto& seq = r.deadlock_free.counterexample;
    EXPECT_TRUE(std::any_of(seq.begin(), seq.end(), [](const std::string& s) {
      return s.find("fault of press: following_error") != std::string::npos;
    })) << r.deadlock_free.detail;
    // The cell's own net, faults left out, is sound: only the fault shows the mistake.
    petri::AnalysisOptions o;
    o.final_markings = c.finals;
    EXPECT_EQ(petri::analyze(c.net, o).deadlock_free.verdict, petri::Verdict::holds);
  }
  {
    // "*" routes every code the device names no rule for: here the task's fail arcs.
    const std::string star = R"({"*": {"press.fault": 1}})";
    std::string text = faulting_press(star, home);
    const std::string on_failure =
        R"("on_failure": {"following_error": {"redo": 1, "press.idle": 1}})";
    text.replace(text.find(on_failure), on_failure.size(),
                 R"("fail": {"redo": 1, "press.idle": 1})");
    const Cell c = parse_cell(text, "press.json");
    const petri::Net n = analysed_net(c);
    EXPECT_TRUE(n.find_transition("press (fault of press: *)").has_value());
    EXPECT_EQ(analyse_with_faults(c).deadlock_free.verdict, petri::Verdict::holds);
  }
}
