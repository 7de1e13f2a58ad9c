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
  EXPECT_EQ(out,
            "cellvisor-co: node 9: SDO upload 0x1000:00 timed out after 200 ms (no response, 3 "
            "attempts) [timeout]\n");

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

namespace {

// A cellvisor-canhub process and the bus URI of one of its buses.
struct HubProcess {
  explicit HubProcess(const std::string& listen = "127.0.0.1:0")
      : process({CELLVISOR_CANHUB, "--listen", listen, "--quiet"}) {
    auto line = process.read_line(5s);
    if (!line) throw std::runtime_error("cellvisor-canhub did not start");
    port = line->substr(line->rfind(':') + 1);
  }
  std::string uri(const std::string& bus = "co") const { return "socketcand:127.0.0.1:" + port + "/" + bus; }
  Process process;
  std::string port;
};

}  // namespace

TEST(CanopenThroughHub, ABringUpStartedWhileTheSessionOpensLosesNothing) {
  HubProcess hub;
  Process sim({CELLVISOR_DRIVE_SIM, "--bus", hub.uri(), "--node", "5"});
  ASSERT_TRUE(sim.read_line(5s)) << "the drive simulator did not boot";
  RealCell cell;
  // Sent at once, the reset is dropped: the session is still being set up.
  {
    auto bus = can::open_bus(hub.uri(), cell.io.get_executor(), cell.clock);
    Master master(*bus, cell.clock, cell.io.get_executor());
    auto s = cell.await([&](DoneHandler d) { master.reset_node(5, d, 1000ms); });
    EXPECT_EQ(s.code, "boot_timeout") << s.message;
    EXPECT_GE(bus->statistics().tx_dropped, 1u);
  }
  // Started on the bus's "open" notification, the same bring-up goes through.
  auto bus = can::open_bus(hub.uri(), cell.io.get_executor(), cell.clock);
  Master master(*bus, cell.clock, cell.io.get_executor());
  ASSERT_NE(bus->state(), can::BusState::active);
  auto s = cell.await([&](DoneHandler d) {
    master.when_bus_open([&, d](const Status& open) {
      if (!open) return d(open);
      master.reset_node(5, d, 3000ms);
    }, 5000ms);
  });
  ASSERT_TRUE(s) << s.message;
  EXPECT_EQ(bus->statistics().tx_dropped, 0u);
  // Once open, it completes at once.
  bool at_once = false;
  master.when_bus_open([&](const Status& st) { at_once = st.ok(); }, 1ms);
  EXPECT_TRUE(at_once);
}

TEST(CanopenThroughHub, AfterTheHubRestartsTheBringUpWaitsForTheNewSession) {
  std::optional<HubProcess> hub;
  hub.emplace();
  const std::string port = hub->port;
  const std::string uri = hub->uri();
  Process sim({CELLVISOR_DRIVE_SIM, "--bus", uri, "--node", "6"});
  ASSERT_TRUE(sim.read_line(5s));
  RealCell cell;
  auto bus = can::open_bus(uri, cell.io.get_executor(), cell.clock);
  Master master(*bus, cell.clock, cell.io.get_executor());
  Cia402Drive drive(master, 6, {.name = "sim6", .heartbeat_ms = 50, .heartbeat_timeout_ms = 400,
                                .master_heartbeat_timeout_ms = 0});
  auto bring_up = [&](DoneHandler d) {
    master.when_bus_open([&, d](const Status& open) {
      if (!open) return d(open);
      master.reset_node(6, [&, d](const Status& booted) {
        if (!booted) return d(booted);
        drive.configure(d);
      }, 3000ms);
    }, 10000ms);
  };
  auto s = cell.await(bring_up);
  ASSERT_TRUE(s) << s.message;

  // The hub goes away: the link is down and what is sent now is dropped.
  hub.reset();
  ASSERT_TRUE(cell.run_until([&] { return bus->state() == can::BusState::disconnected; }, 3000ms));
  // While it is down, a bring-up waits (its frames would be lost) ...
  std::optional<Status> second;
  bring_up([&](const Status& st) { second = st; });
  cell.run_until([] { return false; }, 300ms);
  EXPECT_FALSE(second.has_value());
  // ... and goes through once the hub is back on its port and the session is open again.
  hub.emplace("127.0.0.1:" + port);
  ASSERT_TRUE(cell.run_until([&] { return second.has_value(); }, 12000ms));
  EXPECT_TRUE(*second) << second->message;
}

