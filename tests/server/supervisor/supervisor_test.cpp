// The supervisor in process, in virtual time, with the real sim_device plugin loaded from its
// shared library: runs to Complete, holds on failures and timeouts, routes fail arcs, aborts on
// e-stop and faults, retries interrupted steps, and refuses commands that are not valid.
#include <cellvisor/clocks.hpp>
#include "support/virtual_time.hpp"
#include <cellvisor/server/supervisor.hpp>
#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <set>

using namespace cellvisor;
using namespace cellvisor::server;
using packml::Command;
using packml::State;

namespace {

const std::string kPlugin = std::string(CELLVISOR_PLUGIN_DIR) + "/cellvisor_sim_device.so";

class Harness {
 public:
  explicit Harness(const std::string& text, ParameterOverrides params = {},
                   const std::string& file = std::string(CELLVISOR_SOURCE_DIR) +
                                             "/tests/server/supervisor/cell.json",
                   SupervisorOptions options = {}) {
    plugins.load(kPlugin);
    sup = std::make_unique<Supervisor>(io, clock, plugins, parse_cell(text, file, params), options);
    diagnostics = sup->prepare();
    sup->subscribe([this](const Event& e) { events.push_back(e); });
  }

  // Runs ready handlers and advances virtual time until pred holds or nothing is left to do.
  bool run_until(const std::function<bool()>& pred) { return test::run_virtual_until(io, clock, pred); }
  bool run_until_state(State s) {
    return run_until([&] { return sup->state() == s; });
  }
  std::vector<Event> of_kind(const std::string& kind) const {
    std::vector<Event> out;
    for (const auto& e : events)
      if (e.kind == kind) out.push_back(e);
    return out;
  }
  int count(const std::string& kind, const std::string& transition) const {
    int n = 0;
    for (const auto& e : events)
      if (e.kind == kind && e.data.value("transition", "") == transition) ++n;
    return n;
  }

  boost::asio::io_context io;
  VirtualClock clock;
  PluginRegistry plugins;
  std::unique_ptr<Supervisor> sup;
  std::vector<Diagnostic> diagnostics;
  std::vector<Event> events;
};

// A two-step line: press then inspect, N parts, both on sim_devices.
std::string line_cell(const std::string& press_extra = "", const std::string& transition_extra = "",
                      const std::string& extra_places = "",
                      const std::string& finals = R"([{"good": "${parts}"}])") {
  return R"({
    "cell": "line",
    "parameters": {"parts": {"default": 3}},
    "devices": {
      "press": {"type": "sim_device", "on_fault": "abort",
                "instructions": {"press": {"duration_s": 2.0 )" + press_extra + R"(}}},
      "camera": {"type": "sim_device", "instructions": {"inspect": {"duration_s": 1.0}}}
    },
    "net": {
      "places": {
        "raw": {"tokens": "${parts}", "kind": "workpiece"},
        "pressed": {"kind": "workpiece"},
        "good": {"kind": "workpiece"},
        "press.idle": {"tokens": 1, "kind": "resource"},
        "camera.idle": {"tokens": 1, "kind": "resource"} )" + extra_places + R"(
      },
      "transitions": {
        "press": {"in": {"raw": 1, "press.idle": 1}, "out": {"pressed": 1, "press.idle": 1},
                  "do": {"device": "press", "instruction": "press"} )" + transition_extra + R"(},
        "inspect": {"in": {"pressed": 1, "camera.idle": 1}, "out": {"good": 1, "camera.idle": 1},
                    "do": {"device": "camera", "instruction": "inspect"}}
      },
      "final": )" + finals + R"(
    }
  })";
}

void start(Harness& h) {
  h.sup->bring_up();
  ASSERT_TRUE(h.run_until_state(State::Idle));
  ASSERT_TRUE(h.sup->command(Command::Start).ok);
}

}  // namespace

TEST(Supervisor, RunsALineToCompleteInVirtualTime) {
  Harness h(line_cell());
  ASSERT_TRUE(h.diagnostics.empty());
  start(h);
  ASSERT_TRUE(h.run_until_state(State::Complete)) << h.sup->state_reason();
  EXPECT_EQ(h.count("step.complete", "press"), 3);
  EXPECT_EQ(h.count("step.complete", "inspect"), 3);
  // Pressing is the bottleneck: 3 presses of 2 s, then the last inspection of 1 s.
  EXPECT_DOUBLE_EQ(to_seconds(h.sup->clock().now()), 7.0);
  const auto stats = h.sup->statistics();
  EXPECT_EQ(stats.workpieces_done, 3u);
  EXPECT_DOUBLE_EQ(to_seconds(stats.makespan), 7.0);
  EXPECT_DOUBLE_EQ(to_seconds(stats.mean_cycle), 3.0);
  // Sequence numbers have no gaps.
  for (std::size_t i = 0; i < h.events.size(); ++i) EXPECT_EQ(h.events[i].seq, h.events.front().seq + i);
}

TEST(Supervisor, WorkpiecesKeepTheirIdentityThroughTheNet) {
  Harness h(line_cell());
  start(h);
  ASSERT_TRUE(h.run_until_state(State::Complete));
  std::vector<int> pressed, inspected;
  for (const auto& e : h.of_kind("step.complete")) {
    auto& v = e.data["transition"] == "press" ? pressed : inspected;
    v.push_back(e.data["workpiece"].get<int>());
  }
  EXPECT_EQ(pressed, (std::vector<int>{1, 2, 3}));
  EXPECT_EQ(inspected, (std::vector<int>{1, 2, 3}));
}

TEST(Supervisor, AFailedStepHoldsTheCellAndIsRetriedOnUnhold) {
  Harness h(line_cell(R"(, "fail_on": [2])"));
  start(h);
  ASSERT_TRUE(h.run_until_state(State::Held));
  EXPECT_NE(h.sup->state_reason().find("step press on press failed: simulated_failure"), std::string::npos)
      << h.sup->state_reason();
  EXPECT_EQ(h.sup->state_json()["steps_to_retry"], 1);
  // The refused command names both the command and the state.
  auto r = h.sup->command(Command::Start);
  EXPECT_FALSE(r.ok);
  EXPECT_EQ(r.error, "command Start is not valid in state Held");
  ASSERT_TRUE(h.sup->command(Command::Unhold).ok);
  ASSERT_TRUE(h.run_until_state(State::Complete)) << h.sup->state_reason();
  EXPECT_EQ(h.count("step.fail", "press"), 1);
  EXPECT_EQ(h.count("step.complete", "press"), 3);  // nothing lost, nothing done twice
  EXPECT_EQ(h.sup->device_status_json("press")["status"]["calls"]["press"], 4);
}

TEST(Supervisor, ATimedOutStepHoldsTheCellNamingTheStep) {
  Harness slow(R"({"cell": "slow", "devices": {"d": {"type": "sim_device", "instructions": {"go": {"duration_s": 10}}}},
    "net": {"places": {"a": {"tokens": 1}, "b": {}},
            "transitions": {"t": {"in": {"a": 1}, "out": {"b": 1}, "do": {"device": "d", "instruction": "go"}, "timeout_s": 1.5}},
            "final": [{"b": 1}]}})");
  ASSERT_TRUE(slow.diagnostics.empty());
  start(slow);
  ASSERT_TRUE(slow.run_until_state(State::Held));
  EXPECT_DOUBLE_EQ(to_seconds(slow.sup->clock().now()), 1.5);
  EXPECT_NE(slow.sup->state_reason().find("step t on d failed: timeout"), std::string::npos) << slow.sup->state_reason();
  // The device was told to cancel: nothing of it is still running.
  EXPECT_TRUE(slow.sup->device_status_json("d")["status"]["running"].empty());
}

