// The socketcand backend and python-can against a real cellvisor-canhub process on loopback.
#include <gtest/gtest.h>

#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/read.hpp>
#include <boost/asio/write.hpp>
#include <cellvisor/can/bus.hpp>
#include <cellvisor/clocks.hpp>
#include <filesystem>
#include <fstream>

#include "child_process.hpp"

using namespace cellvisor;
using namespace cellvisor::can;
using namespace std::chrono_literals;
using cellvisor::test::ChildProcess;

namespace {

// "(SECONDS.MICROS)" or "SECONDS.MICROS": digits, a dot and exactly six digits.
bool is_timestamp(std::string_view t) {
  const auto dot = t.find('.');
  if (dot == std::string_view::npos || dot == 0 || t.size() - dot - 1 != 6) return false;
  for (std::size_t i = 0; i < t.size(); ++i)
    if (i != dot && (t[i] < '0' || t[i] > '9')) return false;
  return true;
}

// Whether text holds "< frame ID TIME DATA >" exactly, with any time stamp.
bool has_frame_element(const std::string& text, const std::string& id, const std::string& data) {
  const std::string head = "< frame " + id + " ";
  const std::string tail = " " + data + " >";
  for (auto pos = text.find(head); pos != std::string::npos; pos = text.find(head, pos + 1)) {
    const auto start = pos + head.size();
    const auto end = text.find(tail, start);
    if (end != std::string::npos && is_timestamp(std::string_view(text).substr(start, end - start))) return true;
  }
  return false;
}

bool is_log_line(const std::string& line, const std::string& rest) {
  const auto close = line.find(") ");
  return !line.empty() && line[0] == '(' && close != std::string::npos &&
         is_timestamp(std::string_view(line).substr(1, close - 1)) && line.substr(close + 2) == rest;
}

class HubProcess {
 public:
  explicit HubProcess(const std::string& listen = "127.0.0.1:0", std::vector<std::string> extra = {})
      : proc_(args(listen, std::move(extra))) {
    const auto line = proc_.read_line(10s);
    if (!line) throw std::runtime_error("cellvisor-canhub did not report its address");
    const auto colon = line->rfind(':');
    if (line->find("listening on 127.0.0.1:") == std::string::npos || colon == std::string::npos)
      throw std::runtime_error("unexpected hub output: " + *line);
    port_ = std::stoi(line->substr(colon + 1));
  }
  int port() const { return port_; }
  std::string uri(const std::string& bus) const {
    return "socketcand:127.0.0.1:" + std::to_string(port_) + "/" + bus;
  }
  void stop() { proc_.terminate(); }

 private:
  static std::vector<std::string> args(const std::string& listen, std::vector<std::string> extra) {
    std::vector<std::string> a{CELLVISOR_CANHUB, "--listen", listen, "--quiet"};
    a.insert(a.end(), extra.begin(), extra.end());
    return a;
  }

  ChildProcess proc_;
  int port_ = 0;
};

class HubTest : public ::testing::Test {
 protected:
  // Runs the real-time loop until pred holds or the time is up.
  bool run_until(const std::function<bool()>& pred, Duration limit = 5s) {
    const auto deadline = std::chrono::steady_clock::now() + limit;
    while (!pred()) {
      if (std::chrono::steady_clock::now() >= deadline) return false;
      io.restart();
      io.run_for(5ms);
    }
    return true;
  }
  void run_for(Duration d) {
    const auto deadline = std::chrono::steady_clock::now() + d;
    while (std::chrono::steady_clock::now() < deadline) {
      io.restart();
      io.run_for(5ms);
    }
  }
  std::unique_ptr<Bus> client(const std::string& uri, std::vector<Frame>* sink) {
    auto b = open_bus(uri, io.get_executor(), clock);
    if (sink != nullptr) b->on_receive([sink](const Frame& f) { sink->push_back(f); });
    return b;
  }

