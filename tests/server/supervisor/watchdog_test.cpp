// The supervisor in process in real time, each device on a thread of its own, with the stall
// test plugin (a real .so): an execute() that never returns and a status() that blocks are
// faulted by the watchdog while the supervisor's thread keeps running its timers; the e-stop
// reaches the other devices and nothing more is sent to the abandoned one. In virtual time the
// devices stay on the supervisor's thread.
#include <gtest/gtest.h>
#include <pthread.h>

#include <cellvisor/clocks.hpp>
#include <cellvisor/server/supervisor.hpp>
#include <chrono>
#include <filesystem>
#include <thread>

#include "support/run.hpp"
#include "support/virtual_time.hpp"

using namespace cellvisor;
using namespace cellvisor::server;
using namespace std::chrono_literals;
using packml::Command;
using packml::State;

namespace {

namespace fs = std::filesystem;

// spinner: the device under test ("stall": how it gets stuck); other: a well-behaved one.
std::string stall_cell(const std::string& spinner_stall) {
  return R"({
    "cell": "stall",
    "devices": {
      "spinner": {"type": "stall", "stall": ")" +
         spinner_stall + R"(", "log": "spinner.log"},
      "other": {"type": "stall", "duration_s": 0.05, "log": "other.log"}
    },
    "net": {
      "places": {"a": {"tokens": 1}, "a_done": {}, "c": {"tokens": 1}, "c_done": {}},
      "transitions": {
        "spin": {"in": {"a": 1}, "out": {"a_done": 1}, "do": {"device": "spinner", "instruction": "work"}},
        "work": {"in": {"c": 1}, "out": {"c_done": 1}, "do": {"device": "other", "instruction": "work"}}
      },
      "final": [{"a_done": 1, "c_done": 1}]
    }
  })";
}

class Harness {
 public:
  Harness(const std::string& name, const std::string& text, Clock& clock,
          SupervisorOptions options = {})
      : dir(fs::path(::testing::TempDir()) / ("watchdog_" + name)), clock(clock) {
    fs::remove_all(dir);
    fs::create_directories(dir);
    plugins.load(STALL_PLUGIN);
    sup = std::make_unique<Supervisor>(io, clock, plugins, parse_cell(text, dir / "cell.json", {}),
                                       options);
    diagnostics = sup->prepare();
    sup->subscribe([this](const Event& e) { events.push_back(e); });
  }

  // The test's thread is the supervisor's: it runs the io_context until pred holds.
  bool run_until(const std::function<bool()>& pred, std::chrono::milliseconds limit = 20s) {
    const auto until = std::chrono::steady_clock::now() + limit;
    while (!pred()) {
      if (std::chrono::steady_clock::now() > until) return false;
      if (io.stopped()) io.restart();
      io.run_one_for(5ms);
    }
    return true;
  }
  bool run_until_state(State s) {
    return run_until([&] { return sup->state() == s; });
  }
  const Event* first(const std::string& kind, const std::string& device = {}) const {
    for (const auto& e : events)
      if (e.kind == kind && (device.empty() || e.data.value("device", "") == device)) return &e;
    return nullptr;
  }
  std::string log(const std::string& device) const {
    return test::read_file((dir / (device + ".log")).string());
  }

  fs::path dir;
  PluginRegistry plugins;
  boost::asio::io_context io;
  Clock& clock;
  std::unique_ptr<Supervisor> sup;
  std::vector<Diagnostic> diagnostics;
  std::vector<Event> events;
};

SupervisorOptions limit(std::chrono::milliseconds ms) {
  SupervisorOptions o;
  o.watchdog = ms;
  return o;
}

TEST(Watchdog, AnExecuteThatNeverReturnsIsAbandonedAndTheCellHolds) {
  RealClock clock;
  Harness h("execute", stall_cell("execute"), clock, limit(1000ms));
  ASSERT_TRUE(h.diagnostics.empty()) << h.diagnostics[0].message;
  EXPECT_TRUE(h.sup->device_threads());
  h.sup->bring_up();
  ASSERT_TRUE(h.run_until_state(State::Idle)) << h.sup->state_reason();
  ASSERT_TRUE(h.sup->command(Command::Start).ok);
  // A timer of the supervisor's own, due while the spinner spins.
  std::optional<TimePoint> timer_ran;
  const TimePoint started = clock.now();
  Timer probe(clock, h.io.get_executor());
  probe.start_after(50ms, [&] { timer_ran = clock.now(); });

  ASSERT_TRUE(h.run_until_state(State::Held)) << h.sup->state_reason();
  const Event* fault = h.first("device.fault", "spinner");
  ASSERT_NE(fault, nullptr);
  EXPECT_EQ(fault->data["code"], "watchdog");
  EXPECT_NE(fault->data["message"].get<std::string>().find("execute() did not return within 1 s"),
            std::string::npos)
      << fault->data.dump();
  ASSERT_TRUE(timer_ran.has_value());
  EXPECT_LT(*timer_ran, fault->time) << "the supervisor's timer waited for the stuck device";
  EXPECT_GE(fault->time - started, 1000ms);
  // Its step failed with the watchdog's code; the other device's step completed.
  bool spin_failed = false, work_done = false;
  for (const auto& e : h.events) {
    if (e.kind == "step.fail" && e.data["transition"] == "spin")
      spin_failed = e.data["error"]["code"] == "watchdog";
    if (e.kind == "step.complete" && e.data["transition"] == "work") work_done = true;
  }
  EXPECT_TRUE(spin_failed);
  EXPECT_TRUE(work_done);
  EXPECT_NE(h.sup->state_reason().find("spinner"), std::string::npos) << h.sup->state_reason();
  ASSERT_EQ(h.sup->abandoned_devices().size(), 1U);
  EXPECT_EQ(h.sup->abandoned_devices()[0], "spinner: execute() did not return within 1 s");
  const Json status = h.sup->device_status_json("spinner");
  EXPECT_EQ(status["state"], "fault");
  EXPECT_TRUE(status.contains("abandoned")) << status.dump();

  // The e-stop reaches the other device; the abandoned one gets nothing more, and the cell aborts.
  h.sup->estop("test");
  ASSERT_TRUE(h.run_until_state(State::Aborted)) << h.sup->state_reason();
  ASSERT_TRUE(
      h.run_until([&] { return h.log("other").find("emergency_stop") != std::string::npos; }));
  // Clear and Reset try to bring the devices back: the abandoned one stays out.
  ASSERT_TRUE(h.sup->command(Command::Clear).ok);
  ASSERT_TRUE(h.run_until_state(State::Stopped));
  ASSERT_TRUE(h.sup->command(Command::Reset).ok);
  ASSERT_TRUE(h.run_until_state(State::Stopped));
  EXPECT_NE(h.sup->state_reason().find("spinner"), std::string::npos) << h.sup->state_reason();
  EXPECT_EQ(h.log("spinner"), "configure\nactivate\nexecute 1 on dev:spinner\n");
}