TEST(Supervisor, FailArcsRouteTheWorkpieceWithoutHolding) {
  Harness h(line_cell(R"(, "fail_on": [1])", R"(, "fail": {"scrap": 1, "press.idle": 1})",
                      R"(, "scrap": {"kind": "workpiece"})", R"([{"good": 2, "scrap": 1}])"));
  ASSERT_TRUE(h.diagnostics.empty());
  start(h);
  ASSERT_TRUE(h.run_until_state(State::Complete)) << h.sup->state_reason();
  for (const auto& e : h.of_kind("state")) EXPECT_NE(e.data["state"], "Held");
  auto fails = h.of_kind("step.fail");
  ASSERT_EQ(fails.size(), 1u);
  EXPECT_EQ(fails[0].data["routed"], "fail");
  EXPECT_EQ(fails[0].data["workpiece"], 1);
  EXPECT_EQ(h.sup->marking_json()["places"]["scrap"], 1);
}

// A recovery sub-net by failure code: a failed press goes back to the rack twice at most (a
// counter place), then to scrap. The cell never holds, and every workpiece keeps its number.
TEST(Supervisor, FailuresGoByTheirCodeIntoARecoverySubNet) {
  std::string text = line_cell(
      R"(, "fail_on": [1, 2, 3])",
      R"(, "fail": {"press.idle": 1},
                          "on_failure": {"simulated_failure": {"retry": 1, "attempts": 1, "press.idle": 1}})",
      R"(, "retry": {"kind": "workpiece"}, "attempts": {}, "scrap": {"kind": "workpiece"})",
      R"([{"good": 2, "scrap": 1}])");
  const std::string inspect = R"("inspect": {"in")";
  text.replace(text.find(inspect), inspect.size(),
               R"("again": {"in": {"retry": 1}, "out": {"raw": 1}, "inhibit": {"attempts": 3}},
                  "give_up": {"in": {"retry": 1, "attempts": 3}, "out": {"scrap": 1, "attempts": 3}},
                  )" +
                   inspect);
  Harness h(text);
  ASSERT_TRUE(h.diagnostics.empty()) << h.diagnostics[0].to_string();
  start(h);
  ASSERT_TRUE(h.run_until_state(State::Complete)) << h.sup->state_reason();
  for (const auto& e : h.of_kind("state")) EXPECT_NE(e.data["state"], "Held");
  auto fails = h.of_kind("step.fail");
  ASSERT_EQ(fails.size(), 3u);
  for (const auto& f : fails) {
    EXPECT_EQ(f.data["routed"], "fail");
    EXPECT_EQ(f.data["route"], "simulated_failure");
  }
  // Parts 1 and 2 failed and came round again; part 3's failure was the third: scrapped.
  EXPECT_EQ(fails[0].data["workpiece"], 1);
  EXPECT_EQ(fails[1].data["workpiece"], 2);
  EXPECT_EQ(fails[2].data["workpiece"], 3);
  EXPECT_EQ(h.count("step.complete", "press"), 2);
  const Json m = h.sup->marking_json()["places"];
  EXPECT_EQ(m["scrap"], 1);
  EXPECT_EQ(m["good"], 2);
  EXPECT_EQ(m["attempts"], 3);
}

// A code the net has no route for, and no fail arcs: held as before, to be retried on Unhold.
TEST(Supervisor, AFailureWithoutARouteForItsCodeHoldsTheCell) {
  Harness h(line_cell(R"(, "fail_on": [1])",
                      R"(, "on_failure": {"timeout": {"scrap": 1, "press.idle": 1}})",
                      R"(, "scrap": {"kind": "workpiece"})"));
  ASSERT_TRUE(h.diagnostics.empty()) << h.diagnostics[0].to_string();
  start(h);
  ASSERT_TRUE(h.run_until_state(State::Held));
  EXPECT_NE(h.sup->state_reason().find("step press on press failed: simulated_failure"),
            std::string::npos)
      << h.sup->state_reason();
  EXPECT_EQ(h.of_kind("step.fail").at(0).data["routed"], "retry");
  ASSERT_TRUE(h.sup->command(Command::Unhold).ok);
  ASSERT_TRUE(h.run_until_state(State::Complete)) << h.sup->state_reason();
  EXPECT_EQ(h.sup->marking_json()["places"]["good"], 3);
  EXPECT_EQ(h.sup->marking_json()["places"]["scrap"], 0);
}

TEST(Supervisor, EmergencyStopAbortsAndInterruptedStepsResumeAfterReset) {
  Harness h(line_cell());
  start(h);
  ASSERT_TRUE(h.run_until([&] { return to_seconds(h.sup->clock().now()) >= 3.0; }));
  ASSERT_TRUE(h.sup->estop("operator pressed the mushroom").ok);
  ASSERT_TRUE(h.run_until_state(State::Aborted));
  EXPECT_TRUE(h.sup->device_status_json("press")["status"]["emergency_stopped"].get<bool>());
  // E-stop is accepted again even when already Aborted.
  EXPECT_TRUE(h.sup->estop("again").ok);
  ASSERT_TRUE(h.sup->command(Command::Clear).ok);
  ASSERT_TRUE(h.run_until_state(State::Stopped));
  ASSERT_TRUE(h.sup->command(Command::Reset).ok);
  ASSERT_TRUE(h.run_until_state(State::Idle));
  ASSERT_TRUE(h.sup->command(Command::Start).ok);
  ASSERT_TRUE(h.run_until_state(State::Complete)) << h.sup->state_reason();
  EXPECT_EQ(h.count("step.complete", "press"), 3);
  EXPECT_EQ(h.count("step.complete", "inspect"), 3);
  EXPECT_GE(h.of_kind("step.fail").size(), 1u);
}

TEST(Supervisor, ADeviceFaultAbortsByRuleAndClearRecoversIt) {
  Harness h(line_cell(R"(, "fault_on": [2])"));
  start(h);
  ASSERT_TRUE(h.run_until_state(State::Aborted));
  EXPECT_NE(h.sup->state_reason().find("device press fault"), std::string::npos) << h.sup->state_reason();
  EXPECT_EQ(h.sup->device_status_json("press")["state"], "fault");
  ASSERT_TRUE(h.sup->command(Command::Clear).ok);
  ASSERT_TRUE(h.run_until_state(State::Stopped));
  EXPECT_EQ(h.sup->device_status_json("press")["state"], "active");
  ASSERT_TRUE(h.sup->command(Command::Reset).ok);
  ASSERT_TRUE(h.run_until_state(State::Idle));
  ASSERT_TRUE(h.sup->command(Command::Start).ok);
  ASSERT_TRUE(h.run_until_state(State::Complete)) << packml::to_string(h.sup->state()) << " " << h.sup->state_reason();
  EXPECT_EQ(h.count("step.complete", "press"), 3);
}

