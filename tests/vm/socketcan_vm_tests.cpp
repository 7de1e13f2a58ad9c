// The socketcan: backend on the kernel's own SocketCAN (vcan0, vcan1), run inside the VM by
// run-in-vm.sh. Outside a kernel with CAN the tests skip rather than fail.
#include <linux/can.h>
#include <linux/can/error.h>
#include <net/if.h>
#include <sys/socket.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <boost/asio/io_context.hpp>
#include <cellvisor/can/bus.hpp>
#include <cellvisor/can/hub.hpp>
#include <cellvisor/can/log.hpp>
#include <cellvisor/clocks.hpp>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>

#include "../sdk/can/child_process.hpp"

using namespace cellvisor;
using namespace cellvisor::can;
using namespace std::chrono_literals;

namespace {

bool have_socketcan() {
  const int s = ::socket(PF_CAN, SOCK_RAW, CAN_RAW);
  if (s < 0) return false;
  ::close(s);
  return ::if_nametoindex("vcan0") != 0;
}

// A plain kernel socket, to put frames on the interface the way another program would.
class RawSocket {
 public:
  explicit RawSocket(const char* ifname) : fd_(::socket(PF_CAN, SOCK_RAW, CAN_RAW)) {
    sockaddr_can addr{};
    addr.can_family = AF_CAN;
    addr.can_ifindex = static_cast<int>(::if_nametoindex(ifname));
    if (fd_ < 0 || ::bind(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0)
      throw std::runtime_error(std::string("raw socket on ") + ifname + ": " + std::strerror(errno));
  }
  ~RawSocket() { ::close(fd_); }
  void write(canid_t id, std::initializer_list<std::uint8_t> data) {
    can_frame f{};
    f.can_id = id;
    f.len = static_cast<std::uint8_t>(data.size());
    std::copy(data.begin(), data.end(), f.data);
    if (::write(fd_, &f, sizeof f) != static_cast<ssize_t>(sizeof f))
      throw std::runtime_error(std::string("raw write: ") + std::strerror(errno));
  }

 private:
  int fd_;
};

class SocketcanVm : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!have_socketcan()) {
      if (std::getenv("CELLVISOR_IN_VM") != nullptr) FAIL() << "no SocketCAN inside the VM";
      GTEST_SKIP() << "this kernel has no SocketCAN; the test runs through tests/vm/run-in-vm.sh";
    }
  }
  std::unique_ptr<Bus> open(const std::string& uri, std::vector<Frame>* sink, BusOptions o = {}) {
    auto b = open_bus(uri, io.get_executor(), clock, o);
    if (sink != nullptr) b->on_receive([sink](const Frame& f) { sink->push_back(f); });
    return b;
  }
  bool run_until(const std::function<bool()>& pred, Duration limit = 3s) {
    const auto deadline = std::chrono::steady_clock::now() + limit;
    while (!pred()) {
      if (std::chrono::steady_clock::now() >= deadline) return false;
      io.restart();
      io.run_for(2ms);
    }
    return true;
  }
  void run_for(Duration d) {
    run_until([] { return false; }, d);
  }

  boost::asio::io_context io;
  RealClock clock;
};

TEST_F(SocketcanVm, SendAndReceiveByteExact) {
  std::vector<Frame> ra, rb, rown;
  auto a = open("socketcan:vcan0", &ra);
  auto b = open("socketcan:vcan0", &rb);
  BusOptions own;
  own.receive_own = true;
  own.receive_buffer = 256 * 1024;
  auto c = open("socketcan:vcan0", &rown, own);
  EXPECT_EQ(a->state(), BusState::active);
  const std::vector<Frame> sent{parse_frame("601#4041600000000000"), parse_frame("1ABCDEF0#CAFE"),
                                parse_frame("080#"), parse_frame("123#R4"), parse_frame("7FF#FFFFFFFFFFFFFFFF")};
  for (const auto& f : sent) a->send(f);
  ASSERT_TRUE(run_until([&] { return rb.size() == sent.size() && rown.size() == sent.size(); }));
  EXPECT_EQ(rb, sent);
  c->send(parse_frame("181#01"));
  ASSERT_TRUE(run_until([&] { return rown.size() == sent.size() + 1 && rb.size() == sent.size() + 1; }));
  EXPECT_EQ(rown.back(), parse_frame("181#01")) << "receive_own echoes the sender's frame";
  run_for(20ms);
  EXPECT_EQ(ra.size(), 1U) << "without receive_own a bus does not see its own frames";
  EXPECT_EQ(a->statistics().tx_frames, sent.size());
  EXPECT_EQ(b->statistics().rx_frames, sent.size() + 1);
}