  boost::asio::io_context io;
  RealClock clock;
};

TEST_F(HubTest, ClientsOfOneBusSeeEachOthersFramesByteExact) {
  HubProcess hub;
  std::vector<Frame> ra, rb, rc;
  auto a = client(hub.uri("vcan0"), &ra);
  auto b = client(hub.uri("vcan0"), &rb);
  auto c = client(hub.uri("other"), &rc);
  EXPECT_EQ(a->state(), BusState::disconnected);
  ASSERT_TRUE(run_until([&] {
    return a->state() == BusState::active && b->state() == BusState::active && c->state() == BusState::active;
  }));
  run_for(30ms);  // past the hub's pause after the raw-mode reply
  const std::vector<Frame> sent{parse_frame("601#4041600000000000"), parse_frame("1ABCDEF0#CAFE"),
                                parse_frame("080#"), parse_frame("7FF#FFFFFFFFFFFFFFFF")};
  for (const auto& f : sent) a->send(f);
  ASSERT_TRUE(run_until([&] { return rb.size() == sent.size(); }));
  EXPECT_EQ(rb, sent);
  b->send(parse_frame("581#4B41600037020000"));
  ASSERT_TRUE(run_until([&] { return ra.size() == 1; }));
  EXPECT_EQ(ra[0], parse_frame("581#4B41600037020000"));
  run_for(50ms);
  EXPECT_EQ(ra.size(), 1U) << "a client must not receive its own frames";
  EXPECT_TRUE(rc.empty()) << "another hub bus must not see them";
  EXPECT_EQ(a->statistics().tx_frames, sent.size());
  EXPECT_EQ(b->statistics().rx_frames, sent.size());
}

TEST_F(HubTest, ProtocolAsTheDaemonSpeaksIt) {
  HubProcess hub;
  using boost::asio::ip::tcp;
  tcp::socket s(io);
  s.connect(tcp::endpoint(boost::asio::ip::make_address("127.0.0.1"), static_cast<unsigned short>(hub.port())));
  auto recv_once = [&] {
    char buf[512];
    const std::size_t n = s.read_some(boost::asio::buffer(buf));
    return std::string(buf, n);
  };
  EXPECT_EQ(recv_once(), "< hi >");
  boost::asio::write(s, boost::asio::buffer(std::string("< open vcan0 >")));
  EXPECT_EQ(recv_once(), "< ok >");
  boost::asio::write(s, boost::asio::buffer(std::string("< rawmode >")));
  EXPECT_EQ(recv_once(), "< ok >");
  boost::asio::write(s, boost::asio::buffer(std::string("< echo >")));
  EXPECT_EQ(recv_once(), "< echo >");
  boost::asio::write(s, boost::asio::buffer(std::string("< send 12 3 1 2 >")));
  EXPECT_EQ(recv_once().rfind("< error ", 0), 0U);

  std::vector<Frame> rx;
  auto peer = client(hub.uri("vcan0"), &rx);
  ASSERT_TRUE(run_until([&] { return peer->state() == BusState::active; }));
  peer->send(parse_frame("123#1122"));
  peer->send(parse_frame("080#"));
  run_until([] { return false; }, 100ms);
  std::string got;
  while (got.find("080") == std::string::npos) got += recv_once();
  EXPECT_TRUE(has_frame_element(got, "123", "1122")) << got;
  EXPECT_TRUE(has_frame_element(got, "080", "")) << got;  // two spaces before '>'
  EXPECT_FALSE(has_frame_element(got, "123", "112")) << got;
  boost::asio::write(s, boost::asio::buffer(std::string("< send 7E5 2 AB CD >")));
  ASSERT_TRUE(run_until([&] { return !rx.empty(); }));
  EXPECT_EQ(rx[0], parse_frame("7E5#ABCD"));

  tcp::socket bad(io);
  bad.connect(s.remote_endpoint());
  char buf[256];
  EXPECT_EQ(std::string(buf, bad.read_some(boost::asio::buffer(buf))), "< hi >");
  boost::asio::write(bad, boost::asio::buffer(std::string("< open no/such >")));
  EXPECT_EQ(std::string(buf, bad.read_some(boost::asio::buffer(buf))), "< error could not open bus >");
  boost::system::error_code ec;
  bad.read_some(boost::asio::buffer(buf), ec);
  EXPECT_EQ(ec, boost::asio::error::eof) << "the hub closes after refusing a bus";
}

TEST_F(HubTest, ClientReportsDisconnectedAndReconnects) {
  auto hub = std::make_unique<HubProcess>();
  const int port = hub->port();
  std::vector<std::pair<BusState, std::string>> states;
  std::vector<Frame> ra, rb;
  auto a = client(hub->uri("vcan0"), &ra);
  a->on_state([&](BusState s, const std::string& d) { states.emplace_back(s, d); });
  ASSERT_TRUE(run_until([&] { return a->state() == BusState::active; }));
  hub->stop();
  ASSERT_TRUE(run_until([&] { return a->state() == BusState::disconnected; }));
  ASSERT_FALSE(states.empty());
  EXPECT_NE(states.back().second.find("reconnecting in"), std::string::npos) << states.back().second;
  EXPECT_NE(states.back().second.find("socketcand:127.0.0.1:" + std::to_string(port) + "/vcan0"), std::string::npos);
  a->send(parse_frame("080#"));
  EXPECT_EQ(a->statistics().tx_dropped, 1U);
  run_for(300ms);  // a few failed attempts with a growing backoff
  hub = std::make_unique<HubProcess>("127.0.0.1:" + std::to_string(port));
  ASSERT_TRUE(run_until([&] { return a->state() == BusState::active; }, 8s));
  auto b = client(hub->uri("vcan0"), &rb);
  ASSERT_TRUE(run_until([&] { return b->state() == BusState::active; }));
  run_for(30ms);
  a->send(parse_frame("181#01"));
  ASSERT_TRUE(run_until([&] { return rb.size() == 1; }));
  EXPECT_EQ(rb[0], parse_frame("181#01"));
}

TEST_F(HubTest, PythonCanPeerOnTheSameHub) {
  if (!std::filesystem::exists("/usr/bin/python3")) GTEST_SKIP() << "no /usr/bin/python3";
  ChildProcess probe({"/usr/bin/python3", "-c", "import can.interfaces.socketcand"});
  if (probe.wait(20s) != 0) GTEST_SKIP() << "Debian's python3-can is not installed";
  HubProcess hub;
  std::vector<Frame> ra;
  auto a = client(hub.uri("vcan0"), &ra);
  ASSERT_TRUE(run_until([&] { return a->state() == BusState::active; }));
  ChildProcess py({"/usr/bin/python3", CELLVISOR_SOURCE_DIR "/tests/sdk/can/python_can_peer.py", "127.0.0.1",
                   std::to_string(hub.port()), "vcan0", "3"});
  ASSERT_EQ(py.read_line(20s), "ready");
  // Spaced out: python-can 4.1 loses a frame when one TCP read ends inside the next.
  const std::vector<Frame> sent{parse_frame("601#4041600000000000"), parse_frame("080#"),
                                parse_frame("12345678#0102030405")};
  for (const auto& f : sent) {
    a->send(f);
    run_for(60ms);
  }
  EXPECT_EQ(py.read_line(10s), "rx 601 4041600000000000");
  EXPECT_EQ(py.read_line(10s), "rx 80 ");
  EXPECT_EQ(py.read_line(10s), "rx 12345678 0102030405");
  EXPECT_EQ(py.read_line(10s), "sent");
  ASSERT_TRUE(run_until([&] { return ra.size() == 2; }));
  EXPECT_EQ(ra[0], parse_frame("181#01020304"));
  EXPECT_EQ(ra[1], parse_frame("1ABCDEF0#CAFE"));
  EXPECT_EQ(py.wait(10s), 0);
}

TEST_F(HubTest, HubLogsEveryFrameOnce) {
  const std::string path = (std::filesystem::temp_directory_path() /
                            ("cellvisor-canhub-" + std::to_string(::getpid()) + ".log")).string();
  {
    HubProcess hub("127.0.0.1:0", {"--can-log", path});
    std::vector<Frame> rb;
    auto a = client(hub.uri("robotA"), nullptr);
    auto b = client(hub.uri("robotA"), &rb);
    ASSERT_TRUE(run_until([&] { return a->state() == BusState::active && b->state() == BusState::active; }));
    run_for(30ms);
    a->send(parse_frame("601#4041600000000000"));
    ASSERT_TRUE(run_until([&] { return rb.size() == 1; }));
    b->send(parse_frame("581#4B41600037020000"));
    run_for(100ms);
  }
  std::ifstream in(path);
  std::vector<std::string> lines;
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  ASSERT_EQ(lines.size(), 2U);
  EXPECT_TRUE(is_log_line(lines[0], "robotA 601#4041600000000000")) << lines[0];
  EXPECT_TRUE(is_log_line(lines[1], "robotA 581#4B41600037020000")) << lines[1];
  std::filesystem::remove(path);
}

TEST_F(HubTest, BadCommandLinesFailClearly) {
  ChildProcess bad_listen({CELLVISOR_CANHUB, "--listen", "127.0.0.1"});
  EXPECT_EQ(bad_listen.wait(10s), 2);
  // No SocketCAN here (or no such interface in the VM): the bridge cannot open and the hub exits.
  ChildProcess bad_bridge({CELLVISOR_CANHUB, "--listen", "127.0.0.1:0", "--bridge", "vcan0=nosuch0"});
  EXPECT_EQ(bad_bridge.read_line(10s), std::nullopt) << "the hub must not report ready";
  EXPECT_EQ(bad_bridge.wait(10s), 1);
}

}  // namespace