TEST(CanopenThroughHub, BusNotOpenInTimeNamesTheBusAndWhy) {
  // A port nothing listens on: bind one, then close it.
  std::string port;
  {
    HubProcess hub;
    port = hub.port;
  }
  RealCell cell;
  const std::string uri = "socketcand:127.0.0.1:" + port + "/co";
  auto bus = can::open_bus(uri, cell.io.get_executor(), cell.clock);
  Master master(*bus, cell.clock, cell.io.get_executor());
  auto s = cell.await([&](DoneHandler d) { master.when_bus_open(d, 400ms); });
  EXPECT_EQ(s.code, "bus");
  EXPECT_NE(s.message.find("bus " + uri + " not open within 400 ms ("), std::string::npos) << s.message;
  EXPECT_NE(s.message.find("cannot connect"), std::string::npos) << s.message;
}

TEST(CanopenThroughHub, CellvisorCoReportsThePositionTheDriveStandsAt) {
  HubProcess hub;
  Process sim({CELLVISOR_DRIVE_SIM, "--bus", hub.uri(), "--node", "3"});
  Process reduced({CELLVISOR_DRIVE_SIM, "--bus", hub.uri(), "--node", "4", "--tpdos", "2"});
  ASSERT_TRUE(sim.read_line(5s));
  ASSERT_TRUE(reduced.read_line(5s));
  RealCell cell;
  for (const char* node : {"3", "4"}) {
    auto [enabled, erc] = cell.run_tool(std::string(CELLVISOR_CO) + " --bus " + hub.uri() + " drive " + node + " enable 2>&1");
    ASSERT_EQ(erc, 0) << enabled;
    for (const char* target : {"20000", "-7777"}) {
      auto [out, rc] = cell.run_tool(std::string(CELLVISOR_CO) + " --bus " + hub.uri() + " drive " + node +
                                     " move-pp " + target + " --velocity 150000 2>&1");
      EXPECT_EQ(rc, 0) << out;
      EXPECT_NE(out.find(std::string("node ") + node + ": target reached, operation enabled, position " + target + "\n"),
                std::string::npos)
          << out;
    }
  }
  // The reduced drive: what was chosen, in words.
  auto [out, rc] = cell.run_tool(std::string(CELLVISOR_CO) + " --bus " + hub.uri() + " drive 4 enable 2>&1");
  EXPECT_EQ(rc, 0) << out;
  EXPECT_NE(out.find("node 4: feedback TPDO1 statusword 0x6041, mode display 0x6061 on change; TPDO2 position actual "
                     "0x6064, velocity actual 0x606C every 10 ms; by SDO every 50 ms: following error actual 0x60F4 "
                     "(the drive has 2 TPDOs); RPDO1 target position 0x607A at each SYNC\n"),
            std::string::npos)
      << out;
}

TEST(CanopenThroughHub, ARefusedWriteIsAnAbortInWords) {
  HubProcess hub;
  Process sim({CELLVISOR_DRIVE_SIM, "--bus", hub.uri(), "--node", "7", "--refuse-write", "6065:00"});
  ASSERT_TRUE(sim.read_line(5s));
  RealCell cell;
  auto [out, rc] = cell.run_tool(std::string(CELLVISOR_CO) + " --bus " + hub.uri() + " sdo write 7 6065 0 u32 5000 2>&1");
  EXPECT_EQ(rc, 1);
  EXPECT_EQ(out, "cellvisor-co: node 7: SDO download 0x6065:00 aborted by the node: invalid value for parameter "
                 "(0x06090030) [sdo_abort]\n");
  std::tie(out, rc) = cell.run_tool(std::string(CELLVISOR_CO) + " --bus " + hub.uri() + " sdo write 7 6067 0 u32 20 2>&1");
  EXPECT_EQ(rc, 0) << out;
}
