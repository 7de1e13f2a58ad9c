// The master and a drive simulator in another process on one cellvisor-canhub bus, in real
// time, with python-can and cellvisor-co on the same bus.
#include "process.hpp"

#pragma GCC diagnostic ignored "-Wmissing-field-initializers"

#include <boost/asio/io_context.hpp>
#include <cellvisor/can/bus.hpp>
#include <cellvisor/canopen/cia402_drive.hpp>
#include <cellvisor/canopen/master.hpp>
#include <cellvisor/clocks.hpp>
#include <gtest/gtest.h>

#include <filesystem>
#include <future>

using namespace cellvisor;
using namespace cellvisor::canopen;
using namespace std::chrono_literals;
using cotest::Process;

namespace {

struct RealCell {
  boost::asio::io_context io;
  RealClock clock;

  bool run_until(const std::function<bool()>& pred, std::chrono::milliseconds limit) {
    const auto deadline = std::chrono::steady_clock::now() + limit;
    while (!pred()) {
      if (std::chrono::steady_clock::now() >= deadline) return false;
      io.restart();
      io.run_one_for(10ms);
    }
    return true;
  }
  // Runs a command to its end while this process's event loop keeps going (its heartbeat
  // must not stop while another tool works on the bus).
  std::pair<std::string, int> run_tool(const std::string& cmd) {
    auto result = std::async(std::launch::async, [cmd] { return cotest::run_command(cmd); });
    run_until([&] { return result.wait_for(0s) == std::future_status::ready; }, 30000ms);
    return result.get();
  }
  Status await(const std::function<void(DoneHandler)>& op, std::chrono::milliseconds limit = 10s) {
    std::optional<Status> result;
    op([&](const Status& s) { result = s; });
    if (!run_until([&] { return result.has_value(); }, limit))
      return Status::failure("test_timeout", "no completion within the test's limit");
    return *result;
  }
};

}  // namespace

TEST(CanopenThroughHub, MasterDrivesASimulatorProcess) {
  Process hub({CELLVISOR_CANHUB, "--listen", "127.0.0.1:0", "--quiet"});
  auto listening = hub.read_line(5s);
  ASSERT_TRUE(listening) << "cellvisor-canhub did not start";
  const auto port = listening->substr(listening->rfind(':') + 1);
  const std::string uri = "socketcand:127.0.0.1:" + port + "/co";

  Process py({"/usr/bin/python3", CELLVISOR_SOURCE_DIR "/tests/sdk/canopen/pycan_listen.py", "127.0.0.1", port, "co", "3"});
  ASSERT_EQ(py.read_line(10s), "ready");

  RealCell cell;
  auto bus = can::open_bus(uri, cell.io.get_executor(), cell.clock);
  ASSERT_TRUE(cell.run_until([&] { return bus->state() == can::BusState::active; }, 5000ms));
  Master master(*bus, cell.clock, cell.io.get_executor());
  master.produce_heartbeat(100ms);

  std::optional<Status> booted;
  master.wait_boot(3, [&](const Status& s) { booted = s; }, 5s);
  Process sim({CELLVISOR_DRIVE_SIM, "--bus", uri, "--node", "3"});
  ASSERT_TRUE(cell.run_until([&] { return booted.has_value(); }, 6000ms));
  ASSERT_TRUE(*booted) << booted->message;

  Cia402Drive drive(master, 3, {.name = "sim3", .heartbeat_ms = 50, .heartbeat_timeout_ms = 300});
  auto s = cell.await([&](DoneHandler d) { drive.configure(d); });
  ASSERT_TRUE(s) << s.message;
  s = cell.await([&](DoneHandler d) { drive.enable(d); });
  ASSERT_TRUE(s) << s.message;
  s = cell.await([&](DoneHandler d) { drive.move_pp(30'000, 150'000, d); });
  ASSERT_TRUE(s) << s.message;
  std::uint64_t pos = 0;
  s = cell.await([&](DoneHandler d) {
    master.sdo_read(3, 0x6064, 0, [&, d](const Status& st, std::uint64_t v) { pos = v; d(st); });
  });
  ASSERT_TRUE(s) << s.message;
  EXPECT_NEAR(double(std::int32_t(std::uint32_t(pos))), 30'000.0, 10.0);

  // python-can on the same hub saw the node's traffic.
  auto seen = py.read_line(10s);
  ASSERT_TRUE(seen);
  EXPECT_EQ(*seen, "seen heartbeat sdo-response tpdo1");

  // cellvisor-co, a third process, reads the identity and sees the drive's state.
  auto [out, rc] = cell.run_tool(std::string(CELLVISOR_CO) + " --bus " + uri + " sdo read 3 1018 1 u32");
  EXPECT_EQ(rc, 0);
  EXPECT_EQ(out, "0x1018:01 = 3297 (0x00000CE1)\n");
  std::tie(out, rc) = cell.run_tool(std::string(CELLVISOR_CO) + " --bus " + uri + " drive 3 state");
  EXPECT_EQ(rc, 0);
  EXPECT_NE(out.find("node 3: operation enabled"), std::string::npos) << out;
  std::tie(out, rc) = cell.run_tool(std::string(CELLVISOR_CO) + " --bus " + uri + " --timeout 200 sdo read 9 1000 0 2>&1");
  EXPECT_EQ(rc, 1);
  EXPECT_EQ(out, "cellvisor-co: node 9: SDO upload 0x1000:00 timed out after 200 ms (no response) [timeout]\n");

  // The simulator dies: its heartbeat loss is reported within the consumer timeout.
  std::optional<std::chrono::steady_clock::time_point> lost;
  master.on_event([&](const NodeEvent& e) {
    if (e.kind == NodeEvent::Kind::heartbeat_lost && e.node == 3) lost = std::chrono::steady_clock::now();
  });
  cell.run_until([] { return false; }, 200ms);
  const auto killed = std::chrono::steady_clock::now();
  sim.kill(SIGKILL);
  ASSERT_TRUE(cell.run_until([&] { return lost.has_value(); }, 3000ms));
  // The exact bound is checked in virtual time (drive_test); here, in real time on a shared
  // machine, only that it is the heartbeat timeout that fired and not something much later.
  EXPECT_GE(*lost - killed, 200ms);
  EXPECT_LE(*lost - killed, 300ms + 1000ms);
  EXPECT_TRUE(drive.heartbeat_lost());
}