TEST(Watchdog, AStatusThatBlocksIsAbandonedAndItsRequestAnswered) {
  RealClock clock;
  Harness h("status", stall_cell("status"), clock, limit(1000ms));
  ASSERT_TRUE(h.diagnostics.empty()) << h.diagnostics[0].message;
  h.sup->bring_up();
  ASSERT_TRUE(h.run_until_state(State::Idle)) << h.sup->state_reason();
  std::optional<Json> blocked, fine;
  h.sup->device_status("spinner", [&](Json j) { blocked = std::move(j); });
  h.sup->device_status("other", [&](Json j) { fine = std::move(j); });
  EXPECT_FALSE(blocked.has_value());  // answered on the supervisor's thread, later
  ASSERT_TRUE(h.run_until([&] { return fine.has_value(); }));
  EXPECT_FALSE(blocked.has_value())
      << "the blocked status() was answered before the well-behaved one";
  EXPECT_EQ((*fine)["status"]["calls"], 0);
  ASSERT_TRUE(h.run_until([&] { return blocked.has_value(); }));
  EXPECT_EQ((*blocked)["state"], "fault");
  EXPECT_NE((*blocked)["status"]["error"].get<std::string>().find("abandoned"), std::string::npos)
      << blocked->dump();
  const Event* fault = h.first("device.fault", "spinner");
  ASSERT_NE(fault, nullptr);
  EXPECT_EQ(fault->data["code"], "watchdog");
  EXPECT_NE(fault->data["message"].get<std::string>().find("status()"), std::string::npos)
      << fault->data.dump();
  // The well-behaved device still runs: Start holds at once on the faulted spinner.
  ASSERT_TRUE(h.sup->command(Command::Start).ok);
  ASSERT_TRUE(h.run_until_state(State::Held)) << h.sup->state_reason();
  EXPECT_NE(h.sup->state_reason().find("spinner"), std::string::npos) << h.sup->state_reason();
}

TEST(Watchdog, CallsWithinTheLimitAreNotFaults) {
  RealClock clock;
  Harness h("within", stall_cell("none"), clock);
  ASSERT_TRUE(h.diagnostics.empty()) << h.diagnostics[0].message;
  h.sup->bring_up();
  ASSERT_TRUE(h.run_until_state(State::Idle)) << h.sup->state_reason();
  ASSERT_TRUE(h.sup->command(Command::Start).ok);
  ASSERT_TRUE(h.run_until_state(State::Complete)) << h.sup->state_reason();
  EXPECT_EQ(h.first("device.fault"), nullptr);
  EXPECT_TRUE(h.sup->abandoned_devices().empty());
  // Each device ran on its own thread, not on the supervisor's (the test's).
  EXPECT_EQ(h.log("spinner"), "configure\nactivate\nexecute 1 on dev:spinner\n");
  EXPECT_EQ(h.log("other"), "configure\nactivate\nexecute 1 on dev:other\n");
  h.sup->shut_down();
  EXPECT_NE(h.log("other").find("deactivate"), std::string::npos);
}

TEST(Watchdog, InVirtualTimeDevicesRunOnTheSupervisorsThread) {
  pthread_setname_np(pthread_self(), "supervisor");
  VirtualClock clock;
  Harness h("virtual", stall_cell("none"), clock);
  ASSERT_TRUE(h.diagnostics.empty()) << h.diagnostics[0].message;
  EXPECT_FALSE(h.sup->device_threads());
  h.sup->bring_up();
  ASSERT_TRUE(test::run_virtual_until(h.io, clock, [&] { return h.sup->state() == State::Idle; }));
  ASSERT_TRUE(h.sup->command(Command::Start).ok);
  ASSERT_TRUE(
      test::run_virtual_until(h.io, clock, [&] { return h.sup->state() == State::Complete; }));
  EXPECT_EQ(h.log("other"), "configure\nactivate\nexecute 1 on supervisor\n");
}

}  // namespace
