// CANopen (CiA 301) on the wire: identifiers, NMT, heartbeat, SYNC, EMCY and SDO frames, and the
// texts of abort and emergency codes. Pure functions of bytes, so every encoder and decoder can
// be checked against frames as they appear on a bus.
#pragma once

#include <array>
#include <cellvisor/can/bus.hpp>
#include <cstdint>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

namespace cellvisor::canopen {

using NodeId = std::uint8_t;  // 1..127; 0 addresses every node in NMT

// Throws std::invalid_argument unless 1 <= node <= 127.
void check_node(int node, const char* what = "node");

namespace cob {
inline constexpr std::uint32_t nmt = 0x000;
inline constexpr std::uint32_t sync = 0x080;
inline constexpr std::uint32_t emcy(NodeId n) { return 0x080u + n; }
// n is 1..4
inline constexpr std::uint32_t tpdo(int n, NodeId node) { return 0x080u + 0x100u * unsigned(n) + node; }
inline constexpr std::uint32_t rpdo(int n, NodeId node) { return 0x100u + 0x100u * unsigned(n) + node; }
inline constexpr std::uint32_t sdo_tx(NodeId n) { return 0x580u + n; }  // server -> client
inline constexpr std::uint32_t sdo_rx(NodeId n) { return 0x600u + n; }  // client -> server
inline constexpr std::uint32_t heartbeat(NodeId n) { return 0x700u + n; }
}  // namespace cob

// What a frame is by its identifier under the predefined connection set.
enum class FrameKind { nmt, sync, emcy, tpdo, rpdo, sdo_response, sdo_request, heartbeat, other };
struct FrameClass {
  FrameKind kind = FrameKind::other;
  NodeId node = 0;
  int pdo = 0;  // 1..4 for PDOs
};
FrameClass classify(const can::Frame& f);
const char* to_string(FrameKind k);
// One frame in words, as a CANopen trace shows it: "SDO request node 3: upload 0x6041:00",
// "EMCY node 2: 0x2310 over-current (error register 0x03)", "heartbeat node 4: operational".
std::string describe(const can::Frame& f);

// ---- NMT and heartbeat ----
enum class NmtCommand : std::uint8_t {
  start = 0x01,
  stop = 0x02,
  enter_preoperational = 0x80,
  reset_node = 0x81,
  reset_communication = 0x82,
};
enum class NmtState : std::uint8_t { boot_up = 0x00, stopped = 0x04, operational = 0x05, preoperational = 0x7F };
const char* to_string(NmtCommand c);
const char* to_string(NmtState s);

can::Frame nmt_frame(NmtCommand cmd, NodeId node);
struct NmtMessage {
  NmtCommand command;
  NodeId node;
};
std::optional<NmtMessage> decode_nmt(const can::Frame& f);

can::Frame heartbeat_frame(NodeId node, NmtState state);
std::optional<NmtState> decode_heartbeat(const can::Frame& f);

// Consumer heartbeat time entry of 0x1016: (node << 16) | ms.
inline constexpr std::uint32_t heartbeat_consumer_entry(NodeId node, std::uint16_t ms) {
  return (std::uint32_t(node) << 16) | ms;
}

// ---- SYNC ----
can::Frame sync_frame(std::optional<std::uint8_t> counter = std::nullopt);

// ---- EMCY ----
struct Emergency {
  std::uint16_t code = 0;
  std::uint8_t error_register = 0;
  std::array<std::uint8_t, 5> manufacturer{};
};
can::Frame emcy_frame(NodeId node, const Emergency& e);
std::optional<Emergency> decode_emcy(const can::Frame& f);
// "over-current" for 0x2310, the class of the code ("current") when the exact code is unknown.
std::string emcy_text(std::uint16_t code);

// ---- SDO ----
namespace abort_code {
inline constexpr std::uint32_t toggle = 0x05030000;
inline constexpr std::uint32_t timeout = 0x05040000;
inline constexpr std::uint32_t bad_command = 0x05040001;
inline constexpr std::uint32_t out_of_memory = 0x05040005;
inline constexpr std::uint32_t unsupported_access = 0x06010000;
inline constexpr std::uint32_t write_only = 0x06010001;
inline constexpr std::uint32_t read_only = 0x06010002;
inline constexpr std::uint32_t no_object = 0x06020000;
inline constexpr std::uint32_t not_mappable = 0x06040041;
inline constexpr std::uint32_t pdo_too_long = 0x06040042;
inline constexpr std::uint32_t incompatible = 0x06040043;
inline constexpr std::uint32_t hardware_error = 0x06060000;
inline constexpr std::uint32_t length_mismatch = 0x06070010;
inline constexpr std::uint32_t too_long = 0x06070012;
inline constexpr std::uint32_t too_short = 0x06070013;
inline constexpr std::uint32_t no_subindex = 0x06090011;
inline constexpr std::uint32_t invalid_value = 0x06090030;
inline constexpr std::uint32_t value_too_high = 0x06090031;
inline constexpr std::uint32_t value_too_low = 0x06090032;
inline constexpr std::uint32_t general = 0x08000000;
inline constexpr std::uint32_t cannot_transfer = 0x08000020;
inline constexpr std::uint32_t local_control = 0x08000021;
inline constexpr std::uint32_t device_state = 0x08000022;
}  // namespace abort_code
// "object does not exist in the object dictionary (0x06020000)"
std::string abort_text(std::uint32_t code);

using SdoPayload = std::array<std::uint8_t, 8>;

SdoPayload sdo_abort(std::uint16_t index, std::uint8_t sub, std::uint32_t code);
// Client requests that open a transfer.
SdoPayload sdo_upload_request(std::uint16_t index, std::uint8_t sub);
// 1..4 bytes: expedited; more: initiates a segmented download announcing the size.
SdoPayload sdo_download_initiate(std::uint16_t index, std::uint8_t sub, std::span<const std::uint8_t> data);

can::Frame sdo_frame(std::uint32_t cob_id, const SdoPayload& p);

// Little-endian value helpers for object values.
std::vector<std::uint8_t> le_bytes(std::uint64_t value, std::size_t size);
std::uint64_t from_le(std::span<const std::uint8_t> bytes);
std::int64_t sign_extend(std::uint64_t raw, unsigned bits);

// The client side of one SDO transfer, as a pure state machine: feed it the server's responses,
// it says what to send next. One object per transfer; the async SdoClient adds timing.
class SdoClientTransfer {
 public:
  enum class Kind { upload, download };
  enum class Step { send, done, failed };
  struct Action {
    Step step = Step::send;
    SdoPayload frame{};          // for send, and for failed when an abort must go out
    bool send_abort = false;     // failed: the client aborts the transfer (frame holds it)
    std::uint32_t abort = 0;     // failed: the abort code (sent or received)
    std::string reason;          // failed: in words
  };

