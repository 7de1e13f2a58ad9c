#include <gtest/gtest.h>

#include <cellvisor/can/bus.hpp>

using namespace cellvisor::can;

TEST(Frame, StandardDataFrameRoundTrips) {
  const Frame f = make_frame(0x601, {0x40, 0x41, 0x60, 0x00, 0x00, 0x00, 0x00, 0x00});
  EXPECT_EQ(to_string(f), "601#4041600000000000");
  const Frame back = parse_frame("601#4041600000000000");
  EXPECT_EQ(back, f);
  EXPECT_EQ(back.id, 0x601U);
  EXPECT_FALSE(back.extended);
  EXPECT_EQ(back.len, 8);
  EXPECT_EQ(back.data[1], 0x41);
}

TEST(Frame, ExtendedEmptyRemoteAndErrorFrames) {
  const Frame ext = parse_frame("12345678#");
  EXPECT_TRUE(ext.extended);
  EXPECT_EQ(ext.id, 0x12345678U);
  EXPECT_EQ(ext.len, 0);
  EXPECT_EQ(to_string(ext), "12345678#");

  const Frame small_ext = make_frame(0x80, {0xAA}, true);
  EXPECT_EQ(to_string(small_ext), "00000080#AA");

  const Frame rtr = parse_frame("123#R");
  EXPECT_TRUE(rtr.rtr);
  EXPECT_EQ(rtr.len, 0);
  EXPECT_EQ(to_string(rtr), "123#R");
  const Frame rtr3 = parse_frame("123#R3");
  EXPECT_EQ(rtr3.len, 3);
  EXPECT_EQ(to_string(rtr3), "123#R3");

  const Frame err = parse_frame("20000040#0000000000000000");
  EXPECT_TRUE(err.error);
  EXPECT_FALSE(err.extended);
  EXPECT_EQ(err.id, 0x40U);
  EXPECT_EQ(to_string(err), "20000040#0000000000000000");

  EXPECT_EQ(to_string(parse_frame("080#")), "080#");
  EXPECT_EQ(parse_frame("701#7f"), make_frame(0x701, {0x7F}));
  EXPECT_EQ(parse_frame("601#40.41.60.00"), make_frame(0x601, {0x40, 0x41, 0x60, 0x00}));
}

TEST(Frame, CanFdFrames) {
  const Frame fd = parse_frame("123##1" + std::string(24, 'A'));
  EXPECT_TRUE(fd.fd);
  EXPECT_EQ(fd.len, 12);
  EXPECT_EQ(fd.data[11], 0xAA);
  EXPECT_EQ(to_string(fd), "123##0" + std::string(24, 'A'));
  EXPECT_THROW(parse_frame("123##1" + std::string(18, 'A')), std::invalid_argument);  // 9 bytes
}

TEST(Frame, EqualityIgnoresBytesBeyondLength) {
  Frame a = make_frame(0x181, {1, 2});
  Frame b = a;
  b.data[5] = 0x55;
  EXPECT_EQ(a, b);
  b.data[1] = 3;
  EXPECT_NE(a, b);
  Frame c = a;
  c.extended = true;
  EXPECT_NE(a, c);
  Frame r1 = parse_frame("123#R2");
  Frame r2 = r1;
  r2.data[0] = 9;
  EXPECT_EQ(r1, r2);
}

