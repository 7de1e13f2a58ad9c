#include <gtest/gtest.h>

#include <cellvisor/can/socketcand.hpp>

using namespace cellvisor::can;
using namespace cellvisor::can::socketcand;

TEST(SocketcandProtocol, ElementsAcrossReadBoundaries) {
  ElementReader r;
  r.feed("< hi >< ok");
  EXPECT_EQ(r.next(), "hi");
  EXPECT_EQ(r.next(), std::nullopt);
  r.feed(" >\n  < frame 123 1.5 ");
  EXPECT_EQ(r.next(), "ok");
  EXPECT_EQ(r.next(), std::nullopt);
  r.feed("11 >");
  EXPECT_EQ(r.next(), "frame 123 1.5 11");
}

TEST(SocketcandProtocol, GarbageAndOverlongElementsAreErrors) {
  ElementReader r(16);
  EXPECT_THROW(r.feed("hello"), ProtocolError);
  ElementReader r2(16);
  EXPECT_THROW(r2.feed("< " + std::string(40, 'x') + " >"), ProtocolError);
  ElementReader r3;
  EXPECT_THROW(r3.feed("< a < b >"), ProtocolError);
}

TEST(SocketcandProtocol, SendFormatIsByteExact) {
  EXPECT_EQ(format_send(make_frame(0x601, {0x40, 0x41, 0x60, 0x00})), "< send 601 4 40 41 60 00 >");
  EXPECT_EQ(format_send(make_frame(0x80, {})), "< send 080 0 >");
  EXPECT_EQ(format_send(make_frame(0x1ABCDEF0, {0xCA, 0xFE}, true)), "< send 1ABCDEF0 2 CA FE >");
}

TEST(SocketcandProtocol, FrameFormatIsByteExact) {
  const auto t = std::chrono::system_clock::time_point(std::chrono::microseconds(1797182587200501LL));
  EXPECT_EQ(format_frame(make_frame(0x123, {0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77, 0x88}), t),
            "< frame 123 1797182587.200501 1122334455667788 >");
  // An empty payload leaves two spaces before the '>', as socketcand does.
  EXPECT_EQ(format_frame(make_frame(0x080, {}), t), "< frame 080 1797182587.200501  >");
  EXPECT_EQ(format_frame(make_frame(0x00000080, {0x01}, true), t), "< frame 00000080 1797182587.200501 01 >");
}

TEST(SocketcandProtocol, ParsesSendAsSocketcandAndPythonCanWriteIt) {
  EXPECT_EQ(parse_send(split("send 123 8 11 22 33 44 55 66 77 88")),
            make_frame(0x123, {0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77, 0x88}));
  // python-can: no leading zeros, single-digit bytes.
  EXPECT_EQ(parse_send(split("send 81 2 1 a")), make_frame(0x081, {0x01, 0x0A}));
  const Frame ext = parse_send(split("send 1234 1 ff"));
  EXPECT_TRUE(ext.extended);
  EXPECT_EQ(ext.id, 0x1234U);
  EXPECT_EQ(parse_send(split("send 080 0")), make_frame(0x080, {}));
  EXPECT_THROW(parse_send(split("send 123 2 11")), ProtocolError);
  EXPECT_THROW(parse_send(split("send 123 9 1 2 3 4 5 6 7 8 9")), ProtocolError);
  EXPECT_THROW(parse_send(split("send 1G3 1 00")), ProtocolError);
  EXPECT_THROW(parse_send(split("send 800 0")), ProtocolError);
  EXPECT_THROW(parse_send(split("send 123 1 123")), ProtocolError);
  try {
    parse_send(split("send 123 2 11"));
  } catch (const ProtocolError& e) {
    EXPECT_NE(std::string(e.what()).find("length 2 but 1 data bytes"), std::string::npos) << e.what();
  }
}

TEST(SocketcandProtocol, ParsesFrameElements) {
  const auto tf = parse_frame_element(split("frame 1ABCDEF0 1797182587.200501 CAFE"));
  EXPECT_EQ(tf.frame, make_frame(0x1ABCDEF0, {0xCA, 0xFE}, true));
  EXPECT_EQ(std::chrono::duration_cast<std::chrono::microseconds>(tf.time.time_since_epoch()).count(),
            1797182587200501LL);
  EXPECT_EQ(parse_frame_element(split("frame 080 1.000000 ")).frame, make_frame(0x080, {}));
  EXPECT_THROW(parse_frame_element(split("frame 123 abc 11")), ProtocolError);
  EXPECT_THROW(parse_frame_element(split("frame 123 1.0 112")), ProtocolError);
  EXPECT_THROW(parse_frame_element(split("frame 123 1.0 001122334455667788")), ProtocolError);
}

TEST(SocketcandProtocol, TimeStampsBeyondTheClockAreRefused) {
  EXPECT_THROW(parse_frame_element(split("frame 123 94366509052.249713 11")), ProtocolError);
}
