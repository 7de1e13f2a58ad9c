// Supervisor::reload in process, in virtual time, with the real sim_device plugin: a new cell
// replaces the old one between runs (new devices, new net, same event numbering), a bad cell
// leaves the old one running, and a running cell is never replaced.
#include <gtest/gtest.h>

#include <cellvisor/clocks.hpp>
#include "support/virtual_time.hpp"
#include <cellvisor/server/supervisor.hpp>

using namespace cellvisor;
using namespace cellvisor::server;
using packml::Command;
using packml::State;

namespace {

const std::string kPlugin = std::string(CELLVISOR_PLUGIN_DIR) + "/cellvisor_sim_device.so";
const std::string kFile = std::string(CELLVISOR_SOURCE_DIR) + "/tests/server/supervisor/cell.json";

// A press then an inspection, `parts` workpieces; `washer` adds a washing step between them on a
// third device. `press_instruction` is what the press transition asks the press for.
std::string cell_text(int parts, bool washer = false,
                      const std::string& press_instruction = "press",
                      const std::string& press_duration = "2.0") {
  const std::string n = std::to_string(parts);
  std::string devices = R"(
      "press": {"type": "sim_device", "instructions": {"press": {"duration_s": )" +
                        press_duration + R"(}}},
      "camera": {"type": "sim_device", "instructions": {"inspect": {"duration_s": 1.0}}})";
  std::string places = R"("raw": {"tokens": )" + n + R"(, "kind": "workpiece"},
        "pressed": {"kind": "workpiece"}, "good": {"kind": "workpiece"},
        "press.idle": {"tokens": 1, "kind": "resource"}, "camera.idle": {"tokens": 1, "kind": "resource"})";
  std::string press_out = "pressed";
  std::string extra_transitions;
  if (washer) {
    devices += R"(,
      "washer": {"type": "sim_device", "instructions": {"wash": {"duration_s": 0.5}}})";
    places +=
        R"(, "washed_in": {"kind": "workpiece"}, "washer.idle": {"tokens": 1, "kind": "resource"})";
    press_out = "washed_in";
    extra_transitions = R"(,
        "wash": {"in": {"washed_in": 1, "washer.idle": 1}, "out": {"pressed": 1, "washer.idle": 1},
                 "do": {"device": "washer", "instruction": "wash"}})";
  }
  return R"({"cell": ")" + std::string(washer ? "line-with-washer" : "line") + R"(",
    "devices": {)" +
         devices + R"(},
    "net": {
      "places": {)" +
         places + R"(},
      "transitions": {
        "press": {"in": {"raw": 1, "press.idle": 1}, "out": {")" +
         press_out + R"(": 1, "press.idle": 1},
                  "do": {"device": "press", "instruction": ")" +
         press_instruction + R"("}},
        "inspect": {"in": {"pressed": 1, "camera.idle": 1}, "out": {"good": 1, "camera.idle": 1},
                    "do": {"device": "camera", "instruction": "inspect"}})" +
         extra_transitions + R"(
      },
      "final": [{"good": )" +
         n + R"(}]
    }})";
}

class Harness {
 public:
  explicit Harness(const std::string& text) {
    plugins.load(kPlugin);
    sup = std::make_unique<Supervisor>(io, clock, plugins, parse_cell(text, kFile));
    EXPECT_TRUE(sup->prepare().empty());
    sup->subscribe([this](const Event& e) { events.push_back(e); });
    sup->bring_up();
    EXPECT_TRUE(run_until_state(State::Idle));
  }

  bool run_until(const std::function<bool()>& pred) { return test::run_virtual_until(io, clock, pred); }
  bool run_until_state(State s) {
    return run_until([&] { return sup->state() == s; });
  }
  bool run_to_complete() {
    if (!sup->command(Command::Start).ok) return false;
    return run_until_state(State::Complete);
  }
  int count(const std::string& kind, const std::string& transition) const {
    int n = 0;
    for (const auto& e : events)
      if (e.kind == kind && e.data.value("transition", "") == transition) ++n;
    return n;
  }
  void expect_gap_free() const {
    for (std::size_t i = 1; i < events.size(); ++i)
      ASSERT_EQ(events[i].seq, events[i - 1].seq + 1) << "at " << i;
  }