TEST(Frame, ParseErrorsNameTheProblem) {
  auto message = [](const char* text) {
    try {
      parse_frame(text);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(message("601").find("no '#'"), std::string::npos);
  EXPECT_NE(message("6011#00").find("3 (11-bit) or 8 (29-bit)"), std::string::npos);
  EXPECT_NE(message("800#00").find("above 7FF"), std::string::npos);
  EXPECT_NE(message("60G#00").find("'G' is not a hex digit"), std::string::npos);
  EXPECT_NE(message("601#123").find("odd number"), std::string::npos);
  EXPECT_NE(message("601#001122334455667788").find("more than 8"), std::string::npos);
  EXPECT_NE(message("601#zz").find("column 5"), std::string::npos);
  EXPECT_NE(message("123#R9").find("0-8"), std::string::npos);
  EXPECT_THROW(make_frame(0x800, {}), std::invalid_argument);
  EXPECT_THROW(make_frame(0x1, {1, 2, 3, 4, 5, 6, 7, 8, 9}), std::invalid_argument);
}

TEST(FrameBits, WithoutStuffingTheFieldsAddUp) {
  // SOF 1, id 11, RTR/IDE/r0 3, DLC 4, CRC 15, then 13 bits of delimiters, ACK, EOF and IFS.
  EXPECT_EQ(frame_bits(parse_frame("080#"), BitStuffing::none), 47U);
  EXPECT_EQ(frame_bits(parse_frame("181#0011223344556677"), BitStuffing::none), 111U);
  // 29-bit: 20 more bits of arbitration and control.
  EXPECT_EQ(frame_bits(parse_frame("18FF0001#0011223344556677"), BitStuffing::none), 131U);
}

TEST(FrameBits, WorstCaseStuffing) {
  EXPECT_EQ(frame_bits(parse_frame("080#"), BitStuffing::worst_case), 47U + 8U);
  EXPECT_EQ(frame_bits(parse_frame("181#0011223344556677"), BitStuffing::worst_case), 111U + 24U);
  EXPECT_EQ(frame_bits(parse_frame("18FF0001#0011223344556677"), BitStuffing::worst_case), 131U + 29U);
}

TEST(FrameBits, ExactStuffingOfAnAllZeroFrame) {
  // 000# is 19 dominant bits and a CRC of zero: 34 zeros, stuffed after every fifth.
  EXPECT_EQ(frame_bits(parse_frame("000#"), BitStuffing::exact), 34U + 6U + 13U);
  // Alternating bits never need stuffing before the CRC; the count lies between the bounds.
  for (const char* text : {"555#5555", "181#0011223344556677", "7FF#FFFFFFFFFFFFFFFF", "1FFFFFFF#00"}) {
    const Frame f = parse_frame(text);
    EXPECT_GE(frame_bits(f, BitStuffing::exact), frame_bits(f, BitStuffing::none)) << text;
    EXPECT_LE(frame_bits(f, BitStuffing::exact), frame_bits(f, BitStuffing::worst_case)) << text;
  }
  EXPECT_GT(frame_bits(parse_frame("7FF#FFFFFFFFFFFFFFFF")), frame_bits(parse_frame("555#5555555555555555")));
}

TEST(Filters, SocketcanMeaning) {
  const std::vector<Filter> tpdo1{{.id = 0x180, .mask = 0x780}};
  EXPECT_TRUE(passes(tpdo1, make_frame(0x181, {})));
  EXPECT_TRUE(passes(tpdo1, make_frame(0x1FF, {})));
  EXPECT_FALSE(passes(tpdo1, make_frame(0x201, {})));
  EXPECT_FALSE(passes(tpdo1, make_frame(0x181, {}, true)));  // format must match
  const std::vector<Filter> not_sync{{.id = 0x080, .mask = 0x7FF, .invert = true}};
  EXPECT_FALSE(passes(not_sync, make_frame(0x080, {})));
  EXPECT_TRUE(passes(not_sync, make_frame(0x081, {})));
  EXPECT_TRUE(passes({}, make_frame(0x7FF, {})));
  Frame err;
  err.error = true;
  EXPECT_TRUE(passes(tpdo1, err));
}

TEST(BusState, Names) {
  EXPECT_STREQ(to_string(BusState::bus_off), "bus-off");
  EXPECT_STREQ(to_string(BusState::error_passive), "error-passive");
  EXPECT_STREQ(to_string(BusState::active), "active");
}
