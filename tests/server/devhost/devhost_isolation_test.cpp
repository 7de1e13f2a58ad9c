// Isolation on one machine: the stall test plugin, in a process host that the real cellvisord
// starts ("host": "process", or --isolate-plugins), segfaults, aborts or loops forever in its
// second execute(). cellvisord stays up, the cell holds naming the device, and after the
// operator's stop, reset and start a restarted host finishes the cell.
#include <gtest/gtest.h>
#include <signal.h>

#include <set>

#include <api_harness.hpp>
#include <support/devhost.hpp>

namespace {

namespace fs = std::filesystem;
using apitest::Daemon;
using apitest::json;

constexpr int kDomain = 143;  // this test's own DDS domains: 143 and 145

fs::path cell_file() {
  return fs::path(CELLVISOR_SOURCE_DIR) / "tests/server/devhost/isolation_cell.json";
}

json device(cellvisor::server::api::ApiClient& api, const std::string& name) {
  for (const auto& d : api.call("device.list"))
    if (d["name"] == name) return d;
  return {};
}

class DevhostIsolationTest : public ::testing::TestWithParam<std::string> {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("devhost-isolation-" + std::to_string(::getpid()) + "-" + GetParam());
    fs::create_directories(dir_);
  }
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(dir_, ec);
    cellvisor::test::clean_dds_shm();
  }
  // The host's pid, from device.status.
  static pid_t host_pid(cellvisor::server::api::ApiClient& api, const std::string& name) {
    json s = api.call("device.status", {{"device", name}});
    return s["status"]["host"].value("pid", 0);
  }
  fs::path dir_;
};

TEST_P(DevhostIsolationTest, AFailingHostFaultsOnlyItsDeviceAndIsRestartedOnReset) {
  const std::string stall = GetParam();
  const fs::path once = dir_ / "stalled";
  Daemon d({"--dds-domain", std::to_string(kDomain), "--watchdog", "1", "--plugin-path",
            STALL_PLUGIN_DIR, "--devhost-log-dir", dir_.string(), "--set",
            "/devices/bad/stall=\"" + stall + "\"", "--set",
            "/devices/bad/once=\"" + once.string() + "\""},
           true, true, cell_file());
  auto api = d.client(apitest::kOperatorToken);
  const pid_t first = host_pid(api, "bad");
  ASSERT_GT(first, 0);
  EXPECT_NE(first, d.pid());
  EXPECT_EQ(device(api, "bad")["host"], "process");

  api.call("cell.command", {{"command", "start"}});
  json s = apitest::poll_state(api, "Held", std::chrono::seconds(90));
  ASSERT_EQ(s["state"], "Held") << s.dump() << d.stderr_text();
  EXPECT_TRUE(fs::exists(once));
  EXPECT_TRUE(d.running());  // cellvisord is still up
  EXPECT_NE(s.value("reason", "").find("bad"), std::string::npos) << s.dump();
  json bad = device(api, "bad");
  EXPECT_EQ(bad["state"], "fault");
  const std::string fault = bad.value("fault", "");
  // The host vanished (crashed, or exited after its watchdog caught the hang), named.
  EXPECT_NE(fault.find("host_lost"), std::string::npos) << fault;
  EXPECT_NE(fault.find("device bad"), std::string::npos) << fault;
  if (stall == "execute") {
    EXPECT_NE(d.stderr_text().find("watchdog: execute() did not return within 1 s"),
              std::string::npos)
        << d.stderr_text();
  }
  EXPECT_EQ(device(api, "robot")["state"], "active");  // the other device is untouched

  api.call("cell.command", {{"command", "stop"}});
  ASSERT_EQ(apitest::poll_state(api, "Stopped", std::chrono::seconds(30))["state"], "Stopped");
  api.call("cell.command", {{"command", "reset"}});
  // The host is brought back off the supervisor's thread: the API answers meanwhile, and says
  // Resetting until the host is up again (starting a process and finding it on DDS takes well
  // over the 10 ms between two questions).
  int resetting = 0;
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  do {
    s = api.call("cell.state");
    resetting += s["state"] == "Resetting";
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  } while (s["state"] == "Resetting" && std::chrono::steady_clock::now() < until);
  ASSERT_EQ(s["state"], "Idle") << s.dump() << d.stderr_text();
  EXPECT_GT(resetting, 0) << "the API did not answer while the host was being brought back";
  const pid_t second = host_pid(api, "bad");
  EXPECT_GT(second, 0);
  EXPECT_NE(second, first);  // a restarted host
  api.call("cell.command", {{"command", "start"}});
  s = apitest::poll_state(api, "Complete", std::chrono::seconds(60));
  ASSERT_EQ(s["state"], "Complete") << s.dump() << d.stderr_text();

  // The host's record: no instruction started twice across both runs of the host.
  const auto hl = cellvisor::test::read_host_log(dir_ / "bad.log");
  for (const auto& [id, n] : hl.starts) EXPECT_EQ(n, 1) << "instruction " << id;
  int ok = 0;
  for (const auto& [id, o] : hl.ends) ok += o.value("ok", false);
  EXPECT_EQ(ok, 3);
}

INSTANTIATE_TEST_SUITE_P(Stalls, DevhostIsolationTest,
                         ::testing::Values("segfault", "abort", "execute"),
                         [](const ::testing::TestParamInfo<std::string>& p) { return p.param; });

// --isolate-plugins puts every device in a process host of its own, the in-process sim_device
// too: the cell runs as before.
TEST(DevhostIsolateAll, EveryDeviceInItsOwnHost) {
  Daemon d({"--dds-domain", std::to_string(kDomain + 2), "--isolate-plugins", "--plugin-path",
            STALL_PLUGIN_DIR},
           true, true, cell_file());
  auto api = d.client(apitest::kOperatorToken);
  std::set<pid_t> pids;
  for (const auto& name : {"robot", "bad"}) {
    json s = api.call("device.status", {{"device", name}});
    ASSERT_EQ(s["status"]["host"]["kind"], "process") << s.dump();
    pids.insert(s["status"]["host"].value("pid", 0));
  }
  EXPECT_EQ(pids.size(), 2u);
  api.call("cell.command", {{"command", "start"}});
  json s = apitest::poll_state(api, "Complete", std::chrono::seconds(60));
  EXPECT_EQ(s["state"], "Complete") << s.dump() << d.stderr_text();
  cellvisor::test::clean_dds_shm();
}

}  // namespace
