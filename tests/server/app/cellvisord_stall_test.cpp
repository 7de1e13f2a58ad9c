// cellvisord as a separate process in real time on a cell with a device that gets stuck (the
// stall test plugin, a real .so): its execute() never returns, or its status() blocks. The
// watchdog faults it by name, the API answers over a real socket all along, the press step's
// timeout_s still fires, the cell holds and can be aborted (the e-stop reaching the other
// device), and SIGTERM ends the daemon cleanly, saying which device was abandoned.
#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <thread>

#include "integration/api_harness.hpp"
#include "support/run.hpp"

using apitest::Daemon;
using apitest::RawConnection;
using apitest::rpc;
using nlohmann::json;
using namespace std::chrono_literals;
namespace fs = std::filesystem;

namespace {

const fs::path kCell = fs::path(CELLVISOR_SOURCE_DIR) / "tests/server/app/stall_cell.json";

class StallDaemon {
 public:
  // spinner_stall: "execute" or "status".
  StallDaemon(const std::string& name, const std::string& spinner_stall)
      : dir_(fs::path(::testing::TempDir()) / ("cellvisord_stall_" + name)) {
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    daemon_.emplace(
        std::vector<std::string>{"--autostart", "--event-log", events_file(), "--plugin-path",
                                 STALL_PLUGIN_DIR, "--set",
                                 "/devices/spinner/stall=\"" + spinner_stall + "\"", "--set",
                                 "/devices/spinner/log=\"" + log_file("spinner") + "\"", "--set",
                                 "/devices/other/log=\"" + log_file("other") + "\""},
        true, true, kCell);
    api_.emplace(daemon_->port());
    EXPECT_EQ(call("session.login", {{"token", apitest::kOperatorToken}})["result"]["role"],
              "operator");
  }

  Daemon& daemon() { return *daemon_; }
  std::string events_file() const { return (dir_ / "events.jsonl").string(); }
  std::string log_file(const std::string& device) const {
    return (dir_ / (device + ".log")).string();
  }
  std::string log(const std::string& device) const {
    return cellvisor::test::read_file(log_file(device));
  }
  std::vector<json> events() const { return cellvisor::test::read_json_lines(events_file()); }

  // One request on the operator's connection; its answer must come within a second, well
  // inside the watchdog's 2 s: a daemon held by the stuck device would not answer in time.
  json call(const std::string& method, json params = nullptr,
            std::chrono::milliseconds within = 1000ms) {
    const int id = ++id_;
    api_->send(rpc(id, method, std::move(params)).dump() + "\n");
    for (;;) {
      json m = api_->message(within);  // throws when nothing came in time
      if (m.contains("id") && m["id"] == id) return m;
    }
  }

  // The first event of `kind` (and device, if given) once it is in the event log; the API is
  // asked for the state every 100 ms meanwhile.
  std::optional<json> wait_event(const std::string& kind, const std::string& device = {},
                                 std::chrono::milliseconds limit = 15s) {
    const auto until = std::chrono::steady_clock::now() + limit;
    while (std::chrono::steady_clock::now() < until) {
      for (const auto& e : events())
        if (e["kind"] == kind && (device.empty() || e.value("device", "") == device)) return e;
      EXPECT_TRUE(call("cell.state").contains("result"));
      std::this_thread::sleep_for(100ms);
    }
    return std::nullopt;
  }
  bool wait_state(const std::string& state, std::chrono::milliseconds limit = 15s) {
    const auto until = std::chrono::steady_clock::now() + limit;
    while (std::chrono::steady_clock::now() < until) {
      if (call("cell.state")["result"]["state"] == state) return true;
      std::this_thread::sleep_for(50ms);
    }
    return false;
  }

