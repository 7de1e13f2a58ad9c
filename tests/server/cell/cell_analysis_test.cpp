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
