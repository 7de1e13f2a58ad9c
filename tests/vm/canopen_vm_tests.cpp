// The CANopen master against the drive simulator, a separate process, on the kernel's own
// SocketCAN (vcan0), run inside the VM by run-in-vm.sh with cellvisor-drive-sim and cellvisor-co
// copied next to it. Real time in an emulated guest is slow and uneven: the timeouts are
// generous, SYNC runs at 100 Hz, and the assertions are on behaviour, never on speed. Outside a
// kernel with CAN the tests skip rather than fail.
#include <linux/can.h>
#include <net/if.h>
#include <sys/socket.h>
#include <unistd.h>

#pragma GCC diagnostic ignored "-Wmissing-field-initializers"

#include <gtest/gtest.h>

#include <algorithm>
#include <boost/asio/io_context.hpp>
#include <cellvisor/can/bus.hpp>
#include <cellvisor/canopen/cia402_drive.hpp>
#include <cellvisor/canopen/master.hpp>
#include <cellvisor/clocks.hpp>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <future>
#include <map>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "../sdk/canopen/process.hpp"

using namespace cellvisor;
using namespace cellvisor::canopen;
using namespace std::chrono_literals;
using cia402::Mode;
using cia402::State;
using Steady = std::chrono::steady_clock;

namespace {

const std::string bus_uri = "socketcan:vcan0";

bool have_socketcan() {
  const int s = ::socket(PF_CAN, SOCK_RAW, CAN_RAW);
  if (s < 0) return false;
  ::close(s);
  return ::if_nametoindex("vcan0") != 0;
}

// The programs run-in-vm.sh copied next to this one.
std::string beside_me(const std::string& name) {
  return (std::filesystem::read_symlink("/proc/self/exe").parent_path() / name).string();
}

bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

// A DCF made from the simulator's EDS with ParameterValues added to the named sections.
std::string write_dcf(const std::string& eds, const std::string& path,
                      const std::vector<std::pair<std::string, std::string>>& values) {
  std::ifstream in(eds);
  std::stringstream text;
  text << in.rdbuf();
  std::string dcf = text.str();
  for (const auto& [section, value] : values) {
    const auto at = dcf.find("[" + section + "]\n");
    if (at == std::string::npos) throw std::logic_error(eds + " has no section " + section);
    dcf.insert(dcf.find("\n\n", at) + 1, "ParameterValue=" + value + "\n");
  }
  std::ofstream(path) << dcf;
  return path;
}

class CanopenVm : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!have_socketcan()) {
      if (std::getenv("CELLVISOR_IN_VM") != nullptr) FAIL() << "no SocketCAN inside the VM";
      GTEST_SKIP() << "this kernel has no SocketCAN; the test runs through tests/vm/run-in-vm.sh";
    }
    sim_path = beside_me("cellvisor-drive-sim");
    co_path = beside_me("cellvisor-co");
    if (!std::filesystem::exists(sim_path)) GTEST_SKIP() << "cellvisor-drive-sim was not copied next to the test";
    // A second socket on the interface records every frame, as candump would.
    spy = can::open_bus(bus_uri, io.get_executor(), clock);
    spy->on_receive([this](const can::Frame& f) {
      wire.push_back(can::to_string(f));
      last_seen[f.id] = Steady::now();
    });
    bus = can::open_bus(bus_uri, io.get_executor(), clock);
    MasterOptions mo;
    mo.sdo_timeout = 2s;
    mo.boot_timeout = 15s;
    master = std::make_unique<Master>(*bus, clock, io.get_executor(), mo);
    master->on_event([this](const NodeEvent& e) { events.push_back({e, Steady::now()}); });
  }

  bool run_until(const std::function<bool()>& pred, std::chrono::milliseconds limit) {
    const auto deadline = Steady::now() + limit;
    while (!pred()) {
      if (Steady::now() >= deadline) return false;
      io.restart();
      io.run_one_for(10ms);
    }
    return true;
  }
  void run_for(std::chrono::milliseconds d) {
    run_until([] { return false; }, d);
  }
  Status await(const std::function<void(DoneHandler)>& op, std::chrono::milliseconds limit = 30s) {
    std::optional<Status> result;
    op([&](const Status& s) { result = s; });
    if (!run_until([&] { return result.has_value(); }, limit))
      return Status::failure("test_timeout", "no completion within the test's limit");
    return *result;
  }
  std::optional<std::uint64_t> read(NodeId node, std::uint16_t index, std::uint8_t sub) {
    std::optional<std::uint64_t> value;
    const auto s = await([&](DoneHandler d) {
      master->sdo_read(node, index, sub, [&, d](const Status& st, std::uint64_t v) {
        if (st) value = v;
        d(st);
      });
    });
    EXPECT_TRUE(s) << s.message;
    return value;
  }
  // Runs a command to its end while this process's event loop, and so its heartbeat, goes on.
  std::pair<std::string, int> run_tool(const std::string& cmd) {
    auto result = std::async(std::launch::async, [cmd] { return cotest::run_command(cmd); });
    run_until([&] { return result.wait_for(0s) == std::future_status::ready; }, 60s);
    return result.get();
  }
  // Starts a simulator process and waits for its boot-up on the bus.
  std::unique_ptr<cotest::Process> start_sim(NodeId node, std::vector<std::string> extra = {}) {
    std::optional<Status> booted;
    master->wait_boot(node, [&](const Status& s) { booted = s; });
    std::vector<std::string> argv{sim_path, "--bus", bus_uri, "--node", std::to_string(node)};
    argv.insert(argv.end(), extra.begin(), extra.end());
    auto sim = std::make_unique<cotest::Process>(argv);
    EXPECT_TRUE(run_until([&] { return booted.has_value(); }, 20s));
    EXPECT_TRUE(booted && *booted) << (booted ? booted->message : "no answer from wait_boot");
    return sim;
  }
  // Whether the spy saw the frame; frames still queued on its socket are read first.
  bool saw(const std::string& frame) {
    return run_until([&] { return std::find(wire.begin(), wire.end(), frame) != wire.end(); }, 1s);
  }
  std::optional<Steady::time_point> event_time(NodeEvent::Kind kind, NodeId node, std::uint16_t emcy = 0) const {
    for (const auto& [e, t] : events)
      if (e.kind == kind && e.node == node && (kind != NodeEvent::Kind::emergency || e.emergency.code == emcy))
        return t;
    return std::nullopt;
  }

  // The generous side of every bound: an emulated CPU shared by three processes.
  static Cia402Options drive_options(const char* name) {
    return {.name = name,
            .state_timeout = 5s,
            .move_timeout = 30s,
            .heartbeat_ms = 100,
            .heartbeat_timeout_ms = 500,
            .master_heartbeat_timeout_ms = 600,
            .feedback_ms = 20,
            .sdo_timeout = 2s};
  }

  boost::asio::io_context io;
  RealClock clock;
  std::string sim_path, co_path;
  std::unique_ptr<can::Bus> spy, bus;
  std::unique_ptr<Master> master;
  std::vector<std::string> wire;
  std::map<std::uint32_t, Steady::time_point> last_seen;  // by CAN id
  std::vector<std::pair<NodeEvent, Steady::time_point>> events;
};

