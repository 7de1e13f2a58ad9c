// A remote device: the press of remote_cell.json, and Robot B of the light-machining cell (on its
// real stack, and as a timer), run in a cellvisor-devhost process of their own ("host":
// "dds:<name>"), the real cellvisord drives the cell over its API. The cell runs
// to Complete; a host killed with SIGKILL in the middle of a step faults the press with
// host_lost and holds the cell; the host restarted, the operator's stop, reset and start finish
// it, and the host's log shows no instruction started twice. Also across a real network
// interface: cellvisord and the host each in a network namespace of its own, joined by a veth.
#include <gtest/gtest.h>

#include <api_harness.hpp>
#include <support/devhost.hpp>
#include <support/netns.hpp>
#include <unistd.h>

namespace {

namespace fs = std::filesystem;
using apitest::Daemon;
using apitest::json;
using cellvisor::test::DevHostProcess;

constexpr int kDomain = 142;  // this test's own DDS domain

fs::path cell_file() { return fs::path(CELLVISOR_SOURCE_DIR) / "tests/server/devhost/remote_cell.json"; }

class DevhostRemoteTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("devhost-remote-" + std::to_string(::getpid()) + "-" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::create_directories(dir_);
    host_name_ = "press-" + std::to_string(::getpid());
  }
  void TearDown() override {
    host_.reset();
    std::error_code ec;
    fs::remove_all(dir_, ec);
    cellvisor::test::clean_dds_shm();
  }
  // The host of `plugin` (a file of CELLVISOR_PLUGIN_DIR), or the same host again.
  void start_host(const std::string& plugin = "cellvisor_sim_device.so") {
    if (!host_)
      host_ = std::make_unique<DevHostProcess>(
          fs::path(CELLVISOR_BINARY_DIR) / "bin/cellvisor-devhost",
          std::vector<std::string>{"--name", host_name_, "--domain", std::to_string(kDomain),
                                   "--plugin", std::string(CELLVISOR_PLUGIN_DIR) + "/" + plugin,
                                   "--log", log().string()},
          dir_ / "host.err");
    else
      host_->start();
  }
  // The light-machining cell (`cell` of cells/) with Robot B in the host.
  std::unique_ptr<Daemon> light_machining(const std::string& cell, std::vector<std::string> more) {
    std::vector<std::string> args = {"--dds-domain", std::to_string(kDomain), "--set",
                                     "/devices/robotB/host=\"dds:" + host_name_ + "\""};
    args.insert(args.end(), more.begin(), more.end());
    return std::make_unique<Daemon>(args, true, true,
                                    fs::path(CELLVISOR_SOURCE_DIR) / "cells" / cell);
  }
  std::unique_ptr<Daemon> daemon() {
    return std::make_unique<Daemon>(
        std::vector<std::string>{"--dds-domain", std::to_string(kDomain), "--set",
                                 "/devices/press/host=\"dds:" + host_name_ + "\""},
        true, true, cell_file());
  }
  fs::path log() const { return dir_ / "press.log"; }
  // Waits until the host has started an instruction it has not ended (mid-step).
  bool wait_mid_step() {
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (std::chrono::steady_clock::now() < until) {
      const auto hl = cellvisor::test::read_host_log(log());
      for (const auto& [id, n] : hl.starts)
        if (!hl.ends.count(id)) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    return false;
  }
  // The host's log after a run with one kill: every id started once, and how many instructions
  // ended well and how many never did.
  std::pair<int, int> finished_and_unfinished() {
    const auto hl = cellvisor::test::read_host_log(log());
    int finished = 0, unfinished = 0;
    for (const auto& [id, n] : hl.starts) {
      EXPECT_EQ(n, 1) << "instruction " << id << " started " << n << " times";
      if (hl.ends.count(id) && hl.ends.at(id)["ok"] == true)
        ++finished;
      else
        ++unfinished;
    }
    return {finished, unfinished};
  }
  json device(cellvisor::server::api::ApiClient& api, const std::string& name) {
    for (const auto& d : api.call("device.list"))
      if (d["name"] == name) return d;
    return {};
  }

  fs::path dir_;
  std::string host_name_;
  std::unique_ptr<DevHostProcess> host_;
};

TEST_F(DevhostRemoteTest, ACellWithAHostedDeviceRunsToComplete) {
  start_host();
  auto d = daemon();
  auto api = d->client(apitest::kOperatorToken);
  json press = device(api, "press");
  EXPECT_EQ(press["host"], "dds:" + host_name_) << press.dump();
  EXPECT_EQ(press["state"], "active");
  ASSERT_EQ(press["instructions"][0]["name"], "form");  // described by the host
  json status = api.call("device.status", {{"device", "press"}});
  EXPECT_EQ(status["status"]["host"]["state"], "attached") << status.dump();
  api.call("cell.command", {{"command", "start"}});
  json s = apitest::poll_state(api, "Complete", std::chrono::seconds(60));
  ASSERT_EQ(s["state"], "Complete") << s.dump() << d->stderr_text() << host_->text();
  const auto hl = cellvisor::test::read_host_log(log());
  EXPECT_EQ(hl.starts.size(), 3u);
  for (const auto& [id, n] : hl.starts) {
    EXPECT_EQ(n, 1) << "instruction " << id;
    EXPECT_EQ(hl.names.at(id), "form");
    EXPECT_EQ(hl.ends.at(id)["ok"], true);
  }
}

TEST_F(DevhostRemoteTest, AKilledHostFaultsItsDeviceAndTheCellFinishesAfterReset) {
  start_host();
  auto d = daemon();
  auto api = d->client(apitest::kOperatorToken);
  api.call("cell.command", {{"command", "start"}});
  // Mid-step: the host has started a form it has not ended.
  ASSERT_TRUE(wait_mid_step()) << host_->text();
  host_->kill();

  json s = apitest::poll_state(api, "Held", std::chrono::seconds(60));
  ASSERT_EQ(s["state"], "Held") << s.dump() << d->stderr_text();
  EXPECT_NE(s.value("reason", "").find("press"), std::string::npos) << s.dump();
  EXPECT_NE(s.value("reason", "").find("host_lost"), std::string::npos) << s.dump();
  json press = device(api, "press");
  EXPECT_EQ(press["state"], "fault");
  EXPECT_NE(press.value("fault", "").find("host_lost"), std::string::npos) << press.dump();
  EXPECT_NE(press.value("fault", "").find(host_name_), std::string::npos) << press.dump();
  json status = api.call("device.status", {{"device", "press"}});
  EXPECT_EQ(status["status"]["host"]["state"], "lost") << status.dump();
  // A reset without the host: the cell cannot come back, and says why.
  api.call("cell.command", {{"command", "stop"}});
  ASSERT_EQ(apitest::poll_state(api, "Stopped", std::chrono::seconds(30))["state"], "Stopped");

  cellvisor::test::clean_dds_shm();
  start_host();
  api.call("cell.command", {{"command", "reset"}});
  s = apitest::poll_state(api, "Idle", std::chrono::seconds(60));
  ASSERT_EQ(s["state"], "Idle") << s.dump() << d->stderr_text();
  EXPECT_EQ(device(api, "press")["state"], "active");
  api.call("cell.command", {{"command", "start"}});
  s = apitest::poll_state(api, "Complete", std::chrono::seconds(60));
  ASSERT_EQ(s["state"], "Complete") << s.dump() << d->stderr_text() << host_->text();

  // Nothing ran twice: every id started once; the one that the kill interrupted never ended,
  // its step was sent again under a new id; three forms finished.
  const auto [finished, unfinished] = finished_and_unfinished();
  EXPECT_EQ(finished, 3);
  EXPECT_EQ(unfinished, 1);
}

// Robot B on its real stack in a host of its own: the 3-RRRS modular_robot with its simulated
// CiA 402 drives on a virtual: bus, all in the cellvisor-devhost process, checked (its paths
// against joint rates and efforts) and driven by cellvisord over DDS. One workpiece in real time,
// the feeds raised to what the drives allow.
TEST_F(DevhostRemoteTest, TheLightMachiningCellRunsToCompleteWithRobotBOnItsRealStackInAHost) {
  start_host("cellvisor_modular_robot.so");
  auto d = light_machining(
      "light-machining-real.json",
      {"--param", "workpieces=1", "--set", "/net/transitions/B_mill/do/args/feed_mm_s=250", "--set",
       "/net/transitions/B_finish/do/args/feed_mm_s=250", "--set",
       "/devices/robotB/linear_speed_mm_s=250"});
  auto api = d->client(apitest::kOperatorToken);
  json robot = device(api, "robotB");
  EXPECT_EQ(robot["host"], "dds:" + host_name_) << robot.dump();
  EXPECT_EQ(robot["type"], "modular_robot");
  EXPECT_EQ(robot["state"], "active");
  // Its status comes from the host: the 6 actuated joints of its three legs.
  json status = api.call("device.status", {{"device", "robotB"}});
  EXPECT_EQ(status["status"]["host"]["state"], "attached") << status.dump();
  EXPECT_EQ(status["status"]["q"].size(), 6u) << status.dump();
  api.call("cell.command", {{"command", "start"}});
  json s = apitest::poll_state(api, "Complete", std::chrono::seconds(150));
  ASSERT_EQ(s["state"], "Complete") << s.dump() << d->stderr_text() << host_->text();
  // The rough and the finish pass, each started once and ended well, in the host.
  const auto hl = cellvisor::test::read_host_log(log());
  ASSERT_EQ(hl.starts.size(), 2u) << host_->text();
  for (const auto& [id, n] : hl.starts) {
    EXPECT_EQ(n, 1) << "instruction " << id;
    EXPECT_EQ(hl.names.at(id), "mill_path");
    EXPECT_EQ(hl.ends.at(id)["ok"], true) << hl.ends.at(id).dump();
  }
}

// The light-machining cell with Robot B (a sim_device here, its durations scaled down) in a
// host killed with SIGKILL while it mills: Robot B faults, the cell holds; the host restarted,
// the operator's stop, reset and start finish the batch, and no instruction ran twice.
TEST_F(DevhostRemoteTest, KillingRobotBsHostMidMillHoldsTheLightMachiningCellUntilItIsBack) {
  start_host();
  std::vector<std::string> scaled;
  const std::pair<const char*, double> durations[] = {
      {"/devices/robotA/instructions/pick/duration_s", 0.03},
      {"/devices/robotA/instructions/place/duration_s", 0.03},
      {"/devices/robotA/instructions/shift/duration_s", 0.05},
      {"/devices/robotB/instructions/mill/duration_s", 0.5},
      {"/devices/stage/instructions/move/duration_s", 0.03}};
  for (const auto& [ptr, v] : durations) scaled.insert(scaled.end(), {"--set", std::string(ptr) + "=" + json(v).dump()});
  auto d = light_machining("light-machining.json", scaled);
  auto api = d->client(apitest::kOperatorToken);
  api.call("cell.command", {{"command", "start"}});
  ASSERT_TRUE(wait_mid_step()) << host_->text();  // Robot B mills
  host_->kill();
  json s = apitest::poll_state(api, "Held", std::chrono::seconds(60));
  ASSERT_EQ(s["state"], "Held") << s.dump() << d->stderr_text();
  EXPECT_NE(s.value("reason", "").find("robotB"), std::string::npos) << s.dump();
  EXPECT_NE(s.value("reason", "").find("host_lost"), std::string::npos) << s.dump();
  api.call("cell.command", {{"command", "stop"}});
  ASSERT_EQ(apitest::poll_state(api, "Stopped", std::chrono::seconds(30))["state"], "Stopped");
  cellvisor::test::clean_dds_shm();
  start_host();
  api.call("cell.command", {{"command", "reset"}});
  ASSERT_EQ(apitest::poll_state(api, "Idle", std::chrono::seconds(60))["state"], "Idle")
      << d->stderr_text();
  api.call("cell.command", {{"command", "start"}});
  s = apitest::poll_state(api, "Complete", std::chrono::seconds(90));
  ASSERT_EQ(s["state"], "Complete") << s.dump() << d->stderr_text() << host_->text();
  EXPECT_EQ(api.call("net.marking")["places"]["fixture.done"], 4);
  // Every id once; the pass the kill cut off never ended and was sent again under a new id:
  // a rough and a finish pass for each of the 4 workpieces finished.
  const auto [finished, unfinished] = finished_and_unfinished();
  EXPECT_EQ(finished, 8);
  EXPECT_EQ(unfinished, 1);
}

TEST_F(DevhostRemoteTest, AcrossAVethPairAHostInANamespaceOfItsOwnServesTheCellToComplete) {
  if (::geteuid() != 0) GTEST_SKIP() << "skipped: network namespaces need root (ip netns)";
  cellvisor::test::NamespacePair ns("cvhost");
  if (!ns.ok) GTEST_SKIP() << "skipped: network namespaces cannot be made here: " << ns.why;
  // The host in namespace b, cellvisord in namespace a (without the API: its loopback is the
  // namespace's own), the cell run by itself to its end.
  const fs::path bin = fs::path(CELLVISOR_BINARY_DIR) / "bin";
  const std::string host = "ip netns exec " + ns.b + " timeout 120 " +
                           (bin / "cellvisor-devhost").string() + " --name " + host_name_ +
                           " --domain " + std::to_string(kDomain) + " --plugin " +
                           CELLVISOR_PLUGIN_DIR + "/cellvisor_sim_device.so --log " +
                           log().string() + " 2>" + (dir_ / "host.err").string();
  const std::string daemon = "ip netns exec " + ns.a + " timeout 120 " +
                             (bin / "cellvisord").string() + " " + cell_file().string() +
                             " --no-api --autostart --exit-when-complete --dds-domain " +
                             std::to_string(kDomain) + " --set '/devices/press/host=\"dds:" +
                             host_name_ + "\"' 2>" + (dir_ / "cellvisord.err").string();
  const long before = ns.received_by_b();
  const auto r = cellvisor::test::run(
      host + " & h=$!; " + daemon + "; c=$?; kill $h; wait $h; echo $c", (dir_ / "run").string());
  EXPECT_EQ(r.out, "0\n") << cellvisor::test::read_file((dir_ / "cellvisord.err").string())
                          << cellvisor::test::read_file((dir_ / "host.err").string());
  EXPECT_GT(ns.received_by_b(), before);
  const auto hl = cellvisor::test::read_host_log(log());
  EXPECT_EQ(hl.starts.size(), 3u);
  for (const auto& [id, n] : hl.starts) {
    EXPECT_EQ(n, 1) << "instruction " << id;
    EXPECT_EQ(hl.ends.at(id)["ok"], true);
  }
}

TEST_F(DevhostRemoteTest, AMissingHostIsALocatedErrorAtLoad) {
  // No host runs under this name: cellvisord refuses the cell and names device and host.
  apitest::Daemon d({"--dds-domain", std::to_string(kDomain), "--set",
                     "/devices/press/host=\"dds:nobody-" + host_name_ + "\"", "--check"},
                    true, false, cell_file());
  auto code = d.wait_exit(std::chrono::seconds(60));
  ASSERT_TRUE(code.has_value());
  EXPECT_EQ(*code, 2);
  const std::string err = d.stderr_text() + d.stdout_text();
  EXPECT_NE(err.find("/devices/press/host"), std::string::npos) << err;
  EXPECT_NE(err.find("nobody-" + host_name_), std::string::npos) << err;
}

TEST_F(DevhostRemoteTest, VirtualTimeRefusesAHostedDeviceWithWords) {
  apitest::Daemon d({"--virtual-time", "--check"}, true, false, cell_file());
  auto code = d.wait_exit(std::chrono::seconds(60));
  ASSERT_TRUE(code.has_value());
  EXPECT_EQ(*code, 2);
  const std::string err = d.stderr_text() + d.stdout_text();
  EXPECT_NE(err.find("/devices/press/host"), std::string::npos) << err;
  EXPECT_NE(err.find("real time only"), std::string::npos) << err;
}

TEST_F(DevhostRemoteTest, AHostTheSchemaRefusesIsOneLocatedError) {
  apitest::Daemon d({"--check", "--set", "/devices/press/host=\"ssh:press\""}, true, false,
                    cell_file());
  auto code = d.wait_exit(std::chrono::seconds(60));
  ASSERT_TRUE(code.has_value());
  EXPECT_EQ(*code, 2);
  const std::string err = d.stderr_text() + d.stdout_text();
  EXPECT_NE(err.find("/devices/press/host: \"ssh:press\" does not match"), std::string::npos) << err;
  EXPECT_NE(err.find("1 error in"), std::string::npos) << err;  // no host asked, nothing more
}

}  // namespace