TEST(Supervisor, HoldLetsRunningStepsFinishThenWaits) {
  Harness h(line_cell());
  start(h);
  ASSERT_TRUE(h.run_until([&] { return h.count("step.start", "press") == 1; }));
  ASSERT_TRUE(h.sup->command(Command::Hold).ok);
  ASSERT_TRUE(h.run_until_state(State::Held));
  EXPECT_EQ(h.count("step.complete", "press"), 1);  // the running press finished
  EXPECT_EQ(h.count("step.start", "press"), 1);     // and no new one started
  EXPECT_FALSE(h.run_until([&] { return h.count("step.start", "press") > 1; }));
  ASSERT_TRUE(h.sup->command(Command::Unhold).ok);
  ASSERT_TRUE(h.run_until_state(State::Complete));
}

TEST(Supervisor, DeadlockHoldsTheCell) {
  Harness h(R"({"cell": "stuck", "devices": {"d": {"type": "sim_device", "instructions": {"go": {"duration_s": 1}}}},
    "net": {"places": {"a": {"tokens": 1}, "b": {}, "never": {}},
            "transitions": {"t": {"in": {"a": 1}, "out": {"b": 1}, "do": {"device": "d", "instruction": "go"}},
                            "u": {"in": {"b": 1, "never": 1}, "out": {"a": 1}}},
            "final": [{"a": 1, "b": 0, "never": 1}]}})");
  ASSERT_TRUE(h.diagnostics.empty());
  start(h);
  ASSERT_TRUE(h.run_until_state(State::Held));
  EXPECT_NE(h.sup->state_reason().find("deadlock"), std::string::npos);
}

TEST(Supervisor, EventTransitionsFireOnDeviceEvents) {
  Harness h(R"({"cell": "sensor", "devices": {
      "eye": {"type": "sim_device", "instructions": {"noop": {"duration_s": 0}},
              "events": {"part_seen": {"period_s": 5, "count": 3}}},
      "arm": {"type": "sim_device", "instructions": {"pick": {"duration_s": 1}}}},
    "net": {"places": {"waiting": {"tokens": 3}, "seen": {}, "done": {}},
            "transitions": {"see": {"in": {"waiting": 1}, "out": {"seen": 1}, "when": {"device": "eye", "event": "part_seen"}},
                            "pick": {"in": {"seen": 1}, "out": {"done": 1}, "do": {"device": "arm", "instruction": "pick"}}},
            "final": [{"done": 3}]}})");
  ASSERT_TRUE(h.diagnostics.empty());
  start(h);
  ASSERT_TRUE(h.run_until_state(State::Complete));
  EXPECT_DOUBLE_EQ(to_seconds(h.sup->clock().now()), 16.0);
  EXPECT_EQ(h.of_kind("device.event").size(), 3u);
}

// The eye sees two parts of three: once the second is picked nothing can happen any more (no
// step, no timer, only an event transition enabled), and the run holds then, naming what waits.
TEST(Supervisor, ARunThatCanOnlyWaitForAnEventHoldsAtOnceSayingWhy) {
  Harness h(R"({"cell": "starved", "devices": {
      "eye": {"type": "sim_device", "instructions": {"noop": {"duration_s": 0}},
              "events": {"part_seen": {"period_s": 5, "count": 2}}},
      "arm": {"type": "sim_device", "instructions": {"pick": {"duration_s": 1}}}},
    "net": {"places": {"waiting": {"tokens": 3}, "seen": {}, "done": {}},
            "transitions": {"see": {"in": {"waiting": 1}, "out": {"seen": 1}, "when": {"device": "eye", "event": "part_seen"}},
                            "pick": {"in": {"seen": 1}, "out": {"done": 1}, "do": {"device": "arm", "instruction": "pick"}}},
            "final": [{"done": 3}]}})");
  ASSERT_TRUE(h.diagnostics.empty());
  start(h);
  ASSERT_TRUE(h.run_until_state(State::Held)) << packml::to_string(h.sup->state());
  EXPECT_DOUBLE_EQ(to_seconds(h.sup->clock().now()), 11.0);  // the second pick's end, not later
  const std::string why = h.sup->state_reason();
  EXPECT_NE(why.find("nothing can happen any more"), std::string::npos) << why;
  EXPECT_NE(why.find("waiting (1)"), std::string::npos) << why;
  EXPECT_NE(why.find("done (2)"), std::string::npos) << why;
  EXPECT_NE(why.find("\"see\" waits for event \"part_seen\" of device \"eye\""), std::string::npos)
      << why;
  EXPECT_EQ(h.count("fire", "see"), 2);
  // Unhold finds the same: held again at once, the clock where it was.
  auto helds = [&] {
    std::size_t n = 0;
    for (const auto& e : h.of_kind("state")) n += e.data.value("state", "") == "Held";
    return n;
  };
  const auto before = helds();
  ASSERT_TRUE(h.sup->command(Command::Unhold).ok);
  ASSERT_TRUE(h.run_until([&] { return helds() > before; }));
  EXPECT_DOUBLE_EQ(to_seconds(h.sup->clock().now()), 11.0);
}

// Five part_arrived events, one a second; the net takes two (the second at t=2) and then packs
// them for 10 s each, so the last three come while no transition waiting for them is enabled.
std::string five_events_cell(const std::string& rule) {
  return R"({"cell": "arrivals", "devices": {
      "eye": {"type": "sim_device", "instructions": {"noop": {"duration_s": 0}},
              "events": {"part_arrived": {"period_s": 1, "count": 5}}},
      "arm": {"type": "sim_device", "instructions": {"pack": {"duration_s": 10}}}},
    )" +
         (rule.empty() ? std::string()
                       : R"("events": {"eye": {"part_arrived": ")" + rule + R"("}},)") +
         R"(
    "net": {"places": {"waiting": {"tokens": 2}, "taken": {}, "packed": {}, "arm.idle": {"tokens": 1, "kind": "resource"}},
            "transitions": {
              "take": {"in": {"waiting": 1}, "out": {"taken": 1}, "when": {"device": "eye", "event": "part_arrived"}},
              "pack": {"in": {"taken": 1, "arm.idle": 1}, "out": {"packed": 1, "arm.idle": 1},
                       "do": {"device": "arm", "instruction": "pack"}}},
            "final": [{"packed": 2}]}})";
}

// The same cell stating `properties` (a JSON object's members).
std::string five_events_cell(const std::string& rule, const std::string& properties) {
  std::string text = five_events_cell(rule);
  text.insert(text.rfind('}'), R"(, "properties": {)" + properties + "}");
  return text;
}
constexpr const char* kOnePartWaiting =
    R"("one_part_waiting": {"invariant": {"<=": ["events.eye.part_arrived", 1]}})";
constexpr const char* kArmOnce = R"("arm_once": {"invariant": {"<=": ["arm.idle", 1]}})";

std::vector<Event> outcomes(const Harness& h, const std::string& outcome) {
  std::vector<Event> out;
  for (const auto& e : h.of_kind("device.event"))
    if (e.data.value("outcome", "") == outcome) out.push_back(e);
  return out;
}

TEST(Supervisor, BufferedEventsAreKeptAsTokensInTheirEventPlace) {
  for (const std::string rule :
       {"", "buffer"}) {  // buffer is the default for an event the net names
    Harness h(five_events_cell(rule));
    ASSERT_TRUE(h.diagnostics.empty());
    start(h);
    ASSERT_TRUE(h.run_until([&] {
      return h.of_kind("device.event").size() == 5 && h.sup->state() == State::Complete;
    })) << packml::to_string(h.sup->state())
        << " " << h.sup->state_reason();
    EXPECT_EQ(h.count("fire", "take"), 2);
    EXPECT_EQ(outcomes(h, "buffered").size(), 5u);
    EXPECT_EQ(h.sup->marking_json()["places"]["events.eye.part_arrived"], 3);
    EXPECT_EQ(h.of_kind("device.event").back().data["buffered"], 3);
    EXPECT_TRUE(outcomes(h, "dropped").empty());
  }
}