 private:
  fs::path dir_;
  std::optional<Daemon> daemon_;
  std::optional<RawConnection> api_;
  int id_ = 0;
};

TEST(CellvisordStall, AnExecuteThatNeverReturnsIsAbandonedWhileTheApiAnswers) {
  StallDaemon d("execute", "execute");
  ASSERT_TRUE(d.wait_event("step.start", "spinner").has_value()) << d.daemon().stderr_text();
  // The spinner is stuck from here on; the API answers, and the press step's timeout fires.
  auto fault = d.wait_event("device.fault", "spinner");
  ASSERT_TRUE(fault.has_value()) << d.daemon().stderr_text();
  EXPECT_EQ((*fault)["code"], "watchdog");
  EXPECT_NE((*fault)["message"].get<std::string>().find("execute() did not return within 2 s"),
            std::string::npos)
      << fault->dump();
  std::optional<json> timed_out;
  for (const auto& e : d.events())
    if (e["kind"] == "step.fail" && e["transition"] == "form") timed_out = e;
  ASSERT_TRUE(timed_out.has_value());
  EXPECT_EQ((*timed_out)["error"]["code"], "timeout");
  EXPECT_LT((*timed_out)["time"].get<double>(), (*fault)["time"].get<double>());
  const json status = d.call("device.status", {{"device", "spinner"}});
  EXPECT_EQ(status["result"]["state"], "fault") << status.dump();

  // Held once the other device's step is done; the e-stop reaches it and the cell aborts.
  ASSERT_TRUE(d.wait_state("Held")) << d.daemon().stderr_text();
  const json estop = d.call("cell.estop", {{"reason", "stall test"}});
  ASSERT_TRUE(estop.contains("result")) << estop.dump();
  ASSERT_TRUE(d.wait_state("Aborted")) << d.daemon().stderr_text();
  EXPECT_NE(d.log("other").find("emergency_stop"), std::string::npos) << d.log("other");
  EXPECT_EQ(d.log("spinner"), "configure\nactivate\nexecute 1 on dev:spinner\n");

  ::kill(d.daemon().pid(), SIGTERM);
  EXPECT_EQ(d.daemon().wait_exit(10s), std::optional<int>(0)) << d.daemon().stderr_text();
  const std::string err = d.daemon().stderr_text();
  EXPECT_NE(err.find("[spinner] watchdog: execute() did not return within 2 s"), std::string::npos)
      << err;
  EXPECT_NE(err.find("device \"spinner\" was abandoned by the watchdog"), std::string::npos) << err;
}

TEST(CellvisordStall, AStatusThatBlocksIsAbandonedWhileTheApiAnswers) {
  StallDaemon d("status", "status");
  ASSERT_TRUE(d.wait_event("step.start", "other").has_value()) << d.daemon().stderr_text();
  // device.status on a second connection waits for the blocked status(); the first one goes on.
  RawConnection second(d.daemon().port());
  second.send(rpc(1, "session.login", {{"token", apitest::kObserverToken}}).dump() + "\n");
  ASSERT_TRUE(second.message().contains("result"));
  second.send(rpc(2, "device.status", {{"device", "spinner"}}).dump() + "\n");
  for (int i = 0; i < 5; ++i) {
    EXPECT_TRUE(d.call("cell.state").contains("result"));
    EXPECT_TRUE(d.call("device.status", {{"device", "press"}}).contains("result"));
    std::this_thread::sleep_for(100ms);
  }
  // The watchdog answers it: the device is faulted and abandoned.
  const json answer = second.message(10s);
  ASSERT_TRUE(answer.contains("result")) << answer.dump();
  EXPECT_EQ(answer["result"]["state"], "fault") << answer.dump();
  EXPECT_NE(answer["result"]["status"]["error"].get<std::string>().find("abandoned"),
            std::string::npos)
      << answer.dump();
  auto fault = d.wait_event("device.fault", "spinner");
  ASSERT_TRUE(fault.has_value());
  EXPECT_EQ((*fault)["code"], "watchdog");
  EXPECT_NE((*fault)["message"].get<std::string>().find("status() did not return within 2 s"),
            std::string::npos)
      << fault->dump();

  ASSERT_TRUE(d.wait_state("Held")) << d.daemon().stderr_text();
  const json abort = d.call("cell.command", {{"command", "abort"}});
  ASSERT_TRUE(abort.contains("result")) << abort.dump();
  ASSERT_TRUE(d.wait_state("Aborted")) << d.daemon().stderr_text();

  ::kill(d.daemon().pid(), SIGTERM);
  EXPECT_EQ(d.daemon().wait_exit(10s), std::optional<int>(0)) << d.daemon().stderr_text();
  EXPECT_NE(d.daemon().stderr_text().find("device \"spinner\" was abandoned by the watchdog"),
            std::string::npos)
      << d.daemon().stderr_text();
}

TEST(CellvisordStall, SigtermWhileADeviceIsStuckStopsTheDaemon) {
  // The signal comes before the watchdog has noticed: shutting down, the daemon waits for the
  // stuck device at most one watchdog limit, abandons it and exits.
  StallDaemon d("sigterm", "execute");
  ASSERT_TRUE(d.wait_event("step.start", "spinner").has_value()) << d.daemon().stderr_text();
  EXPECT_FALSE(d.wait_event("device.fault", "spinner", 300ms).has_value());
  ::kill(d.daemon().pid(), SIGTERM);
  EXPECT_EQ(d.daemon().wait_exit(10s), std::optional<int>(0)) << d.daemon().stderr_text();
  const std::string err = d.daemon().stderr_text();
  EXPECT_NE(err.find("signal 15: stopping"), std::string::npos) << err;
  EXPECT_NE(err.find("device \"spinner\" was abandoned by the watchdog"), std::string::npos) << err;
  // The other devices were deactivated; the stuck one got nothing after its execute().
  EXPECT_NE(d.log("other").find("deactivate"), std::string::npos) << d.log("other");
  EXPECT_EQ(d.log("spinner"), "configure\nactivate\nexecute 1 on dev:spinner\n");
  EXPECT_EQ(d.events().back()["state"], "Stopped");
}

}  // namespace
