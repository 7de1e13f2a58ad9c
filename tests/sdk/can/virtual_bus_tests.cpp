#include <gtest/gtest.h>

#include <boost/asio/io_context.hpp>
#include <cellvisor/can/bus.hpp>
#include <cellvisor/clocks.hpp>

using namespace cellvisor;
using namespace cellvisor::can;
using namespace std::chrono_literals;

namespace {

struct Received {
  Frame frame;
  TimePoint at;
};

class VirtualBusTest : public ::testing::Test {
 protected:
  std::unique_ptr<Bus> open(const std::string& uri, BusOptions o = {}) {
    return open_bus(uri, io.get_executor(), clock, o);
  }
  std::vector<Received>& watch(Bus& b) {
    auto& v = seen.emplace_back(std::make_unique<std::vector<Received>>());
    auto* p = v.get();
    b.on_receive([this, p](const Frame& f) { p->push_back({f, clock.now()}); });
    return *p;
  }
  // Runs the simulation until nothing is left to do.
  void settle() {
    while (true) {
      io.restart();  // poll() leaves the context stopped once it runs out of work
      while (io.poll() > 0) {
      }
      if (!clock.advance()) break;
    }
  }
  // Designated initializers must work without warnings for the options' users.
  static BusOptions no_model() { return BusOptions{.bitrate = 0}; }