// The cell states that at most one part waits unseen; the eye reports more parts than the net
// takes, so the buffered arrivals break the invariant: the cell holds at once, naming it, and
// the violation is journalled before anyone hears of it.
TEST(Supervisor, AnEventThatBreaksAStatedInvariantHoldsTheCellNamingIt) {
  Harness h(five_events_cell("buffer", kOnePartWaiting));
  ASSERT_TRUE(h.diagnostics.empty());
  std::vector<std::string> recorded;
  h.sup->set_recorder([&](const Event& e, const Json*) { recorded.push_back(e.kind); });
  start(h);
  ASSERT_TRUE(h.run_until_state(State::Held))
      << packml::to_string(h.sup->state()) << " " << h.sup->state_reason();
  const std::string why = h.sup->state_reason();
  EXPECT_NE(
      why.find(
          "property \"one_part_waiting\" violated after event \"part_arrived\" of device \"eye\""),
      std::string::npos)
      << why;
  const auto violations = h.of_kind("property.violated");
  ASSERT_EQ(violations.size(), 1u);
  EXPECT_EQ(violations[0].data["property"], "one_part_waiting");
  EXPECT_EQ(violations[0].data["marking"]["events.eye.part_arrived"], 2);
  EXPECT_NE(std::find(recorded.begin(), recorded.end(), "property.violated"), recorded.end());
  // Every arrival is buffered; 1 and 2 were taken from the buffer, 3 stayed, 4 broke it, and 5
  // came while it stayed broken and is not reported again.
  EXPECT_EQ(outcomes(h, "buffered").size(), 5u);
  EXPECT_EQ(h.count("fire", "take"), 2);
}

// Held by the operator before the eye's arrivals break the invariant: nothing more to hold, the
// violation is journalled, and Unhold is refused naming the property while the marking breaks
// it; the run can still be stopped.
TEST(Supervisor, UnholdIsRefusedWhileAStatedInvariantIsBroken) {
  Harness h(five_events_cell("buffer", kOnePartWaiting));
  ASSERT_TRUE(h.diagnostics.empty());
  start(h);
  ASSERT_TRUE(h.run_until([&] { return h.count("fire", "take") == 1; }));
  ASSERT_TRUE(h.sup->command(Command::Hold).ok);
  ASSERT_TRUE(h.run_until_state(State::Held)) << h.sup->state_reason();
  ASSERT_TRUE(h.run_until([&] { return !h.of_kind("property.violated").empty(); }));
  EXPECT_EQ(h.sup->state(), State::Held);
  const auto r = h.sup->command(Command::Unhold);
  EXPECT_FALSE(r.ok);
  EXPECT_NE(r.error.find("command Unhold refused: property \"one_part_waiting\" is violated: "),
            std::string::npos)
      << r.error;
  EXPECT_EQ(h.sup->state(), State::Held);
  ASSERT_TRUE(h.sup->command(Command::Stop).ok);
  ASSERT_TRUE(h.run_until_state(State::Stopped)) << h.sup->state_reason();
}

// Invariants that hold do not stand in the way of Unhold.
TEST(Supervisor, UnholdGoesOnWhileTheInvariantsHold) {
  Harness h(five_events_cell("buffer", kArmOnce));
  ASSERT_TRUE(h.diagnostics.empty());
  start(h);
  ASSERT_TRUE(h.run_until([&] { return h.count("fire", "take") == 1; }));
  ASSERT_TRUE(h.sup->command(Command::Hold).ok);
  ASSERT_TRUE(h.run_until_state(State::Held));
  EXPECT_TRUE(h.sup->command(Command::Unhold).ok);
  ASSERT_TRUE(h.run_until_state(State::Complete)) << h.sup->state_reason();
}

// The same invariant while it holds: the cell runs to Complete and nothing is reported.
TEST(Supervisor, AnInvariantThatHoldsIsWatchedSilently) {
  Harness h(five_events_cell("drop", kArmOnce));
  ASSERT_TRUE(h.diagnostics.empty());
  start(h);
  ASSERT_TRUE(h.run_until_state(State::Complete)) << h.sup->state_reason();
  EXPECT_TRUE(h.of_kind("property.violated").empty());
  const Json props = h.sup->describe_json()["properties"];
  ASSERT_EQ(props.size(), 1u);
  EXPECT_EQ(props[0]["name"], "arm_once");
  EXPECT_EQ(props[0]["text"], "AG (arm.idle <= 1)");
  EXPECT_EQ(props[0]["watched"], true);
  EXPECT_EQ(props[0]["pointer"], "/properties/arm_once");
}

TEST(Supervisor, DroppedEventsAreLoggedAndJournalledAsDropped) {
  Harness h(five_events_cell("drop"));
  ASSERT_TRUE(h.diagnostics.empty());
  start(h);
  ASSERT_TRUE(h.run_until([&] {
    return h.of_kind("device.event").size() == 5 && h.sup->state() == State::Complete;
  })) << packml::to_string(h.sup->state())
      << " " << h.sup->state_reason();
  EXPECT_EQ(h.count("fire", "take"), 2);
  EXPECT_EQ(outcomes(h, "fired").size(), 2u);
  const auto dropped = outcomes(h, "dropped");
  ASSERT_EQ(dropped.size(), 3u);
  EXPECT_EQ(dropped.back().data["dropped"], 3);
  EXPECT_EQ(dropped.back().data["rule"], "drop");
  EXPECT_EQ(dropped.front().data["reason"], "no transition waiting for it is enabled");
  EXPECT_FALSE(h.sup->marking_json()["places"].contains("events.eye.part_arrived"));
}

TEST(Supervisor, AnEventWithTheFaultRuleFaultsTheDeviceWhenNothingWaitsForIt) {
  Harness h(five_events_cell("fault"));
  ASSERT_TRUE(h.diagnostics.empty());
  start(h);
  ASSERT_TRUE(h.run_until_state(State::Held));
  // Holding at the third event; Held once the running pack is done.
  std::optional<double> holding;
  for (const auto& e : h.of_kind("state"))
    if (e.data.value("state", "") == "Holding" && !holding) holding = to_seconds(e.time);
  ASSERT_TRUE(holding.has_value());
  EXPECT_DOUBLE_EQ(*holding, 3.0);
  EXPECT_EQ(h.count("fire", "take"), 2);
  const std::string why = h.sup->state_reason();
  EXPECT_NE(why.find("device eye fault: unexpected_event"), std::string::npos) << why;
  EXPECT_NE(why.find("no transition waiting for it is enabled (rule fault)"), std::string::npos)
      << why;
  ASSERT_EQ(outcomes(h, "fault").size(), 1u);
  EXPECT_EQ(h.sup->devices_json()[0].value("state", ""), "fault") << h.sup->devices_json().dump();
}