  boost::asio::io_context io;
  VirtualClock clock;
  PluginRegistry plugins;
  std::unique_ptr<Supervisor> sup;
  std::vector<Event> events;
};

std::vector<std::string> device_names(const Json& devices) {
  std::vector<std::string> out;
  for (const auto& d : devices) out.push_back(d["name"]);
  return out;
}

}  // namespace

TEST(SupervisorReload, ANewCellWithAnotherDeviceAndStepReplacesTheOldAfterARun) {
  Harness h(cell_text(3));
  ASSERT_TRUE(h.run_to_complete());
  EXPECT_EQ(h.sup->generation(), 1u);
  const std::size_t before = h.events.size();

  ReloadResult r = h.sup->reload(parse_cell(cell_text(2, true), kFile),
                                 Json{{"note", "analysis of the new cell"}});
  ASSERT_TRUE(r.ok) << r.error;
  EXPECT_TRUE(r.diagnostics.empty());
  EXPECT_EQ(r.generation, 2u);
  // The reset is done before reload() returns: Start is valid at once.
  EXPECT_EQ(r.state, State::Idle);
  EXPECT_EQ(h.sup->state(), State::Idle);

  // What subscribers saw: the old devices let go, the reload, the new devices coming up.
  std::vector<std::string> seen;
  for (std::size_t i = before; i < h.events.size(); ++i) {
    const auto& e = h.events[i];
    std::string s = e.kind;
    if (e.kind == "device.state")
      s += " " + e.data["device"].get<std::string>() + " " + e.data["state"].get<std::string>();
    if (e.kind == "state") s += " " + e.data["state"].get<std::string>();
    if (e.kind == "cell.reloaded") {
      s += " " + e.data["cell"].get<std::string>() + " " +
           std::to_string(e.data["generation"].get<int>());
      EXPECT_EQ(e.data["previous"], "line");
    }
    seen.push_back(s);
  }
  EXPECT_EQ(seen,
            (std::vector<std::string>{"device.state press inactive", "device.state camera inactive",
                                      "cell.reloaded line-with-washer 2", "state Resetting",
                                      "device.state press active", "device.state camera active",
                                      "device.state washer active", "state Idle"}));
  h.expect_gap_free();

  const Json d = h.sup->describe_json();
  EXPECT_EQ(d["cell"], "line-with-washer");
  EXPECT_EQ(d["generation"], 2);
  EXPECT_EQ(d["analysis"]["note"], "analysis of the new cell");
  EXPECT_EQ(device_names(d["devices"]), (std::vector<std::string>{"press", "camera", "washer"}));
  EXPECT_EQ(d["net"]["transitions"].size(), 3u);
  EXPECT_EQ(h.sup->marking_json()["places"]["raw"], 2);
  // The statistics start again with the new cell.
  EXPECT_EQ(h.sup->statistics().steps_completed, 0u);

  ASSERT_TRUE(h.run_to_complete()) << h.sup->state_reason();
  EXPECT_EQ(h.count("step.complete", "wash"), 2);
  EXPECT_EQ(h.count("step.complete", "press"), 5);  // 3 of the first run, 2 of the second
  EXPECT_EQ(h.sup->statistics().workpieces_done, 2u);
  EXPECT_EQ(h.sup->device_status_json("washer")["steps"], 2);
  h.expect_gap_free();
}