TEST_F(CanopenVm, MasterDrivesTheSimulatorProcess) {
  master->produce_heartbeat(100ms);
  auto sim = start_sim(3);
  ASSERT_FALSE(HasFailure());
  EXPECT_EQ(sim->read_line(5s), "cellvisor-drive-sim: node 3 booted on socketcan:vcan0");
  EXPECT_TRUE(saw("703#00")) << "boot-up frame";
  EXPECT_EQ(master->node_state(3), NmtState::boot_up);

  // Configuration by SDO: heartbeats both ways, the PDOs, then NMT start.
  std::vector<Status> faults;
  Cia402Drive drive(*master, 3, drive_options("sim3"));
  drive.on_fault([&](const Status& s) { faults.push_back(s); });
  auto s = await([&](DoneHandler d) { drive.configure(d); });
  ASSERT_TRUE(s) << s.message;
  EXPECT_TRUE(run_until([&] { return master->node_state(3) == NmtState::operational; }, 2s))
      << "the heartbeat says operational";
  for (const char* frame : {"000#8003",              // pre-operational
                            "603#2B17100064000000",  // 0x1017 = 100 ms
                            "583#6017100000000000",
                            "603#2316100158027F00",  // 0x1016:1 = node 0x7F, 600 ms
                            "583#6016100100000000",
                            "603#2301180183020080",  // TPDO2 disabled while it is remapped
                            "000#0103"})             // start
    EXPECT_TRUE(saw(frame)) << frame;
  PdoConfig tpdo2, rpdo1;
  s = await([&](DoneHandler d) {
    master->read_pdo(3, true, 2, [&, d](const Status& st, PdoConfig c) {
      tpdo2 = c;
      if (!st) return d(st);
      master->read_pdo(3, false, 1, [&, d](const Status& st2, PdoConfig c2) {
        rpdo1 = c2;
        d(st2);
      });
    });
  });
  ASSERT_TRUE(s) << s.message;
  EXPECT_EQ(tpdo2.cob_id, 0x283u);
  EXPECT_TRUE(tpdo2.enabled);
  EXPECT_EQ(tpdo2.event_timer_ms, 20);
  EXPECT_EQ(tpdo2.mapping.entries, (std::vector<PdoEntry>{{0x6064, 0, 32}, {0x606C, 0, 32}}));
  EXPECT_EQ(rpdo1.cob_id, 0x203u);
  EXPECT_EQ(rpdo1.transmission_type, 1);
  EXPECT_EQ(rpdo1.mapping.entries, (std::vector<PdoEntry>{{0x607A, 0, 32}}));

  s = await([&](DoneHandler d) { drive.enable(d); });
  ASSERT_TRUE(s) << s.message;
  EXPECT_EQ(drive.state(), State::operation_enabled);

  // Profile Position.
  s = await([&](DoneHandler d) { drive.move_pp(40'000, 100'000, d); });
  ASSERT_TRUE(s) << s.message;
  EXPECT_EQ(drive.mode(), Mode::profile_position);
  auto pos = read(3, 0x6064, 0);
  ASSERT_TRUE(pos);
  EXPECT_NEAR(double(std::int32_t(std::uint32_t(*pos))), 40'000.0, 10.0);

  // Cyclic Synchronous Position at 100 Hz: a ramp back to 20000 over 200 set-points.
  master->start_sync(10ms);
  s = await([&](DoneHandler d) { drive.start_csp(d); });
  ASSERT_TRUE(s) << s.message;
  const std::int32_t from = drive.position();
  const std::int32_t to = 20'000;
  int step = 0;
  const auto ramp = master->on_sync([&](std::uint64_t) {
    if (step <= 200) drive.set_target(from + (to - from) * step / 200);
    ++step;
  });
  ASSERT_TRUE(run_until([&] { return step > 260; }, 30s)) << "SYNC stalled at step " << step;
  master->remove_sync_handler(ramp);
  EXPECT_EQ(drive.state(), State::operation_enabled) << "the ramp stayed within the following error window";
  EXPECT_EQ(drive.mode(), Mode::cyclic_sync_position);
  EXPECT_EQ(drive.target(), to);
  EXPECT_TRUE(run_until([&] { return std::abs(drive.position() - to) <= 5; }, 5s)) << drive.position();
  pos = read(3, 0x6064, 0);
  ASSERT_TRUE(pos);
  EXPECT_NEAR(double(std::int32_t(std::uint32_t(*pos))), to, 5.0);
  EXPECT_GT(master->sync_count(), 260u);
  EXPECT_TRUE(saw("080#"));
  drive.stop_csp();
  master->stop_sync();

  // cellvisor-co, a third process on the same interface.
  // Generous SDO and scan times: the guest is emulated, and the host may be busy.
  const std::string co = co_path + " --bus " + bus_uri + " --timeout 5000";
  auto [out, rc] = run_tool(co + " scan --wait 2000");
  EXPECT_EQ(rc, 0);
  EXPECT_EQ(out, "node 3: device type 0x00020192, vendor 0x00000CE1, product 0x00000402, revision 0x00010000, "
                 "serial 0x00000003, name \"cellvisor drive-sim\"\n");
  std::tie(out, rc) = run_tool(co + " sdo read 3 1018 1 u32");
  EXPECT_EQ(rc, 0);
  EXPECT_EQ(out, "0x1018:01 = 3297 (0x00000CE1)\n");
  std::tie(out, rc) = run_tool(co + " drive 3 state");
  EXPECT_EQ(rc, 0);
  EXPECT_TRUE(contains(out, "node 3: operation enabled")) << out;

  // With the simulator's EDS, sdo read takes each object's type and name from it.
  const std::string eds = beside_me("cellvisor-drive-sim.eds");
  const std::string co_eds = co + " --eds " + eds;
  std::tie(out, rc) = run_tool(co_eds + " sdo read 3 1018 1");
  EXPECT_EQ(out, "0x1018:01 vendor-ID = 3297 (0x00000CE1)\n");
  std::tie(out, rc) = run_tool(co_eds + " sdo read 3 607D 1");
  EXPECT_EQ(out, "0x607D:01 min position limit = -10000000\n");
  std::tie(out, rc) = run_tool(co_eds + " sdo read 3 1008 0");
  EXPECT_EQ(out, "0x1008:00 manufacturer device name = \"cellvisor drive-sim\"\n");
  EXPECT_EQ(rc, 0);

  // A DCF's values written by SDO, each one reported; read-only ones are left alone.
  const auto dcf = write_dcf(eds, "/tmp/axis.dcf", {{"6065", "30000"}, {"6083", "300000"}, {"1018sub1", "0x00000CE1"}});
  std::tie(out, rc) = run_tool(co + " dcf 3 " + dcf + " 2>&1");
  EXPECT_EQ(rc, 0) << out;
  EXPECT_TRUE(contains(out, ": 0x6065:00 following error window = 30000 (0x00007530)\n")) << out;
  EXPECT_TRUE(contains(out, ": 0x6083:00 profile acceleration = 300000 (0x000493E0)\n")) << out;
  EXPECT_TRUE(contains(out, "node 3: 2 values written from /tmp/axis.dcf\n")) << out;
  EXPECT_EQ(read(3, 0x6065, 0), 30000u);
  EXPECT_EQ(read(3, 0x6083, 0), 300000u);
  // The drive refuses 0x6081 above 0x607F: the download stops there, with the abort in words.
  const auto bad = write_dcf(eds, "/tmp/bad.dcf", {{"6065", "25000"}, {"6081", "300000"}, {"6083", "350000"}});
  std::tie(out, rc) = run_tool(co + " dcf 3 " + bad + " 2>&1");
  EXPECT_EQ(rc, 1);
  EXPECT_TRUE(contains(out, ": 0x6065:00 following error window = 25000 (0x000061A8)\n")) << out;
  EXPECT_TRUE(contains(out, ": profile velocity: node 3: SDO download 0x6081:00 aborted by the node: value of parameter "
                            "written too high (0x06090031) [sdo_abort]\n"))
      << out;
  EXPECT_FALSE(contains(out, "0x6083")) << out;
  EXPECT_EQ(read(3, 0x6083, 0), 300000u);

  // The master's heartbeat stops during a long move: the drive faults on its consumer timeout
  // and brakes to a standstill.
  std::optional<Status> move;
  drive.move_pp(5'000'000, 100'000, [&](const Status& st) { move = st; });
  ASSERT_TRUE(run_until([&] { return drive.velocity() > 90'000; }, 10s)) << "velocity " << drive.velocity();
  master->produce_heartbeat(Duration::zero());
  ASSERT_TRUE(run_until([&] { return event_time(NodeEvent::Kind::emergency, 3, 0x8130).has_value(); }, 10s));
  // Counted from the master's last heartbeat on the wire: not before the drive's consumer time
  // (less a little for the two sockets reading the frame at different moments), and within it
  // plus a second of margin for the emulated guest.
  const auto detected = *event_time(NodeEvent::Kind::emergency, 3, 0x8130) - last_seen.at(0x77F);
  EXPECT_GE(detected, 550ms);
  EXPECT_LE(detected, 600ms + 1000ms);
  EXPECT_TRUE(saw("083#3081110000000000")) << "EMCY 0x8130, error register communication + generic";
  ASSERT_TRUE(run_until([&] { return drive.state() == State::fault && drive.velocity() == 0; }, 10s))
      << cia402::to_string(drive.state()) << ", velocity " << drive.velocity();
  ASSERT_TRUE(move.has_value());
  EXPECT_FALSE(move->ok());
  EXPECT_TRUE(contains(move->message, "0x8130")) << move->message;
  const auto stopped_at = read(3, 0x6064, 0);
  run_for(500ms);
  EXPECT_EQ(read(3, 0x6064, 0), stopped_at) << "the drive holds still";
  EXPECT_EQ(read(3, 0x606C, 0), 0u);
  EXPECT_EQ(read(3, 0x603F, 0), 0x8130u);

  // With the heartbeat back, the fault resets and the drive enables again.
  master->produce_heartbeat(100ms);
  run_for(300ms);
  s = await([&](DoneHandler d) { drive.fault_reset(d); });
  ASSERT_TRUE(s) << s.message;
  s = await([&](DoneHandler d) { drive.enable(d); });
  ASSERT_TRUE(s) << s.message;

  // The simulator process dies: its heartbeat loss is reported on the consumer timeout.
  EXPECT_FALSE(drive.heartbeat_lost());
  run_for(300ms);
  sim->kill(SIGKILL);
  ASSERT_TRUE(run_until([&] { return event_time(NodeEvent::Kind::heartbeat_lost, 3).has_value(); }, 10s));
  // The consumer timeout after the simulator's last heartbeat, with the same margins as above.
  const auto lost = *event_time(NodeEvent::Kind::heartbeat_lost, 3) - last_seen.at(0x703);
  EXPECT_GE(lost, 450ms);
  EXPECT_LE(lost, 500ms + 1000ms);
  EXPECT_TRUE(drive.heartbeat_lost());
  ASSERT_FALSE(faults.empty());
  EXPECT_EQ(faults.back().message, "drive sim3 (node 3): heartbeat lost (none within 500 ms)");
}

TEST_F(CanopenVm, OvercurrentFaultAndReset) {
  master->produce_heartbeat(100ms);
  // The simulator injects the fault on its own clock, 5 s after it starts; by then the drive
  // is enabled (it takes about a second here).
  auto sim = start_sim(5, {"--overcurrent-after", "5"});
  ASSERT_FALSE(HasFailure());
  std::vector<Status> faults;
  Cia402Drive drive(*master, 5, drive_options("sim5"));
  drive.on_fault([&](const Status& s) { faults.push_back(s); });
  auto s = await([&](DoneHandler d) { drive.configure(d); });
  ASSERT_TRUE(s) << s.message;
  s = await([&](DoneHandler d) { drive.enable(d); });
  ASSERT_TRUE(s) << s.message << " (was the fault injected before the drive was enabled?)";
  ASSERT_TRUE(run_until([&] { return drive.state() == State::fault; }, 15s)) << cia402::to_string(drive.state());
  EXPECT_EQ(sim->read_line(5s), "cellvisor-drive-sim: node 5 booted on socketcan:vcan0");
  EXPECT_EQ(sim->read_line(5s), "cellvisor-drive-sim: over-current injected");
  EXPECT_TRUE(saw("085#1023030000000000")) << "EMCY 0x2310, error register current + generic";
  ASSERT_FALSE(faults.empty());
  EXPECT_EQ(faults.front().code, "emergency");
  EXPECT_EQ(faults.front().message, "drive sim5 (node 5): EMCY 0x2310 over-current");

  s = await([&](DoneHandler d) { drive.enable(d); });
  EXPECT_EQ(s.code, "fault");
  EXPECT_TRUE(contains(s.message, "reset the fault first")) << s.message;

  s = await([&](DoneHandler d) { drive.fault_reset(d); });
  ASSERT_TRUE(s) << s.message;
  EXPECT_EQ(drive.state(), State::switch_on_disabled);
  EXPECT_EQ(read(5, 0x603F, 0), 0u);
  EXPECT_TRUE(saw("085#0000000000000000")) << "EMCY error reset";
  s = await([&](DoneHandler d) { drive.enable(d); });
  ASSERT_TRUE(s) << s.message;
  s = await([&](DoneHandler d) { drive.move_pp(-15'000, 100'000, d); });
  ASSERT_TRUE(s) << s.message;
  const auto pos = read(5, 0x6064, 0);
  ASSERT_TRUE(pos);
  EXPECT_NEAR(double(std::int32_t(std::uint32_t(*pos))), -15'000.0, 10.0);
}

}  // namespace