TEST(Supervisor, ManualModeFiresTransitionsAndExecutesInstructions) {
  Harness h(line_cell());
  h.sup->bring_up();
  ASSERT_TRUE(h.run_until_state(State::Idle));
  EXPECT_FALSE(h.sup->fire("press").ok);  // production mode
  ASSERT_TRUE(h.sup->set_mode(packml::Mode::Manual).ok);
  auto bad = h.sup->execute_manual("camera", "inspect", {{"unexpected", 1}}, {});
  EXPECT_TRUE(bad.ok);  // sim_device's inspect declares no schema: any object
  std::optional<Outcome> got;
  ASSERT_TRUE(h.sup->execute_manual("camera", "inspect", Json::object(), [&](Outcome o) { got = o; }).ok);
  EXPECT_FALSE(h.sup->execute_manual("camera", "zoom", Json::object(), {}).ok);
  EXPECT_FALSE(h.sup->execute_manual("nobody", "inspect", Json::object(), {}).ok);
  ASSERT_TRUE(h.sup->fire("press").ok);
  EXPECT_FALSE(h.sup->fire("inspect").ok);  // not enabled yet
  ASSERT_TRUE(h.run_until([&] { return h.sup->net().total_in_flight() == 0 && got.has_value(); }));
  EXPECT_TRUE(got->ok);
  EXPECT_EQ(h.sup->marking_json()["places"]["pressed"], 1);
}

TEST(Supervisor, RefusesCellsWhoseBindingsDoNotMatchTheDevices) {
  Harness h(R"({"cell": "bad", "devices": {
      "arm": {"type": "sim_device", "instructions": {"pick": {"duration_s": 1,
              "args": {"type": "object", "required": ["at"], "properties": {"at": {"type": "string"}}}}}},
      "ghost": {"type": "no_such_type"}},
    "net": {"places": {"a": {"tokens": 1}, "b": {}},
            "transitions": {"t1": {"in": {"a": 1}, "out": {"b": 1}, "do": {"device": "arm", "instruction": "place"}},
                            "t2": {"in": {"a": 1}, "out": {"b": 1}, "do": {"device": "arm", "instruction": "pick", "args": {"at": 3}}},
                            "t3": {"in": {"b": 1}, "out": {"a": 1}, "when": {"device": "arm", "event": "bang"}}}}})",
            {}, "cells/bad.json");
  std::map<std::string, std::string> by_pointer;
  for (const auto& d : h.diagnostics) by_pointer[d.pointer] = d.message;
  ASSERT_EQ(h.diagnostics.size(), 4u);
  EXPECT_NE(by_pointer["/devices/ghost/type"].find("no plugin provides device type \"no_such_type\""), std::string::npos);
  EXPECT_NE(by_pointer["/net/transitions/t1/do/instruction"].find("has no instruction \"place\"; it accepts: pick"),
            std::string::npos);
  EXPECT_TRUE(by_pointer.contains("/net/transitions/t2/do/args/at")) << h.diagnostics[1].to_string();
  EXPECT_NE(by_pointer["/net/transitions/t3/when/event"].find("emits no event \"bang\""), std::string::npos);
  EXPECT_EQ(h.diagnostics[0].file, "cells/bad.json");
}

// cell.state sends state_text() as written: it must be the JSON a JSON library would write for
// the same state, members in order, and the cell time a floating-point number even when whole.
TEST(Supervisor, TheStateTextIsWhatAJsonWriterWritesForTheState) {
  Harness h(line_cell());
  const Json before = Json::parse(h.sup->state_text());  // at time 0, before bring-up
  EXPECT_EQ(h.sup->state_text(), before.dump());
  EXPECT_TRUE(before["time"].is_number_float()) << h.sup->state_text();
  EXPECT_EQ(before["state"], "Stopped");
  Json commands = Json::array();
  for (auto c : packml::available_commands(State::Stopped)) commands.push_back(packml::to_string(c));
  EXPECT_EQ(before["commands"], commands);
  EXPECT_EQ(before["virtual_time"], true);
  start(h);
  ASSERT_TRUE(h.run_until_state(State::Complete)) << h.sup->state_reason();
  const Json done = Json::parse(h.sup->state_text());
  EXPECT_EQ(h.sup->state_text(), done.dump());
  EXPECT_GT(done["time"].get<double>(), 0.0);
  EXPECT_DOUBLE_EQ(done["time"].get<double>(), to_seconds(h.clock.now()));
  EXPECT_EQ(done["state"], "Complete");
  EXPECT_EQ(done["run"], h.sup->run());
}

TEST(Supervisor, TheRecorderGetsEveryEventBeforeAnySubscriber) {
  Harness h(line_cell());
  std::vector<std::uint64_t> recorded;
  h.sup->set_recorder([&](const Event& e, const Json*) { recorded.push_back(e.seq); });
  bool recorded_first = true;
  h.sup->subscribe([&](const Event& e) { recorded_first &= !recorded.empty() && recorded.back() == e.seq; });
  start(h);
  ASSERT_TRUE(h.run_until_state(State::Complete)) << h.sup->state_reason();
  EXPECT_TRUE(recorded_first);
  ASSERT_EQ(recorded.size(), h.events.size());
  for (std::size_t i = 0; i < recorded.size(); ++i) EXPECT_EQ(recorded[i], h.events[i].seq);
  EXPECT_FALSE(h.sup->state_json().contains("recording_error"));
}

TEST(Supervisor, ACellWhoseEventsCannotBeRecordedHoldsAndDoesNotRunAgain) {
  Harness h(line_cell("", "", "", R"([{"good": "${parts}"}])"), {{"parts", 5}});
  std::vector<std::uint64_t> recorded;
  int completions = 0;
  // The recorder gives out at the second completed step, as a full disk would.
  h.sup->set_recorder([&](const Event& e, const Json*) {
    if (e.kind == "step.complete" && ++completions == 2)
      throw std::runtime_error("journal j.db: cannot append event " + std::to_string(e.seq) + ": disk full");
    recorded.push_back(e.seq);
  });
  start(h);
  ASSERT_TRUE(h.run_until_state(State::Held));
  const std::string reason = h.sup->state_reason();
  EXPECT_EQ(reason.rfind("journal j.db: cannot append event ", 0), 0u) << reason;
  EXPECT_NE(reason.find(": disk full"), std::string::npos) << reason;
  EXPECT_EQ(h.sup->state_json()["recording_error"], reason);
  EXPECT_EQ(h.sup->state_text(), h.sup->state_json().dump());  // the reason escaped as JSON
  // The recorder kept a gap-free prefix and was given nothing after the event it refused.
  ASSERT_FALSE(recorded.empty());
  for (std::size_t i = 0; i < recorded.size(); ++i) EXPECT_EQ(recorded[i], h.events[i].seq);
  EXPECT_LT(recorded.size(), h.events.size());
  EXPECT_EQ(h.events[recorded.size()].kind, "step.complete");
  // Subscribers saw the hold; no step started after the failure, and none may now.
  bool started_after = false;
  for (std::size_t i = recorded.size(); i < h.events.size(); ++i) started_after |= h.events[i].kind == "step.start";
  EXPECT_FALSE(started_after);
  EXPECT_EQ(h.events.back().kind, "state");
  const auto unhold = h.sup->command(Command::Unhold);
  EXPECT_FALSE(unhold.ok);
  EXPECT_NE(unhold.error.find("command Unhold refused: the cell does not run unrecorded (journal j.db"),
            std::string::npos)
      << unhold.error;
  ASSERT_TRUE(h.sup->set_mode(packml::Mode::Manual).ok);
  EXPECT_NE(h.sup->fire("press").error.find("net.fire refused: the cell does not run unrecorded"), std::string::npos);
  ASSERT_TRUE(h.sup->set_mode(packml::Mode::Production).ok);
  EXPECT_TRUE(h.sup->command(Command::Stop).ok);  // stopping is always possible
  ASSERT_TRUE(h.run_until_state(State::Stopped));
  EXPECT_TRUE(h.sup->command(Command::Reset).ok);
  ASSERT_TRUE(h.run_until_state(State::Idle));
  EXPECT_FALSE(h.sup->command(Command::Start).ok);
}

