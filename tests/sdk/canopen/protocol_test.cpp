#include "wire.hpp"

#include <cellvisor/canopen/cia402.hpp>
#include <cellvisor/canopen/pdo.hpp>
#include <cellvisor/canopen/protocol.hpp>
#include <gtest/gtest.h>

using namespace cellvisor::canopen;
using wire::bytes;
using wire::hex;
using wire::str;

TEST(CanopenIds, PredefinedConnectionSet) {
  EXPECT_EQ(cob::tpdo(1, 5), 0x185u);
  EXPECT_EQ(cob::tpdo(4, 5), 0x485u);
  EXPECT_EQ(cob::rpdo(1, 5), 0x205u);
  EXPECT_EQ(cob::rpdo(4, 5), 0x505u);
  EXPECT_EQ(cob::sdo_rx(5), 0x605u);
  EXPECT_EQ(cob::sdo_tx(5), 0x585u);
  EXPECT_EQ(cob::heartbeat(5), 0x705u);
  EXPECT_EQ(cob::emcy(5), 0x085u);
  auto c = classify(wire::frame(0x283, "00"));
  EXPECT_EQ(c.kind, FrameKind::tpdo);
  EXPECT_EQ(c.pdo, 2);
  EXPECT_EQ(c.node, 3);
  EXPECT_EQ(classify(wire::frame(0x080, "")).kind, FrameKind::sync);
  EXPECT_EQ(classify(wire::frame(0x081, "")).kind, FrameKind::emcy);
  EXPECT_EQ(classify(wire::frame(0x57F, "")).kind, FrameKind::rpdo);
  EXPECT_EQ(classify(wire::frame(0x7E5, "")).kind, FrameKind::other);
  EXPECT_THROW(check_node(0), std::invalid_argument);
  EXPECT_THROW(check_node(128), std::invalid_argument);
  EXPECT_NO_THROW(check_node(127));
}

TEST(CanopenNmt, CommandsByteExact) {
  EXPECT_EQ(str(nmt_frame(NmtCommand::start, 3)), "000#0103");
  EXPECT_EQ(str(nmt_frame(NmtCommand::stop, 3)), "000#0203");
  EXPECT_EQ(str(nmt_frame(NmtCommand::enter_preoperational, 0)), "000#8000");
  EXPECT_EQ(str(nmt_frame(NmtCommand::reset_node, 127)), "000#817F");
  EXPECT_EQ(str(nmt_frame(NmtCommand::reset_communication, 1)), "000#8201");
  auto m = decode_nmt(wire::frame(0, "8105"));
  ASSERT_TRUE(m);
  EXPECT_EQ(m->command, NmtCommand::reset_node);
  EXPECT_EQ(m->node, 5);
  EXPECT_FALSE(decode_nmt(wire::frame(0, "0305")));   // no such command
  EXPECT_FALSE(decode_nmt(wire::frame(0, "01")));     // too short
  EXPECT_FALSE(decode_nmt(wire::frame(0, "0180")));   // node 128
}

TEST(CanopenNmt, HeartbeatAndBootUp) {
  EXPECT_EQ(str(heartbeat_frame(4, NmtState::boot_up)), "704#00");
  EXPECT_EQ(str(heartbeat_frame(4, NmtState::stopped)), "704#04");
  EXPECT_EQ(str(heartbeat_frame(4, NmtState::operational)), "704#05");
  EXPECT_EQ(str(heartbeat_frame(4, NmtState::preoperational)), "704#7F");
  EXPECT_EQ(decode_heartbeat(wire::frame(0x704, "7F")), NmtState::preoperational);
  EXPECT_EQ(decode_heartbeat(wire::frame(0x704, "85")), NmtState::operational);  // toggle bit of node guarding
  EXPECT_FALSE(decode_heartbeat(wire::frame(0x704, "33")));
  EXPECT_FALSE(decode_heartbeat(wire::frame(0x604, "05")));
  EXPECT_EQ(heartbeat_consumer_entry(0x7F, 300), 0x007F012Cu);
}

TEST(CanopenSync, WithAndWithoutCounter) {
  EXPECT_EQ(str(sync_frame()), "080#");
  EXPECT_EQ(str(sync_frame(std::uint8_t{7})), "080#07");
}

