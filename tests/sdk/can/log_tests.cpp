#include <gtest/gtest.h>

#include <boost/asio/io_context.hpp>
#include <cellvisor/can/log.hpp>
#include <cellvisor/clocks.hpp>
#include <filesystem>
#include <fstream>

using namespace cellvisor;
using namespace cellvisor::can;
using namespace std::chrono_literals;

namespace {

std::string temp_path(const std::string& name) {
  return (std::filesystem::temp_directory_path() / ("cellvisor-can-" + std::to_string(::getpid()) + "-" + name)).string();
}

std::vector<std::string> lines_of(const std::string& path) {
  std::ifstream in(path);
  std::vector<std::string> out;
  for (std::string l; std::getline(in, l);) out.push_back(l);
  return out;
}

void settle(boost::asio::io_context& io, VirtualClock& clock) {
  while (true) {
    io.restart();
    while (io.poll() > 0) {
    }
    if (!clock.advance()) break;
  }
}

const auto kEpoch = std::chrono::system_clock::time_point(std::chrono::seconds(1700000000));

TEST(CanLog, LineFormatRoundTrips) {
  LogRecord r{kEpoch + 249713us, "vcan0", parse_frame("044#2A366C2BBA")};
  EXPECT_EQ(format_log_line(r), "(1700000000.249713) vcan0 044#2A366C2BBA");
  const LogRecord back = parse_log_line("(1436509052.249713) vcan0 044#2A366C2BBA");
  EXPECT_EQ(back.interface, "vcan0");
  EXPECT_EQ(back.frame, parse_frame("044#2A366C2BBA"));
  EXPECT_EQ(std::chrono::duration_cast<std::chrono::microseconds>(back.time.time_since_epoch()).count(),
            1436509052249713LL);
  EXPECT_EQ(parse_log_line("(1436509052.249713) can1 12345678#R T").frame, parse_frame("12345678#R"));
  EXPECT_THROW(parse_log_line("1436509052.249713 vcan0 044#2A"), std::invalid_argument);
  EXPECT_THROW(parse_log_line("(1436509052.2497) vcan0 044#2A"), std::invalid_argument);
  EXPECT_THROW(parse_log_line("(1436509052.249713) vcan0"), std::invalid_argument);
  EXPECT_THROW(parse_log_line("(1436509052.249713) vcan0 04#2A"), std::invalid_argument);
}

TEST(CanLog, BusWritesSentAndReceivedFrames) {
  const std::string path = temp_path("written.log");
  boost::asio::io_context io;
  VirtualClock clock(kEpoch);
  {
    BusOptions logged;
    logged.log_file = path;
    auto a = open_bus("virtual:logw", io.get_executor(), clock, logged);
    auto b = open_bus("virtual:logw", io.get_executor(), clock);
    b->on_receive([&](const Frame& f) {
      if (f.id == 0x601) b->send(parse_frame("581#4B41600037020000"));
    });
    a->send(parse_frame("601#4041600000000000"));
    settle(io, clock);
  }
  const auto request = frame_bits(parse_frame("601#4041600000000000"));
  const auto reply = frame_bits(parse_frame("581#4B41600037020000"));
  char expected[64];
  std::snprintf(expected, sizeof expected, "(1700000000.%06u) logw 581#4B41600037020000", request + reply);
  const auto lines = lines_of(path);
  ASSERT_EQ(lines.size(), 2U);
  EXPECT_EQ(lines[0], "(1700000000.000000) logw 601#4041600000000000");
  EXPECT_EQ(lines[1], expected);
  std::filesystem::remove(path);
}

TEST(CanLog, ReadAndReplayKeepSpacing) {
  const std::string path = temp_path("replay.log");
  {
    std::ofstream out(path);
    out << "(1700000000.100000) can0 080#\n"
        << "(1700000000.100500) can0 181#0102\n"
        << "(1700000000.100600) can1 7FF#FF\n"
        << "\n"
        << "(1700000000.102000) can0 18FF0001#AABBCCDD T\n";
  }
  const auto records = read_log(path);
  ASSERT_EQ(records.size(), 4U);
  boost::asio::io_context io;
  VirtualClock clock(kEpoch);
  BusOptions no_model;
  no_model.bitrate = 0;
  auto src = open_bus("virtual:replay", io.get_executor(), clock, no_model);
  auto dst = open_bus("virtual:replay", io.get_executor(), clock, no_model);
  std::vector<std::pair<Frame, Duration>> got;
  const TimePoint t0 = clock.now();
  dst->on_receive([&](const Frame& f) { got.emplace_back(f, clock.now() - t0); });
  LogReplay replay(*src, records, clock, io.get_executor(), "can0");
  bool done = false;
  replay.start([&] { done = true; });
  settle(io, clock);
  EXPECT_TRUE(done);
  EXPECT_EQ(replay.sent(), 3U);
  ASSERT_EQ(got.size(), 3U);
  EXPECT_EQ(got[0].first, parse_frame("080#"));
  EXPECT_EQ(got[0].second, 0us);
  EXPECT_EQ(got[1].first, parse_frame("181#0102"));
  EXPECT_EQ(got[1].second, 500us);
  EXPECT_EQ(got[2].first, parse_frame("18FF0001#AABBCCDD"));
  EXPECT_EQ(got[2].second, 2000us);
  std::filesystem::remove(path);
}

TEST(CanLog, ReadErrorsNameFileAndLine) {
  const std::string path = temp_path("bad.log");
  {
    std::ofstream out(path);
    out << "(1700000000.100000) can0 080#\n(1700000000.100500) can0 181#01G2\n";
  }
  try {
    read_log(path);
    FAIL() << "no error";
  } catch (const BusError& e) {
    EXPECT_NE(std::string(e.what()).find(path + ":2: "), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("not a hex digit"), std::string::npos) << e.what();
  }
  std::filesystem::remove(path);
  EXPECT_THROW(read_log(path), BusError);
}

}  // namespace

TEST(CanLog, TimeStampsBeyondTheClockAreRefused) {
  EXPECT_THROW(parse_log_line("(94366509052.249713) vcan0 034#2A"), std::invalid_argument);
  EXPECT_NO_THROW(parse_log_line("(8999999999.999999) vcan0 034#2A"));
}