TEST(SupervisorReload, ABadCellIsRefusedWithEveryProblemAndTheOldOneStillRuns) {
  Harness h(cell_text(3));
  const std::size_t before = h.events.size();
  // The press is asked for an instruction it does not declare, and the washer's duration is bad.
  Cell bad = parse_cell(cell_text(2, true, "squash"), kFile);
  bad.devices[2].config["instructions"]["wash"]["duration_s"] = -1;
  ReloadResult r = h.sup->reload(std::move(bad));
  EXPECT_FALSE(r.ok);
  EXPECT_TRUE(r.error.empty());
  ASSERT_EQ(r.diagnostics.size(), 2u);
  EXPECT_EQ(r.diagnostics[0].file, kFile);
  EXPECT_EQ(r.diagnostics[0].pointer, "/devices/washer/instructions/wash/duration_s");
  EXPECT_EQ(r.diagnostics[1].pointer, "/net/transitions/press/do/instruction");
  EXPECT_NE(r.diagnostics[1].message.find("squash"), std::string::npos) << r.diagnostics[1].message;
  EXPECT_EQ(r.generation, 1u);
  EXPECT_EQ(r.state, State::Idle);

  // Nothing was published and nothing changed: the old cell runs to Complete.
  EXPECT_EQ(h.events.size(), before);
  EXPECT_EQ(h.sup->cell().name, "line");
  EXPECT_EQ(h.sup->generation(), 1u);
  EXPECT_EQ(h.sup->device_status_json("press")["state"], "active");
  ASSERT_TRUE(h.run_to_complete()) << h.sup->state_reason();
  EXPECT_EQ(h.count("step.complete", "inspect"), 3);
}

TEST(SupervisorReload, ARunningCellIsNotReplaced) {
  Harness h(cell_text(3));
  ASSERT_TRUE(h.sup->command(Command::Start).ok);
  ASSERT_TRUE(h.run_until([&] { return h.count("step.start", "press") == 2; }));
  ASSERT_EQ(h.sup->state(), State::Execute);
  ReloadResult r = h.sup->reload(parse_cell(cell_text(2, true), kFile));
  EXPECT_FALSE(r.ok);
  EXPECT_EQ(
      r.error,
      "the cell cannot be reloaded in state Execute (only in Idle, Stopped, Complete or Aborted)");
  EXPECT_TRUE(r.diagnostics.empty());
  EXPECT_EQ(r.state, State::Execute);

  ASSERT_TRUE(h.sup->command(Command::Hold).ok);
  ASSERT_TRUE(h.run_until_state(State::Held));
  EXPECT_EQ(
      h.sup->reload(parse_cell(cell_text(2, true), kFile)).error,
      "the cell cannot be reloaded in state Held (only in Idle, Stopped, Complete or Aborted)");
  ASSERT_TRUE(h.sup->command(Command::Unhold).ok);
  ASSERT_TRUE(h.run_until_state(State::Complete));
  EXPECT_EQ(h.count("step.complete", "inspect"), 3);
  EXPECT_EQ(h.sup->cell().name, "line");
}

TEST(SupervisorReload, AnAbortedCellIsReplacedAndItsInterruptedStepsGoWithIt) {
  Harness h(cell_text(3));
  ASSERT_TRUE(h.sup->command(Command::Start).ok);
  ASSERT_TRUE(h.run_until([&] { return h.count("step.start", "press") == 1; }));
  h.sup->estop("test");
  ASSERT_TRUE(h.run_until_state(State::Aborted));
  ASSERT_EQ(h.sup->state_json()["steps_to_retry"], 1);

  ReloadResult r = h.sup->reload(parse_cell(cell_text(1), kFile));
  ASSERT_TRUE(r.ok) << r.error;
  EXPECT_EQ(r.state, State::Idle);
  EXPECT_EQ(h.sup->state_json()["steps_to_retry"], 0);
  ASSERT_TRUE(h.run_to_complete()) << h.sup->state_reason();
  EXPECT_EQ(h.sup->statistics().workpieces_done, 1u);
  h.expect_gap_free();
}

TEST(SupervisorReload, WaitsForAManualInstruction) {
  Harness h(cell_text(3));
  ASSERT_TRUE(h.sup->set_mode(packml::Mode::Manual).ok);
  bool done = false;
  ASSERT_TRUE(
      h.sup->execute_manual("press", "press", Json::object(), [&](Outcome) { done = true; }).ok);
  EXPECT_EQ(h.sup->reload(parse_cell(cell_text(1), kFile)).error,
            "the cell cannot be reloaded while a manual instruction runs");
  ASSERT_TRUE(h.run_until([&] { return done; }));
  ReloadResult r = h.sup->reload(parse_cell(cell_text(1), kFile));
  ASSERT_TRUE(r.ok) << r.error;
  // The mode carries over.
  EXPECT_EQ(h.sup->mode(), packml::Mode::Manual);
}