TEST(CanopenEmcy, EncodeDecodeAndText) {
  Emergency e{0x2310, 0x03, {1, 2, 3, 4, 5}};
  EXPECT_EQ(str(emcy_frame(2, e)), "082#1023030102030405");
  auto d = decode_emcy(wire::frame(0x082, "3081110000000000"));
  ASSERT_TRUE(d);
  EXPECT_EQ(d->code, 0x8130);
  EXPECT_EQ(d->error_register, 0x11);
  EXPECT_EQ(emcy_text(0x2310), "over-current");
  EXPECT_EQ(emcy_text(0x8130), "life guard or heartbeat error");
  EXPECT_EQ(emcy_text(0x0000), "error reset or no error");
  EXPECT_EQ(emcy_text(0x4321), "temperature (0x4321)");
  EXPECT_EQ(emcy_text(0xFF12), "device specific (0xFF12)");
  EXPECT_FALSE(decode_emcy(wire::frame(0x082, "1023")));
}

TEST(CanopenSdo, AbortTexts) {
  EXPECT_EQ(abort_text(0x06020000), "object does not exist in the object dictionary (0x06020000)");
  EXPECT_EQ(abort_text(0x06010002), "attempt to write a read only object (0x06010002)");
  EXPECT_EQ(abort_text(0x06090030), "invalid value for parameter (0x06090030)");
  EXPECT_EQ(abort_text(0x12345678), "unknown abort code (0x12345678)");
  EXPECT_EQ(hex(sdo_abort(0x6041, 0, abort_code::read_only)), "8041600002000106");
}

TEST(CanopenSdo, ExpeditedUploadByteExact) {
  auto t = SdoClientTransfer::upload(0x6041, 0);
  EXPECT_EQ(hex(t.start()), "4041600000000000");
  auto a = t.on_response(bytes("4B41600037020000"));
  EXPECT_EQ(a.step, SdoClientTransfer::Step::done);
  EXPECT_EQ(hex(t.data()), "3702");
  for (auto [cmd, n] : {std::pair{"43", 4}, {"47", 3}, {"4B", 2}, {"4F", 1}, {"42", 4}}) {
    auto u = SdoClientTransfer::upload(0x1000, 0);
    u.start();
    ASSERT_EQ(u.on_response(bytes(std::string(cmd) + "00100011223344")).step, SdoClientTransfer::Step::done);
    EXPECT_EQ(u.data().size(), std::size_t(n)) << cmd;
  }
}

TEST(CanopenSdo, ExpeditedDownloadByteExact) {
  const std::pair<std::vector<std::uint8_t>, const char*> cases[] = {
      {{0x11, 0x22, 0x33, 0x44}, "237A601711223344"},
      {{0x11, 0x22, 0x33}, "277A601711223300"},
      {{0x11, 0x22}, "2B7A601711220000"},
      {{0x11}, "2F7A601711000000"},
  };
  for (const auto& [data, expected] : cases) {
    auto t = SdoClientTransfer::download(0x607A, 0x17, data);
    EXPECT_EQ(hex(t.start()), expected);
    EXPECT_EQ(t.on_response(bytes("607A601700000000")).step, SdoClientTransfer::Step::done);
  }
}

TEST(CanopenSdo, SegmentedUploadByteExact) {
  // "cellvisor drive" from 0x1008: 15 bytes in three segments, toggling.
  auto t = SdoClientTransfer::upload(0x1008, 0);
  EXPECT_EQ(hex(t.start()), "4008100000000000");
  auto a = t.on_response(bytes("410810000F000000"));
  ASSERT_EQ(a.step, SdoClientTransfer::Step::send);
  EXPECT_EQ(hex(a.frame), "6000000000000000");
  a = t.on_response(bytes("0063656C6C766973"));
  ASSERT_EQ(a.step, SdoClientTransfer::Step::send);
  EXPECT_EQ(hex(a.frame), "7000000000000000");
  a = t.on_response(bytes("106F722064726976"));
  ASSERT_EQ(a.step, SdoClientTransfer::Step::send);
  EXPECT_EQ(hex(a.frame), "6000000000000000");
  a = t.on_response(bytes("0D65000000000000"));  // 1 byte, last
  ASSERT_EQ(a.step, SdoClientTransfer::Step::done);
  EXPECT_EQ(std::string(t.data().begin(), t.data().end()), "cellvisor drive");
}

TEST(CanopenSdo, SegmentedUploadToggleErrorAborts) {
  auto t = SdoClientTransfer::upload(0x1008, 0);
  t.start();
  t.on_response(bytes("410810000F000000"));
  auto a = t.on_response(bytes("1063656C6C766973"));  // toggle 1 where 0 is due
  EXPECT_EQ(a.step, SdoClientTransfer::Step::failed);
  EXPECT_TRUE(a.send_abort);
  EXPECT_EQ(hex(a.frame), "8008100000000305");
  EXPECT_EQ(a.abort, abort_code::toggle);
}