TEST_F(SocketcanVm, KernelFiltersApply) {
  std::vector<Frame> sdo, not_sync, ext;
  BusOptions o1;
  o1.filters = {Filter{.id = 0x580, .mask = 0x780}};
  BusOptions o2;
  o2.filters = {Filter{.id = 0x080, .mask = 0x7FF, .invert = true}};
  BusOptions o3;
  o3.filters = {Filter{.id = 0x18FF0000, .mask = 0x1FFF0000, .extended = true}};
  auto tx = open("socketcan:vcan0", nullptr);
  auto f1 = open("socketcan:vcan0", &sdo, o1);
  auto f2 = open("socketcan:vcan0", &not_sync, o2);
  auto f3 = open("socketcan:vcan0", &ext, o3);
  for (const char* t : {"581#4B41600037020000", "181#01", "00000581#01", "080#", "18FF0001#AA", "18FE0001#BB"})
    tx->send(parse_frame(t));
  ASSERT_TRUE(run_until([&] { return not_sync.size() == 5; }));
  run_for(20ms);
  ASSERT_EQ(sdo.size(), 1U);
  EXPECT_EQ(sdo[0], parse_frame("581#4B41600037020000"));
  for (const auto& f : not_sync) EXPECT_NE(f, parse_frame("080#"));
  ASSERT_EQ(ext.size(), 1U);
  EXPECT_EQ(ext[0], parse_frame("18FF0001#AA"));
}

TEST_F(SocketcanVm, ErrorFramesDriveTheBusState) {
  std::vector<Frame> rx;
  std::vector<std::pair<BusState, std::string>> states;
  auto bus = open("socketcan:vcan0", &rx);
  bus->on_state([&](BusState s, const std::string& d) { states.emplace_back(s, d); });
  RawSocket controller("vcan0");
  // What a controller driver reports: error-passive, bus-off, then frames again.
  controller.write(CAN_ERR_FLAG | CAN_ERR_CRTL | CAN_ERR_CNT, {0, CAN_ERR_CRTL_TX_PASSIVE, 0, 0, 0, 0, 130, 12});
  ASSERT_TRUE(run_until([&] { return bus->state() == BusState::error_passive; }));
  EXPECT_NE(states.back().second.find("socketcan:vcan0: controller is error-passive (tx errors 130, rx errors 12)"),
            std::string::npos)
      << states.back().second;
  controller.write(CAN_ERR_FLAG | CAN_ERR_BUSOFF, {0, 0, 0, 0, 0, 0, 0, 0});
  ASSERT_TRUE(run_until([&] { return bus->state() == BusState::bus_off; }));
  EXPECT_NE(states.back().second.find("bus-off"), std::string::npos);
  controller.write(0x701, {0x05});
  ASSERT_TRUE(run_until([&] { return bus->state() == BusState::active; }));
  EXPECT_NE(states.back().second.find("frames flow again"), std::string::npos);
  controller.write(CAN_ERR_FLAG | CAN_ERR_BUSOFF, {0, 0, 0, 0, 0, 0, 0, 0});
  ASSERT_TRUE(run_until([&] { return bus->state() == BusState::bus_off; }));
  controller.write(CAN_ERR_FLAG | CAN_ERR_RESTARTED, {0, 0, 0, 0, 0, 0, 0, 0});
  ASSERT_TRUE(run_until([&] { return bus->state() == BusState::active; }));
  EXPECT_NE(states.back().second.find("restarted"), std::string::npos);
  ASSERT_TRUE(run_until([&] { return rx.size() == 5; }));
  EXPECT_TRUE(rx[0].error);
  EXPECT_EQ(to_string(rx[0]), "20000204#002000000000820C");
  EXPECT_EQ(bus->statistics().errors, 4U);
  EXPECT_EQ(states.size(), 5U);
}