  boost::asio::io_context io;
  VirtualClock clock;
  std::vector<std::unique_ptr<std::vector<Received>>> seen;
};

TEST_F(VirtualBusTest, SameNameIsOneWireWithoutEcho) {
  auto a = open("virtual:w1", no_model());
  auto b = open("virtual:w1", no_model());
  auto c = open("virtual:w1", no_model());
  auto other = open("virtual:w2", no_model());
  auto& ra = watch(*a);
  auto& rb = watch(*b);
  auto& rc = watch(*c);
  auto& ro = watch(*other);
  a->send(make_frame(0x601, {0x40, 0x41, 0x60, 0}));
  EXPECT_TRUE(rb.empty()) << "send must not deliver synchronously";
  settle();
  ASSERT_EQ(rb.size(), 1U);
  ASSERT_EQ(rc.size(), 1U);
  EXPECT_EQ(to_string(rb[0].frame), "601#40416000");
  EXPECT_TRUE(ra.empty());
  EXPECT_TRUE(ro.empty());
  EXPECT_EQ(a->statistics().tx_frames, 1U);
  EXPECT_EQ(b->statistics().rx_frames, 1U);
  EXPECT_EQ(a->state(), BusState::active);
}

TEST_F(VirtualBusTest, ReceiveOwnEchoesToTheSender) {
  BusOptions o = no_model();
  o.receive_own = true;
  auto a = open("virtual:own", o);
  auto b = open("virtual:own", no_model());
  auto& ra = watch(*a);
  auto& rb = watch(*b);
  a->send(make_frame(0x080, {}));
  settle();
  ASSERT_EQ(ra.size(), 1U);
  ASSERT_EQ(rb.size(), 1U);
}

TEST_F(VirtualBusTest, FramesTakeTheirLengthOnTheWire) {
  auto a = open("virtual:timing");
  auto b = open("virtual:timing");
  auto& rb = watch(*b);
  const Frame f = parse_frame("181#0011223344556677");
  const TimePoint t0 = clock.now();
  a->send(f);
  settle();
  ASSERT_EQ(rb.size(), 1U);
  // 1 Mbit/s: one bit per microsecond.
  EXPECT_EQ(rb[0].at - t0, std::chrono::microseconds(frame_bits(f)));
  EXPECT_EQ(a->statistics().tx_bits, frame_bits(f));

  BusOptions slow;
  slow.bitrate = 125'000;
  slow.stuffing = BitStuffing::worst_case;
  auto s1 = open("virtual:slow", slow);
  auto s2 = open("virtual:slow", slow);
  auto& rs = watch(*s2);
  const TimePoint t1 = clock.now();
  s1->send(f);
  settle();
  ASSERT_EQ(rs.size(), 1U);
  EXPECT_EQ(rs[0].at - t1, std::chrono::microseconds(135 * 8));
}

TEST_F(VirtualBusTest, QueuedFramesWinArbitrationByIdentifier) {
  auto a = open("virtual:arb");
  auto b = open("virtual:arb");
  auto c = open("virtual:arb");
  auto& rc = watch(*c);
  const Frame high = parse_frame("701#05");
  const Frame low = parse_frame("080#");
  const Frame mid = parse_frame("181#01020304");
  const TimePoint t0 = clock.now();
  a->send(high);
  b->send(mid);
  a->send(low);  // queued behind a's own 701: a controller sends its queue in order
  settle();
  ASSERT_EQ(rc.size(), 3U);
  EXPECT_EQ(rc[0].frame, mid);
  EXPECT_EQ(rc[1].frame, high);
  EXPECT_EQ(rc[2].frame, low);
  const auto us = [](std::uint32_t bits) { return std::chrono::microseconds(bits); };
  EXPECT_EQ(rc[0].at - t0, us(frame_bits(mid)));
  EXPECT_EQ(rc[1].at - t0, us(frame_bits(mid) + frame_bits(high)));
  EXPECT_EQ(rc[2].at - t0, us(frame_bits(mid) + frame_bits(high) + frame_bits(low)));
}

TEST_F(VirtualBusTest, LoadOverTheLastSecondInVirtualTime) {
  auto a = open("virtual:load");
  auto b = open("virtual:load");
  watch(*b);
  const Frame f = parse_frame("181#0011223344556677");
  // 1000 frames, one per millisecond, for one second of virtual time.
  Timer t(clock, io.get_executor());
  int left = 1000;
  std::function<void()> tick = [&] {
    a->send(f);
    if (--left > 0) t.start_after(1ms, tick);
  };
  tick();
  settle();
  const double expected = 1000.0 * frame_bits(f) / 1e6;
  EXPECT_NEAR(a->statistics().load, expected, 0.002);
  EXPECT_NEAR(b->statistics().load, expected, 0.002);
  EXPECT_EQ(b->statistics().rx_frames, 1000U);
  // A second later the wire has been idle for the whole window.
  Timer later(clock, io.get_executor());
  later.start_after(1500ms, [] {});
  settle();
  EXPECT_EQ(a->statistics().load, 0.0);
}

TEST_F(VirtualBusTest, FullTransmitQueueDropsAndCounts) {
  BusOptions o;
  o.tx_queue_length = 4;
  auto a = open("virtual:full", o);
  auto b = open("virtual:full", o);
  auto& rb = watch(*b);
  for (int i = 0; i < 10; ++i) a->send(make_frame(0x200, {static_cast<std::uint8_t>(i)}));
  settle();
  EXPECT_EQ(rb.size(), 4U);
  EXPECT_EQ(a->statistics().tx_dropped, 6U);
}

TEST_F(VirtualBusTest, ReceiveFiltersApply) {
  BusOptions o = no_model();
  o.filters = {Filter{.id = 0x580, .mask = 0x780}};
  auto a = open("virtual:flt", no_model());
  auto b = open("virtual:flt", o);
  auto& rb = watch(*b);
  a->send(make_frame(0x581, {0x4B}));
  a->send(make_frame(0x181, {0x01}));
  settle();
  ASSERT_EQ(rb.size(), 1U);
  EXPECT_EQ(rb[0].frame.id, 0x581U);
}

TEST_F(VirtualBusTest, ClosingASenderMidFrameFreesTheWire) {
  auto a = open("virtual:gone");
  auto b = open("virtual:gone");
  auto c = open("virtual:gone");
  auto& rc = watch(*c);
  a->send(make_frame(0x100, {1}));
  b->send(make_frame(0x200, {2}));
  io.restart();
  while (io.poll() > 0) {
  }
  a->close();  // a's frame was on the wire and is lost
  settle();
  ASSERT_EQ(rc.size(), 1U);
  EXPECT_EQ(rc[0].frame.id, 0x200U);
  EXPECT_EQ(a->state(), BusState::disconnected);
}

TEST_F(VirtualBusTest, RunsUnderRunVirtual) {
  auto a = open("virtual:rv");
  auto b = open("virtual:rv");
  int got = 0;
  b->on_receive([&](const Frame& f) {
    ++got;
    if (f.id == 0x601) b->send(make_frame(0x581, {0x60}));
  });
  a->on_receive([&](const Frame& f) {
    EXPECT_EQ(f.id, 0x581U);
    io.stop();
  });
  a->send(make_frame(0x601, {0x2B, 0x40, 0x60, 0, 0x06, 0}));
  run_virtual(io, clock);
  EXPECT_EQ(got, 1);
  EXPECT_GT(clock.now().time_since_epoch(), 150us);
}

TEST(OpenBus, UriErrorsNameTheUri) {
  boost::asio::io_context io;
  VirtualClock clock;
  auto message = [&](const char* uri) {
    try {
      open_bus(uri, io.get_executor(), clock);
    } catch (const BusError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(message("vcan0").find("bus \"vcan0\": no bus type"), std::string::npos);
  EXPECT_NE(message("serial:x").find("unknown bus type \"serial\""), std::string::npos);
  EXPECT_NE(message("virtual:").find("needs a name"), std::string::npos);
  EXPECT_NE(message("socketcand:localhost/vcan0").find("HOST:PORT/BUS"), std::string::npos);
  EXPECT_NE(message("socketcand:localhost:99999/vcan0").find("not a number"), std::string::npos);
  EXPECT_NE(message("socketcan:averyveryverylongname").find("longer than 15"), std::string::npos);
  auto bus = open_bus("virtual:x", io.get_executor(), clock);
  Frame bad = make_frame(0x100, {});
  bad.len = 9;
  EXPECT_THROW(bus->send(bad), BusError);
}

}  // namespace