TEST(CanopenSdo, SegmentedDownloadByteExact) {
  const std::string text = "hello cellvisor";  // 15 bytes
  auto t = SdoClientTransfer::download(0x2000, 1, std::vector<std::uint8_t>(text.begin(), text.end()));
  EXPECT_EQ(hex(t.start()), "210020010F000000");
  auto a = t.on_response(bytes("6000200100000000"));
  ASSERT_EQ(a.step, SdoClientTransfer::Step::send);
  EXPECT_EQ(hex(a.frame), "0068656C6C6F2063");  // toggle 0, 7 bytes
  a = t.on_response(bytes("2000000000000000"));
  ASSERT_EQ(a.step, SdoClientTransfer::Step::send);
  EXPECT_EQ(hex(a.frame), "10656C6C7669736F");  // toggle 1
  a = t.on_response(bytes("3000000000000000"));
  ASSERT_EQ(a.step, SdoClientTransfer::Step::send);
  EXPECT_EQ(hex(a.frame), "0D72000000000000");  // toggle 0, 1 byte (n = 6), last
  a = t.on_response(bytes("2000000000000000"));
  EXPECT_EQ(a.step, SdoClientTransfer::Step::done);
}

TEST(CanopenSdo, ServerAbortReported) {
  auto t = SdoClientTransfer::download(0x6041, 0, {0x06, 0x00});
  t.start();
  auto a = t.on_response(bytes("8041600002000106"));
  EXPECT_EQ(a.step, SdoClientTransfer::Step::failed);
  EXPECT_FALSE(a.send_abort);
  EXPECT_EQ(a.abort, abort_code::read_only);
  EXPECT_EQ(a.reason, "attempt to write a read only object (0x06010002)");
}

TEST(CanopenSdo, ResponseForAnotherObjectIsRefused) {
  auto t = SdoClientTransfer::upload(0x6041, 0);
  t.start();
  auto a = t.on_response(bytes("4B64600000000000"));
  EXPECT_EQ(a.step, SdoClientTransfer::Step::failed);
  EXPECT_EQ(a.abort, abort_code::bad_command);
  EXPECT_EQ(hex(t.timeout_abort()), "8041600000000405");
}

TEST(CanopenValues, LittleEndianAndSign) {
  EXPECT_EQ(hex(le_bytes(0x12345678, 4)), "78563412");
  EXPECT_EQ(from_le(bytes("FEFFFFFF")), 0xFFFFFFFEu);
  EXPECT_EQ(sign_extend(0xFFFFFFFE, 32), -2);
  EXPECT_EQ(sign_extend(0x80, 8), -128);
  EXPECT_EQ(sign_extend(0x7F, 8), 127);
}

TEST(CanopenPdo, MappingEntriesAndPacking) {
  EXPECT_EQ(PdoEntry({0x6041, 0, 16}).encode(), 0x60410010u);
  EXPECT_EQ(PdoEntry({0x6064, 0, 32}).encode(), 0x60640020u);
  EXPECT_EQ(PdoEntry::decode(0x607A0020), (PdoEntry{0x607A, 0, 32}));
  PdoMapping m{{{0x6041, 0, 16}, {0x6064, 0, 32}, {0x6061, 0, 8}}};
  EXPECT_EQ(m.bits(), 56u);
  EXPECT_EQ(m.bytes(), 7u);
  const std::uint64_t values[] = {0x0237, std::uint64_t(std::uint32_t(-1000)), 8};
  EXPECT_EQ(hex(m.pack(values)), "370218FCFFFF08");
  auto back = m.unpack(bytes("370218FCFFFF08"));
  ASSERT_EQ(back.size(), 3u);
  EXPECT_EQ(back[0], 0x0237u);
  EXPECT_EQ(sign_extend(back[1], 32), -1000);
  EXPECT_EQ(back[2], 8u);
  EXPECT_EQ(m.to_string(), "6041:00/16 6064:00/32 6061:00/8");
  EXPECT_THROW(m.unpack(bytes("3702")), std::invalid_argument);
  PdoMapping too_long{{{0x6064, 0, 32}, {0x606C, 0, 32}, {0x6041, 0, 16}}};
  EXPECT_THROW(too_long.check(), std::invalid_argument);
  PdoConfig c;
  c.transmit = true;
  c.number = 2;
  EXPECT_EQ(c.communication_index(), 0x1801);
  EXPECT_EQ(c.mapping_index(), 0x1A01);
  c.transmit = false;
  EXPECT_EQ(c.communication_index(), 0x1401);
  EXPECT_EQ(c.mapping_index(), 0x1601);
}