TEST_F(SocketcanVm, KeepsTheSocketThroughAnInterfaceRestart) {
  std::vector<Frame> rx;
  auto bus = open("socketcan:vcan1", &rx);
  auto peer = open("socketcan:vcan1", nullptr);
  ASSERT_EQ(std::system("ip link set vcan1 down"), 0);
  peer->send(parse_frame("080#"));  // fails: the interface is down
  ASSERT_TRUE(run_until([&] { return bus->state() == BusState::disconnected && peer->state() == BusState::disconnected; }));
  EXPECT_NE(peer->statistics().tx_dropped, 0U);
  ASSERT_EQ(std::system("ip link set vcan1 up"), 0);
  peer->send(parse_frame("181#02"));
  ASSERT_TRUE(run_until([&] { return bus->state() == BusState::active && !rx.empty(); }));
  EXPECT_EQ(rx.back(), parse_frame("181#02"));
  EXPECT_EQ(peer->state(), BusState::active);
}

TEST_F(SocketcanVm, OpenErrorsNameTheInterface) {
  try {
    open("socketcan:nosuch0", nullptr);
    FAIL() << "no error";
  } catch (const BusError& e) {
    EXPECT_NE(std::string(e.what()).find("socketcan:nosuch0: no CAN interface \"nosuch0\""), std::string::npos) << e.what();
  }
}

TEST_F(SocketcanVm, HubBridgeJoinsSocketcandClientsAndTheInterface) {
  HubOptions ho;
  ho.port = 0;
  Hub hub(io.get_executor(), clock, ho);
  hub.bridge("vcan0", "socketcan:vcan0");
  std::vector<Frame> from_hub, from_kernel;
  auto client = open("socketcand:127.0.0.1:" + std::to_string(hub.local_endpoint().port()) + "/vcan0", &from_hub);
  BusOptions logged;
  logged.log_file = "/tmp/vcan0.log";
  auto native = open("socketcan:vcan0", &from_kernel, logged);
  ASSERT_TRUE(run_until([&] { return client->state() == BusState::active; }));
  run_for(30ms);
  client->send(parse_frame("601#4041600000000000"));
  ASSERT_TRUE(run_until([&] { return from_kernel.size() == 1; }));
  EXPECT_EQ(from_kernel[0], parse_frame("601#4041600000000000"));
  native->send(parse_frame("581#4B41600037020000"));
  ASSERT_TRUE(run_until([&] { return from_hub.size() == 1; }));
  EXPECT_EQ(from_hub[0], parse_frame("581#4B41600037020000"));
  const auto records = read_log("/tmp/vcan0.log");
  ASSERT_EQ(records.size(), 2U);
  EXPECT_EQ(records[0].interface, "vcan0");
  EXPECT_EQ(records[0].frame, parse_frame("601#4041600000000000"));
  EXPECT_EQ(records[1].frame, parse_frame("581#4B41600037020000"));
}

TEST_F(SocketcanVm, CanhubProgramBridgesToTheInterface) {
  const std::string tool = "/test/cellvisor-canhub";
  if (!std::filesystem::exists(tool)) GTEST_SKIP() << "cellvisor-canhub was not copied into the VM";
  cellvisor::test::ChildProcess hub({tool, "--listen", "127.0.0.1:0", "--bridge", "vcan1=vcan1", "--quiet"});
  const auto line = hub.read_line(10s);
  ASSERT_TRUE(line.has_value()) << "the hub did not start";
  const std::string port = line->substr(line->rfind(':') + 1);
  std::vector<Frame> from_hub, from_kernel;
  auto client = open("socketcand:127.0.0.1:" + port + "/vcan1", &from_hub);
  auto native = open("socketcan:vcan1", &from_kernel);
  ASSERT_TRUE(run_until([&] { return client->state() == BusState::active; }));
  run_for(30ms);
  client->send(parse_frame("1ABCDEF0#0102030405060708"));
  ASSERT_TRUE(run_until([&] { return from_kernel.size() == 1; }));
  EXPECT_EQ(from_kernel[0], parse_frame("1ABCDEF0#0102030405060708"));
  native->send(parse_frame("080#"));
  ASSERT_TRUE(run_until([&] { return from_hub.size() == 1; }));
  EXPECT_EQ(from_hub[0], parse_frame("080#"));
}

}  // namespace