namespace {

// A press line whose press device routes its following errors into a recovery sub-net: the
// fault's token in press.fault, the part back to raw, the press reset (the supervisor's
// reset_fault) and homed before it presses again. `fault` is the press instruction's fault
// setting, `on_fault` the device's rule.
std::string recovering_cell(const std::string& fault, const std::string& on_fault) {
  return R"({
    "cell": "recovering-line",
    "parameters": {"parts": {"default": 4}},
    "devices": {
      "press": {"type": "sim_device", "on_fault": )" +
         on_fault + R"(,
                "instructions": {"press": {"duration_s": 2.0 )" +
         fault + R"(},
                                 "home": {"duration_s": 0.5}}},
      "camera": {"type": "sim_device", "instructions": {"inspect": {"duration_s": 1.0}}}
    },
    "net": {
      "places": {
        "raw": {"tokens": "${parts}", "kind": "workpiece"},
        "pressed": {"kind": "workpiece"},
        "redo": {"kind": "workpiece"},
        "good": {"kind": "workpiece"},
        "press.idle": {"tokens": 1, "kind": "resource"},
        "press.fault": {}, "press.rehome": {},
        "camera.idle": {"tokens": 1, "kind": "resource"}
      },
      "transitions": {
        "press": {"in": {"raw": 1, "press.idle": 1}, "out": {"pressed": 1, "press.idle": 1},
                  "do": {"device": "press", "instruction": "press"},
                  "on_failure": {"following_error": {"redo": 1, "press.idle": 1}}},
        "press_reset": {"in": {"press.fault": 1, "press.idle": 1}, "out": {"press.rehome": 1},
                        "do": {"device": "press", "instruction": "reset_fault"}, "priority": 10},
        "press_home": {"in": {"press.rehome": 1}, "out": {"press.idle": 1},
                       "do": {"device": "press", "instruction": "home"}},
        "press_again": {"in": {"redo": 1}, "out": {"raw": 1}},
        "inspect": {"in": {"pressed": 1, "camera.idle": 1}, "out": {"good": 1, "camera.idle": 1},
                    "do": {"device": "camera", "instruction": "inspect"}}
      },
      "final": [{"good": "${parts}"}]
    }
  })";
}

}  // namespace

// A routed device fault goes into its place, the running step fails with the fault's code into
// its task's route, and the recovery sub-net (reset_fault, home) brings the device back: the cell
// runs to Complete without ever holding, and every part is pressed once more for each fault.
TEST(Supervisor, ARoutedDeviceFaultRunsTheRecoverySubNetToComplete) {
  Harness h(recovering_cell(R"(, "fault_on": [2, 4], "fault_code": "following_error")",
                            R"({"following_error": {"press.fault": 1}, "*": "hold"})"));
  ASSERT_TRUE(h.diagnostics.empty()) << h.diagnostics[0].to_string();
  start(h);
  ASSERT_TRUE(h.run_until_state(State::Complete)) << h.sup->state_reason();
  for (const auto& e : h.of_kind("state")) {
    EXPECT_NE(e.data["state"], "Held") << e.data.dump();
    EXPECT_NE(e.data["state"], "Aborted") << e.data.dump();
  }
  auto faults = h.of_kind("device.fault");
  ASSERT_EQ(faults.size(), 2u);
  for (const auto& f : faults) {
    EXPECT_EQ(f.data["code"], "following_error");
    EXPECT_EQ(f.data["routed"], "following_error");
    EXPECT_EQ(f.data["tokens"], Json({{"press.fault", 1}}));
  }
  // The steps running on the device failed with the fault's code, into their task's route.
  auto fails = h.of_kind("step.fail");
  ASSERT_EQ(fails.size(), 2u);
  for (const auto& f : fails) {
    EXPECT_EQ(f.data["transition"], "press");
    EXPECT_EQ(f.data["error"]["code"], "following_error");
    EXPECT_EQ(f.data["route"], "following_error");
  }
  // The part of each failed press came round again (FIFO: call 2 pressed part 2, call 4 part 4).
  EXPECT_EQ(fails[0].data["workpiece"], 2);
  EXPECT_EQ(fails[1].data["workpiece"], 4);
  EXPECT_EQ(h.count("step.complete", "press_reset"), 2);
  EXPECT_EQ(h.count("step.complete", "press_home"), 2);
  EXPECT_EQ(h.count("step.complete", "press"), 4);
  EXPECT_EQ(h.count("step.complete", "inspect"), 4);
  // Nothing started on the press between its fault and its reset.
  bool recovering = false;
  for (const auto& e : h.events) {
    if (e.kind == "device.fault") recovering = true;
    if (e.kind == "step.start" && e.data["device"] == "press") {
      if (recovering) {
        EXPECT_EQ(e.data["transition"], "press_reset") << e.data.dump();
      }
      if (e.data["transition"] == "press_reset") recovering = false;
    }
  }
  const Json m = h.sup->marking_json()["places"];
  EXPECT_EQ(m["good"], 4);
  EXPECT_EQ(m["press.fault"], 0);
  EXPECT_EQ(m["press.idle"], 1);
  EXPECT_EQ(h.sup->device_status_json("press")["state"], "active");
}

// A code the device's on_fault does not route holds by "*" (the recoverable default); a safety
// code it does not name aborts, whatever "*" says.
TEST(Supervisor, AnUnroutedDeviceFaultHoldsAndAnUnnamedSafetyFaultAborts) {
  {
    Harness h(recovering_cell(R"(, "fault_on": [2], "fault_code": "bus")",
                              R"({"following_error": {"press.fault": 1}, "*": "hold"})"));
    ASSERT_TRUE(h.diagnostics.empty()) << h.diagnostics[0].to_string();
    start(h);
    ASSERT_TRUE(h.run_until_state(State::Held));
    EXPECT_NE(h.sup->state_reason().find("device press fault: bus"), std::string::npos)
        << h.sup->state_reason();
    auto f = h.of_kind("device.fault").at(0);
    EXPECT_FALSE(f.data.contains("routed"));
    EXPECT_EQ(f.data["rule"], "hold");
    EXPECT_EQ(h.sup->marking_json()["places"]["press.fault"], 0);
  }
  {
    Harness h(recovering_cell(R"(, "fault_on": [2], "fault_code": "emergency")",
                              R"({"following_error": {"press.fault": 1}, "*": "hold"})"));
    ASSERT_TRUE(h.diagnostics.empty()) << h.diagnostics[0].to_string();
    start(h);
    ASSERT_TRUE(h.run_until_state(State::Aborted));
    EXPECT_EQ(h.of_kind("device.fault").at(0).data["rule"], "abort");
  }
}