  static SdoClientTransfer upload(std::uint16_t index, std::uint8_t sub);
  static SdoClientTransfer download(std::uint16_t index, std::uint8_t sub, std::vector<std::uint8_t> data);

  // The first request.
  SdoPayload start();
  // A response from the server (8 bytes; fewer are a protocol error).
  Action on_response(std::span<const std::uint8_t> response);
  // The local timeout: the abort to send.
  SdoPayload timeout_abort() const { return sdo_abort(index_, sub_, abort_code::timeout); }

  Kind kind() const { return kind_; }
  std::uint16_t index() const { return index_; }
  std::uint8_t sub() const { return sub_; }
  const std::vector<std::uint8_t>& data() const { return data_; }  // uploaded bytes

 private:
  SdoClientTransfer(Kind k, std::uint16_t index, std::uint8_t sub) : kind_(k), index_(index), sub_(sub) {}
  Action fail_local(std::uint32_t code, std::string reason);
  SdoPayload next_download_segment();

  Kind kind_;
  std::uint16_t index_;
  std::uint8_t sub_;
  std::vector<std::uint8_t> data_;
  std::size_t offset_ = 0;
  bool toggle_ = false;
  bool segmented_ = false;
  bool initiated_ = false;
  std::optional<std::size_t> announced_size_;
  bool finished_ = false;
};

}  // namespace cellvisor::canopen