TEST(Cia402, StatuswordEveryState) {
  using cia402::State;
  struct Case {
    std::uint16_t sw;
    State state;
  };
  const Case cases[] = {
      {0x0000, State::not_ready_to_switch_on}, {0x0010, State::not_ready_to_switch_on},
      {0x0040, State::switch_on_disabled},     {0x0250, State::switch_on_disabled},
      {0x0021, State::ready_to_switch_on},     {0x0231, State::ready_to_switch_on},
      {0x0023, State::switched_on},            {0x0233, State::switched_on},
      {0x0027, State::operation_enabled},      {0x1637, State::operation_enabled},
      {0x0007, State::quick_stop_active},      {0x0017, State::quick_stop_active},
      {0x000F, State::fault_reaction_active},  {0x001F, State::fault_reaction_active},
      {0x0008, State::fault},                  {0x0218, State::fault},
  };
  for (const auto& c : cases)
    EXPECT_EQ(cia402::decode_statusword(c.sw), c.state) << std::hex << c.sw;
  for (auto s : {State::not_ready_to_switch_on, State::switch_on_disabled, State::ready_to_switch_on,
                 State::switched_on, State::operation_enabled, State::quick_stop_active,
                 State::fault_reaction_active, State::fault})
    EXPECT_EQ(cia402::decode_statusword(cia402::statusword_bits(s)), s) << cia402::to_string(s);
  EXPECT_STREQ(cia402::to_string(State::operation_enabled), "operation enabled");
}

TEST(Cia402, ControlwordCommands) {
  using cia402::Command;
  EXPECT_EQ(cia402::decode_controlword(0x06, 0), Command::shutdown);
  EXPECT_EQ(cia402::decode_controlword(0x07, 0), Command::switch_on);
  EXPECT_EQ(cia402::decode_controlword(0x0F, 0), Command::enable_operation);
  EXPECT_EQ(cia402::decode_controlword(0x1F, 0x0F), Command::enable_operation);
  EXPECT_EQ(cia402::decode_controlword(0x00, 0), Command::disable_voltage);
  EXPECT_EQ(cia402::decode_controlword(0x02, 0), Command::quick_stop);
  EXPECT_EQ(cia402::decode_controlword(0x80, 0x00), Command::fault_reset);
  EXPECT_EQ(cia402::decode_controlword(0x80, 0x80), Command::none);  // no new edge
}

TEST(CanopenDescribe, FramesInWords) {
  using wire::frame;
  EXPECT_EQ(describe(frame(0x000, "0103")), "NMT start node 3");
  EXPECT_EQ(describe(frame(0x000, "8100")), "NMT reset node all nodes");
  EXPECT_EQ(describe(frame(0x080, "")), "SYNC");
  EXPECT_EQ(describe(frame(0x703, "00")), "boot-up node 3");
  EXPECT_EQ(describe(frame(0x703, "05")), "heartbeat node 3: operational");
  EXPECT_EQ(describe(frame(0x083, "1023030000000000")), "EMCY node 3: 0x2310 over-current (error register 0x03)");
  EXPECT_EQ(describe(frame(0x603, "4041600000000000")), "SDO request node 3: upload 0x6041:00");
  EXPECT_EQ(describe(frame(0x583, "4B41600037020000")), "SDO response node 3: upload 0x6041:00 = 0x0237 (2 bytes)");
  EXPECT_EQ(describe(frame(0x603, "2B4060000F000000")), "SDO request node 3: download 0x6040:00 = 0x000F (2 bytes)");
  EXPECT_EQ(describe(frame(0x583, "6040600000000000")), "SDO response node 3: download 0x6040:00 done");
  EXPECT_EQ(describe(frame(0x583, "8041600002000106")),
            "SDO response node 3: abort 0x6041:00: attempt to write a read only object (0x06010002)");
  EXPECT_EQ(describe(frame(0x183, "3702")), "TPDO1 node 3: 37 02");
  EXPECT_EQ(describe(frame(0x203, "10270000")), "RPDO1 node 3: 10 27 00 00");
  EXPECT_EQ(describe(frame(0x7E5, "01")), "frame 7E5: 01");
}