// A route whose running step cannot be routed by the fault's code is not taken: the cell holds
// by the rule, saying why, and no token goes into the fault place.
TEST(Supervisor, ADeviceFaultWhoseRunningStepHasNoRouteHolds) {
  std::string text = recovering_cell(R"(, "fault_on": [2], "fault_code": "following_error")",
                                     R"({"following_error": {"press.fault": 1}})");
  const std::string route = R"("on_failure": {"following_error": {"redo": 1, "press.idle": 1}})";
  text.replace(text.find(route), route.size(),
               R"("on_failure": {"timeout": {"redo": 1, "press.idle": 1}})");
  Harness h(text);
  ASSERT_TRUE(h.diagnostics.empty()) << h.diagnostics[0].to_string();
  start(h);
  ASSERT_TRUE(h.run_until_state(State::Held));
  auto f = h.of_kind("device.fault").at(0);
  EXPECT_NE(f.data.value("not_routed", "").find("step press runs on the device"), std::string::npos)
      << f.data.dump();
  EXPECT_NE(h.sup->state_reason().find("not routed"), std::string::npos) << h.sup->state_reason();
  EXPECT_EQ(h.sup->marking_json()["places"]["press.fault"], 0);
}

// The supervisor's reset_fault on a device that reports no fault is harmless and completes; the
// loader accepts it for any device without the device declaring it.
TEST(Supervisor, ResetFaultIsTheSupervisorsOwnInstruction) {
  Harness h(recovering_cell("", R"({"following_error": {"press.fault": 1}})"));
  ASSERT_TRUE(h.diagnostics.empty()) << h.diagnostics[0].to_string();
  start(h);
  ASSERT_TRUE(h.run_until_state(State::Complete)) << h.sup->state_reason();
  EXPECT_EQ(h.count("step.start", "press_reset"), 0);
  EXPECT_TRUE(h.of_kind("device.fault").empty());
}

// A routed fault is journalled with its route and tokens; a run cut short anywhere after it and
// resumed from the newest snapshot and the events after it has the fault's tokens where they
// were, still takes the press for recovering (nothing but the reset starts on it), and the
// recovery then runs the cell to Complete.
TEST(Supervisor, AResumedRunReplaysARoutedFaultAsItHappened) {
  const std::string on_fault = R"({"following_error": {"press.fault": 1}})";
  // Cut right after the fault's event (its step's failure not yet recorded: resume fails the step
  // by the fault's code, as the live run would have), or after that failure.
  for (const std::string last : {"device.fault", "step.fail"})
    for (std::uint64_t every : {std::uint64_t{1}, std::uint64_t{50}}) {
      SCOPED_TRACE("a snapshot every " + std::to_string(every) + " events, the last one " + last);
      SupervisorOptions options;
      options.snapshot_every = every;
      struct Recorded {
        Event event;
        std::optional<Json> snapshot;
      };
      std::vector<Recorded> journal;
      Harness first(
          recovering_cell(R"(, "fault_on": [2], "fault_code": "following_error")", on_fault), {},
          std::string(CELLVISOR_SOURCE_DIR) + "/tests/server/supervisor/cell.json", options);
      ASSERT_TRUE(first.diagnostics.empty()) << first.diagnostics[0].to_string();
      first.sup->set_recorder([&](const Event& e, const Json* snapshot) {
        journal.push_back({e, snapshot ? std::optional<Json>(*snapshot) : std::nullopt});
      });
      start(first);
      ASSERT_TRUE(first.run_until([&] { return !first.of_kind("step.fail").empty(); }));
      const auto fault = first.of_kind("device.fault");
      ASSERT_EQ(fault.size(), 1u);
      EXPECT_EQ(fault[0].data["routed"], "following_error");
      EXPECT_EQ(fault[0].data["tokens"], Json({{"press.fault", 1}}));
      std::size_t cut = 0;
      while (journal[cut].event.kind != last) ++cut;
      std::optional<Json> snapshot;
      std::size_t from = 0;
      for (std::size_t i = 0; i <= cut; ++i)
        if (journal[i].snapshot) snapshot = journal[i].snapshot, from = i + 1;
      std::vector<Event> tail;
      for (std::size_t i = from; i <= cut; ++i) tail.push_back(journal[i].event);

      // The same cell, without the seeded fault, in a new process.
      Harness second(recovering_cell("", on_fault));
      ASSERT_TRUE(second.diagnostics.empty()) << second.diagnostics[0].to_string();
      const ResumeSummary r =
          second.sup->resume(snapshot ? &*snapshot : nullptr, tail, journal[cut].event.seq);
      EXPECT_TRUE(r.unresolved.empty());
      EXPECT_EQ(r.state, State::Held);
      if (last == "device.fault") {
        const auto failed = second.of_kind("step.fail");
        ASSERT_EQ(failed.size(), 1u);
        EXPECT_EQ(failed[0].data["error"]["code"], "following_error");
        EXPECT_EQ(failed[0].data["route"], "following_error");
        EXPECT_EQ(failed[0].data["resumed"], true);
      }
      const Json m = second.sup->marking_json()["places"];
      EXPECT_EQ(m["press.fault"], 1);
      EXPECT_EQ(m["redo"], 1);
      EXPECT_EQ(m["press.idle"], 1);
      EXPECT_EQ(second.sup->device_status_json("press").value("recovering", false), true);
      ASSERT_TRUE(second.sup->command(Command::Unhold).ok);
      ASSERT_TRUE(second.run_until_state(State::Complete)) << second.sup->state_reason();
      std::vector<std::string> press_steps;
      for (const auto& e : second.of_kind("step.start"))
        if (e.data["device"] == "press") press_steps.push_back(e.data["transition"]);
      ASSERT_FALSE(press_steps.empty());
      EXPECT_EQ(press_steps.front(), "press_reset");
      EXPECT_EQ(second.count("step.complete", "press_home"), 1);
      // Parts 1 was pressed before the cut, 2 (the failed one), 3 and 4 after it.
      EXPECT_EQ(second.count("step.complete", "press"), 3);
      EXPECT_EQ(second.sup->marking_json()["places"]["good"], 4);
      EXPECT_EQ(second.sup->marking_json()["places"]["press.fault"], 0);
      EXPECT_FALSE(second.sup->device_status_json("press").contains("recovering"));
    }
}

// ---------------------------------------------------------------------------------------------
// Handovers between two cells of a line, carried here by hand between two supervisors (the DDS
// transport is cellvisord's, tested in tests/integration/line_test.cpp).
namespace {

std::string sending_cell() {
  return line_cell().replace(line_cell().find(R"("devices")"), 0,
                             R"("handovers": [{"place": "good", "to": "line/next/in"}], )");
}

std::string receiving_cell() {
  return R"({
    "cell": "next",
    "handovers": [{"place": "in", "from": "line/next/in", "expect": 3}],
    "devices": {"gauge": {"type": "sim_device", "instructions": {"measure": {"duration_s": 0.5}}}},
    "net": {
      "places": {"in": {"kind": "workpiece"}, "measured": {"kind": "workpiece"},
                 "gauge.idle": {"tokens": 1, "kind": "resource"}},
      "transitions": {
        "measure": {"in": {"in": 1, "gauge.idle": 1}, "out": {"measured": 1, "gauge.idle": 1},
                    "do": {"device": "gauge", "instruction": "measure"}}},
      "final": [{"measured": 3}]
    }
  })";
}

IncomingHandover incoming(const OutgoingHandover& o) {
  return {o.name, o.id, o.cell, o.run, o.workpiece, o.data};
}

}  // namespace

TEST(Supervisor, HandoversCarryEachWorkpieceOnceAndTheSenderCompletesWhenAllAreAcknowledged) {
  Harness a(sending_cell());
  Harness b(receiving_cell());
  ASSERT_TRUE(a.diagnostics.empty()) << a.diagnostics[0].to_string();
  ASSERT_TRUE(b.diagnostics.empty()) << b.diagnostics[0].to_string();
  start(a);
  start(b);
  // The receiver waits for workpieces without calling it a deadlock; the sender's batch is done
  // but it stays Completing while the next cell has not acknowledged the workpieces.
  EXPECT_FALSE(b.run_until_state(State::Held));
  EXPECT_EQ(b.sup->state(), State::Execute);
  EXPECT_FALSE(a.run_until_state(State::Complete));
  EXPECT_EQ(a.sup->state(), State::Completing);
  const auto pending = a.sup->pending_handovers();
  ASSERT_EQ(pending.size(), 3u);
  std::set<std::string> ids;
  for (const auto& p : pending) {
    EXPECT_EQ(p.name, "line/next/in");
    EXPECT_EQ(p.id, "line/1/" + std::to_string(p.workpiece));
    EXPECT_TRUE(p.data.contains("cycle_s")) << p.data.dump();
    ids.insert(p.id);
  }
  EXPECT_EQ(ids.size(), 3u);
  EXPECT_EQ(a.sup->state_json()["handovers"]["pending"], 3);

  // Every workpiece sent twice (a resend that crossed the acknowledgement): received once.
  std::set<int> here;
  for (const auto& p : pending) {
    const HandInResult first = b.sup->hand_in(incoming(p));
    ASSERT_EQ(first.kind, HandInResult::Kind::accepted) << first.reason;
    const HandInResult again = b.sup->hand_in(incoming(p));
    EXPECT_EQ(again.kind, HandInResult::Kind::duplicate);
    EXPECT_EQ(again.workpiece, first.workpiece);
    here.insert(first.workpiece);
    EXPECT_TRUE(a.sup->handover_acknowledged(p.name, p.id, "next"));
    EXPECT_FALSE(a.sup->handover_acknowledged(p.name, p.id, "next"));
  }
  EXPECT_EQ(here.size(), 3u);
  EXPECT_EQ(b.sup->hand_in({"line/other", "x/1/1", "x", 1, 1, Json::object()}).kind,
            HandInResult::Kind::refused);
  EXPECT_FALSE(a.sup->handover_acknowledged("line/next/in", "line/1/99", "next"));

  ASSERT_TRUE(a.run_until_state(State::Complete)) << a.sup->state_reason();
  EXPECT_TRUE(a.sup->pending_handovers().empty());
  EXPECT_EQ(a.of_kind("handover.acked").size(), 3u);
  ASSERT_TRUE(b.run_until_state(State::Complete)) << b.sup->state_reason();
  EXPECT_EQ(b.count("step.complete", "measure"), 3);
  const auto received = b.of_kind("handover.received");
  ASSERT_EQ(received.size(), 3u);
  for (const auto& e : received) {
    EXPECT_EQ(e.data["place"], "in");
    EXPECT_EQ(e.data["from"]["cell"], "line");
    EXPECT_TRUE(ids.contains(e.data["id"].get<std::string>()));
    EXPECT_TRUE(here.contains(e.data["workpiece"].get<int>()));
  }
}

TEST(Supervisor, HandoversAreNeitherLostNorRepeatedWhenEitherCellResumesFromItsJournal) {
  struct Recorded {
    Event event;
    std::optional<Json> snapshot;
  };
  // What a resume gets from a journal cut after its last event: the newest snapshot and the
  // events after it.
  auto resume = [](Harness& h, const std::vector<Recorded>& journal) {
    std::optional<Json> snapshot;
    std::size_t from = 0;
    for (std::size_t i = 0; i < journal.size(); ++i)
      if (journal[i].snapshot) snapshot = journal[i].snapshot, from = i + 1;
    std::vector<Event> tail;
    for (std::size_t i = from; i < journal.size(); ++i) tail.push_back(journal[i].event);
    return h.sup->resume(snapshot ? &*snapshot : nullptr, tail, journal.back().event.seq);
  };
  for (std::uint64_t every : {std::uint64_t{1}, std::uint64_t{1000}}) {
    SCOPED_TRACE("a snapshot every " + std::to_string(every) + " events");
    SupervisorOptions options;
    options.snapshot_every = every;
    const std::string file = std::string(CELLVISOR_SOURCE_DIR) + "/tests/server/supervisor/cell.json";
    std::vector<Recorded> ja, jb;
    Harness a(sending_cell(), {}, file, options);
    Harness b(receiving_cell(), {}, file, options);
    a.sup->set_recorder([&](const Event& e, const Json* s) {
      ja.push_back({e, s ? std::optional<Json>(*s) : std::nullopt});
    });
    b.sup->set_recorder([&](const Event& e, const Json* s) {
      jb.push_back({e, s ? std::optional<Json>(*s) : std::nullopt});
    });
    start(a);
    start(b);
    // Each runs until nothing more can happen without the other: Completing, and waiting.
    a.run_until([] { return false; });
    b.run_until([] { return false; });
    ASSERT_EQ(a.sup->state(), State::Completing);
    ASSERT_EQ(b.sup->state(), State::Execute);
    const auto pending = a.sup->pending_handovers();
    ASSERT_EQ(pending.size(), 3u);
    // Two arrive and are journalled; the first one's acknowledgement gets back before both
    // cells stop, the second's is lost with them.
    ASSERT_EQ(b.sup->hand_in(incoming(pending[0])).kind, HandInResult::Kind::accepted);
    ASSERT_EQ(b.sup->hand_in(incoming(pending[1])).kind, HandInResult::Kind::accepted);
    ASSERT_TRUE(a.sup->handover_acknowledged(pending[0].name, pending[0].id, "next"));

    Harness a2(sending_cell(), {}, file, options);
    Harness b2(receiving_cell(), {}, file, options);
    EXPECT_EQ(resume(a2, ja).state, State::Completing);
    resume(b2, jb);
    // The sender sends again what was not acknowledged; the receiver knows what it has.
    const auto again = a2.sup->pending_handovers();
    ASSERT_EQ(again.size(), 2u);
    EXPECT_EQ(again[0].id, pending[1].id);
    EXPECT_EQ(again[1].id, pending[2].id);
    EXPECT_EQ(b2.sup->hand_in(incoming(again[0])).kind, HandInResult::Kind::duplicate);
    EXPECT_EQ(b2.sup->hand_in(incoming(pending[0])).kind, HandInResult::Kind::duplicate);
    EXPECT_EQ(b2.sup->hand_in(incoming(again[1])).kind, HandInResult::Kind::accepted);
    for (const auto& p : again) EXPECT_TRUE(a2.sup->handover_acknowledged(p.name, p.id, "next"));
    ASSERT_TRUE(a2.run_until_state(State::Complete)) << a2.sup->state_reason();
    ASSERT_EQ(b2.sup->state(), State::Held);  // it was producing: resumed Held
    ASSERT_TRUE(b2.sup->command(Command::Unhold).ok);
    ASSERT_TRUE(b2.run_until_state(State::Complete)) << b2.sup->state_reason();
    EXPECT_EQ(b2.sup->marking_json()["places"]["measured"], 3);
    // Three arrivals in all, over both lives of the receiver.
    std::set<std::string> arrived;
    for (const auto& r : jb) {
      if (r.event.kind == "handover.received") arrived.insert(r.event.data["id"].get<std::string>());
    }
    for (const auto& e : b2.of_kind("handover.received")) arrived.insert(e.data["id"].get<std::string>());
    EXPECT_EQ(arrived.size(), 3u);
    EXPECT_EQ(b2.of_kind("handover.received").size(), 1u);
  }
}
