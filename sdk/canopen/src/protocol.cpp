#include <cellvisor/canopen/protocol.hpp>

#include <algorithm>
#include <cstdio>

namespace cellvisor::canopen {

namespace {
std::string hex(std::uint32_t v, int digits) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "0x%0*X", digits, v);
  return buf;
}
void put_index(SdoPayload& p, std::uint16_t index, std::uint8_t sub) {
  p[1] = std::uint8_t(index & 0xFF);
  p[2] = std::uint8_t(index >> 8);
  p[3] = sub;
}
void put_u32(SdoPayload& p, std::size_t at, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) p[at + std::size_t(i)] = std::uint8_t(v >> (8 * i));
}
std::uint32_t get_u32(std::span<const std::uint8_t> b, std::size_t at) {
  return std::uint32_t(b[at]) | std::uint32_t(b[at + 1]) << 8 | std::uint32_t(b[at + 2]) << 16 |
         std::uint32_t(b[at + 3]) << 24;
}
}  // namespace

void check_node(int node, const char* what) {
  if (node < 1 || node > 127)
    throw std::invalid_argument(std::string(what) + " " + std::to_string(node) +
                                " is not a CANopen node id (1..127)");
}

FrameClass classify(const can::Frame& f) {
  FrameClass c;
  if (f.extended || f.error || f.id > 0x7FF) return c;
  const std::uint32_t fn = f.id & 0x780;
  const NodeId node = NodeId(f.id & 0x7F);
  if (f.id == cob::nmt) return {FrameKind::nmt, 0, 0};
  if (f.id == cob::sync) return {FrameKind::sync, 0, 0};
  if (node == 0) return c;
  switch (fn) {
    case 0x080: return {FrameKind::emcy, node, 0};
    case 0x180: return {FrameKind::tpdo, node, 1};
    case 0x280: return {FrameKind::tpdo, node, 2};
    case 0x380: return {FrameKind::tpdo, node, 3};
    case 0x480: return {FrameKind::tpdo, node, 4};
    case 0x200: return {FrameKind::rpdo, node, 1};
    case 0x300: return {FrameKind::rpdo, node, 2};
    case 0x400: return {FrameKind::rpdo, node, 3};
    case 0x500: return {FrameKind::rpdo, node, 4};
    case 0x580: return {FrameKind::sdo_response, node, 0};
    case 0x600: return {FrameKind::sdo_request, node, 0};
    case 0x700: return {FrameKind::heartbeat, node, 0};
    default: return c;
  }
}

const char* to_string(FrameKind k) {
  switch (k) {
    case FrameKind::nmt: return "NMT";
    case FrameKind::sync: return "SYNC";
    case FrameKind::emcy: return "EMCY";
    case FrameKind::tpdo: return "TPDO";
    case FrameKind::rpdo: return "RPDO";
    case FrameKind::sdo_response: return "SDO response";
    case FrameKind::sdo_request: return "SDO request";
    case FrameKind::heartbeat: return "heartbeat";
    case FrameKind::other: return "other";
  }
  return "other";
}

const char* to_string(NmtCommand c) {
  switch (c) {
    case NmtCommand::start: return "start";
    case NmtCommand::stop: return "stop";
    case NmtCommand::enter_preoperational: return "enter pre-operational";
    case NmtCommand::reset_node: return "reset node";
    case NmtCommand::reset_communication: return "reset communication";
  }
  return "unknown NMT command";
}

const char* to_string(NmtState s) {
  switch (s) {
    case NmtState::boot_up: return "boot-up";
    case NmtState::stopped: return "stopped";
    case NmtState::operational: return "operational";
    case NmtState::preoperational: return "pre-operational";
  }
  return "unknown NMT state";
}

can::Frame nmt_frame(NmtCommand cmd, NodeId node) {
  can::Frame f;
  f.id = cob::nmt;
  f.len = 2;
  f.data[0] = std::uint8_t(cmd);
  f.data[1] = node;
  return f;
}

std::optional<NmtMessage> decode_nmt(const can::Frame& f) {
  if (f.id != cob::nmt || f.extended || f.rtr || f.len != 2 || f.data[1] > 127) return std::nullopt;
  switch (f.data[0]) {
    case 0x01: case 0x02: case 0x80: case 0x81: case 0x82:
      return NmtMessage{NmtCommand(f.data[0]), f.data[1]};
    default: return std::nullopt;
  }
}

can::Frame heartbeat_frame(NodeId node, NmtState state) {
  can::Frame f;
  f.id = cob::heartbeat(node);
  f.len = 1;
  f.data[0] = std::uint8_t(state);
  return f;
}

std::optional<NmtState> decode_heartbeat(const can::Frame& f) {
  const auto c = classify(f);
  if (c.kind != FrameKind::heartbeat || f.rtr || f.len != 1) return std::nullopt;
  switch (f.data[0] & 0x7F) {
    case 0x00: case 0x04: case 0x05: case 0x7F: return NmtState(f.data[0] & 0x7F);
    default: return std::nullopt;
  }
}

can::Frame sync_frame(std::optional<std::uint8_t> counter) {
  can::Frame f;
  f.id = cob::sync;
  if (counter) {
    f.len = 1;
    f.data[0] = *counter;
  }
  return f;
}

can::Frame emcy_frame(NodeId node, const Emergency& e) {
  can::Frame f;
  f.id = cob::emcy(node);
  f.len = 8;
  f.data[0] = std::uint8_t(e.code & 0xFF);
  f.data[1] = std::uint8_t(e.code >> 8);
  f.data[2] = e.error_register;
  std::copy(e.manufacturer.begin(), e.manufacturer.end(), f.data.begin() + 3);
  return f;
}

std::optional<Emergency> decode_emcy(const can::Frame& f) {
  if (classify(f).kind != FrameKind::emcy || f.rtr || f.len != 8) return std::nullopt;
  Emergency e;
  e.code = std::uint16_t(f.data[0] | f.data[1] << 8);
  e.error_register = f.data[2];
  std::copy(f.data.begin() + 3, f.data.begin() + 8, e.manufacturer.begin());
  return e;
}

std::string emcy_text(std::uint16_t code) {
  struct Known {
    std::uint16_t code;
    const char* text;
  };
  static constexpr Known known[] = {
      {0x0000, "error reset or no error"},
      {0x1000, "generic error"},
      {0x2000, "current"},
      {0x2100, "current, device input side"},
      {0x2200, "current inside the device"},
      {0x2300, "current, device output side"},
      {0x2310, "over-current"},
      {0x2320, "short circuit"},
      {0x3000, "voltage"},
      {0x3100, "mains voltage"},
      {0x3210, "DC link over-voltage"},
      {0x3220, "DC link under-voltage"},
      {0x4000, "temperature"},
      {0x4210, "excess temperature of the device"},
      {0x5000, "device hardware"},
      {0x6000, "device software"},
      {0x6100, "internal software"},
      {0x6300, "data set"},
      {0x7000, "additional modules"},
      {0x7300, "sensor"},
      {0x8000, "monitoring"},
      {0x8100, "communication"},
      {0x8110, "CAN overrun (objects lost)"},
      {0x8120, "CAN in error passive mode"},
      {0x8130, "life guard or heartbeat error"},
      {0x8140, "recovered from bus off"},
      {0x8150, "CAN-ID collision"},
      {0x8200, "protocol error"},
      {0x8210, "PDO not processed due to length error"},
      {0x8220, "PDO length exceeded"},
      {0x8240, "unexpected SYNC data length"},
      {0x8250, "RPDO timeout"},
      {0x8611, "following error"},
      {0x8612, "reference limit"},
      {0x9000, "external error"},
      {0xF000, "additional functions"},
      {0xFF00, "device specific"},
  };
  for (const auto& k : known)
    if (k.code == code) return k.text;
  const char* cls = "unknown error class";
  if ((code & 0xFF00) == 0xFF00) cls = "device specific";
  else switch (code >> 12) {
    case 0x1: cls = "generic error"; break;
    case 0x2: cls = "current"; break;
    case 0x3: cls = "voltage"; break;
    case 0x4: cls = "temperature"; break;
    case 0x5: cls = "device hardware"; break;
    case 0x6: cls = "device software"; break;
    case 0x7: cls = "additional modules"; break;
    case 0x8: cls = "monitoring"; break;
    case 0x9: cls = "external error"; break;
    case 0xF: cls = "additional functions"; break;
    default: break;
  }
  return std::string(cls) + " (" + hex(code, 4) + ")";
}

std::string abort_text(std::uint32_t code) {
  struct Known {
    std::uint32_t code;
    const char* text;
  };
  static constexpr Known known[] = {
      {0x05030000, "toggle bit not alternated"},
      {0x05040000, "SDO protocol timed out"},
      {0x05040001, "client/server command specifier not valid or unknown"},
      {0x05040002, "invalid block size"},
      {0x05040003, "invalid sequence number"},
      {0x05040004, "CRC error"},
      {0x05040005, "out of memory"},
      {0x06010000, "unsupported access to an object"},
      {0x06010001, "attempt to read a write only object"},
      {0x06010002, "attempt to write a read only object"},
      {0x06020000, "object does not exist in the object dictionary"},
      {0x06040041, "object cannot be mapped to the PDO"},
      {0x06040042, "the number and length of the objects to be mapped would exceed PDO length"},
      {0x06040043, "general parameter incompatibility"},
      {0x06040047, "general internal incompatibility in the device"},
      {0x06060000, "access failed due to a hardware error"},
      {0x06070010, "data type does not match, length of service parameter does not match"},
      {0x06070012, "data type does not match, length of service parameter too high"},
      {0x06070013, "data type does not match, length of service parameter too low"},
      {0x06090011, "sub-index does not exist"},
      {0x06090030, "invalid value for parameter"},
      {0x06090031, "value of parameter written too high"},
      {0x06090032, "value of parameter written too low"},
      {0x06090036, "maximum value is less than minimum value"},
      {0x060A0023, "resource not available: SDO connection"},
      {0x08000000, "general error"},
      {0x08000020, "data cannot be transferred or stored to the application"},
      {0x08000021, "data cannot be transferred or stored to the application because of local control"},
      {0x08000022, "data cannot be transferred or stored to the application because of the present device state"},
      {0x08000023, "object dictionary dynamic generation fails or no object dictionary is present"},
      {0x08000024, "no data available"},
  };
  for (const auto& k : known)
    if (k.code == code) return std::string(k.text) + " (" + hex(code, 8) + ")";
  return "unknown abort code (" + hex(code, 8) + ")";
}

SdoPayload sdo_abort(std::uint16_t index, std::uint8_t sub, std::uint32_t code) {
  SdoPayload p{};
  p[0] = 0x80;
  put_index(p, index, sub);
  put_u32(p, 4, code);
  return p;
}

SdoPayload sdo_upload_request(std::uint16_t index, std::uint8_t sub) {
  SdoPayload p{};
  p[0] = 0x40;
  put_index(p, index, sub);
  return p;
}

SdoPayload sdo_download_initiate(std::uint16_t index, std::uint8_t sub, std::span<const std::uint8_t> data) {
  SdoPayload p{};
  put_index(p, index, sub);
  if (!data.empty() && data.size() <= 4) {
    p[0] = std::uint8_t(0x23 | ((4 - data.size()) << 2));
    std::copy(data.begin(), data.end(), p.begin() + 4);
  } else {
    p[0] = 0x21;
    put_u32(p, 4, std::uint32_t(data.size()));
  }
  return p;
}

can::Frame sdo_frame(std::uint32_t cob_id, const SdoPayload& p) {
  can::Frame f;
  f.id = cob_id;
  f.len = 8;
  std::copy(p.begin(), p.end(), f.data.begin());
  return f;
}

std::vector<std::uint8_t> le_bytes(std::uint64_t value, std::size_t size) {
  std::vector<std::uint8_t> out(size);
  for (std::size_t i = 0; i < size && i < 8; ++i) out[i] = std::uint8_t(value >> (8 * i));
  return out;
}

std::uint64_t from_le(std::span<const std::uint8_t> bytes) {
  std::uint64_t v = 0;
  for (std::size_t i = 0; i < bytes.size() && i < 8; ++i) v |= std::uint64_t(bytes[i]) << (8 * i);
  return v;
}

std::int64_t sign_extend(std::uint64_t raw, unsigned bits) {
  if (bits == 0 || bits >= 64) return std::int64_t(raw);
  const std::uint64_t mask = (std::uint64_t(1) << bits) - 1;
  raw &= mask;
  const std::uint64_t sign = std::uint64_t(1) << (bits - 1);
  return std::int64_t((raw ^ sign) - sign);
}

// ---- SdoClientTransfer ----

SdoClientTransfer SdoClientTransfer::upload(std::uint16_t index, std::uint8_t sub) {
  return SdoClientTransfer(Kind::upload, index, sub);
}

SdoClientTransfer SdoClientTransfer::download(std::uint16_t index, std::uint8_t sub,
                                              std::vector<std::uint8_t> data) {
  SdoClientTransfer t(Kind::download, index, sub);
  t.data_ = std::move(data);
  return t;
}

SdoPayload SdoClientTransfer::start() {
  if (kind_ == Kind::upload) return sdo_upload_request(index_, sub_);
  segmented_ = data_.empty() || data_.size() > 4;
  return sdo_download_initiate(index_, sub_, data_);
}

SdoClientTransfer::Action SdoClientTransfer::fail_local(std::uint32_t code, std::string reason) {
  finished_ = true;
  Action a;
  a.step = Step::failed;
  a.send_abort = true;
  a.frame = sdo_abort(index_, sub_, code);
  a.abort = code;
  a.reason = std::move(reason);
  return a;
}

SdoPayload SdoClientTransfer::next_download_segment() {
  SdoPayload p{};
  const std::size_t n = std::min<std::size_t>(7, data_.size() - offset_);
  const bool last = offset_ + n >= data_.size();
  p[0] = std::uint8_t((toggle_ ? 0x10 : 0x00) | ((7 - n) << 1) | (last ? 1 : 0));
  std::copy(data_.begin() + std::ptrdiff_t(offset_), data_.begin() + std::ptrdiff_t(offset_ + n), p.begin() + 1);
  offset_ += n;
  return p;
}

SdoClientTransfer::Action SdoClientTransfer::on_response(std::span<const std::uint8_t> r) {
  if (finished_) return fail_local(abort_code::bad_command, "response after the transfer ended");
  if (r.size() < 8) return fail_local(abort_code::bad_command, "SDO response shorter than 8 bytes");
  const std::uint8_t cmd = r[0];
  const std::uint8_t scs = cmd >> 5;
  const auto same_object = [&] {
    return std::uint16_t(r[1] | r[2] << 8) == index_ && r[3] == sub_;
  };
  if (scs == 4) {  // abort from the server
    finished_ = true;
    Action a;
    a.step = Step::failed;
    a.abort = get_u32(r, 4);
    a.reason = abort_text(a.abort);
    return a;
  }
  if (kind_ == Kind::upload) {
    if (!initiated_) {
      if (scs != 2) return fail_local(abort_code::bad_command, "unexpected response to upload request");
      if (!same_object()) return fail_local(abort_code::bad_command, "upload response names another object");
      initiated_ = true;
      const bool expedited = cmd & 0x02;
      const bool sized = cmd & 0x01;
      if (expedited) {
        const std::size_t n = sized ? 4 - ((cmd >> 2) & 0x03) : 4;
        data_.assign(r.begin() + 4, r.begin() + 4 + std::ptrdiff_t(n));
        finished_ = true;
        return Action{Step::done, {}, false, 0, {}};
      }
      if (sized) announced_size_ = get_u32(r, 4);
      segmented_ = true;
      SdoPayload p{};
      p[0] = 0x60;
      return Action{Step::send, p, false, 0, {}};
    }
    if (scs != 0) return fail_local(abort_code::bad_command, "unexpected response to upload segment request");
    const bool t = cmd & 0x10;
    if (t != toggle_) return fail_local(abort_code::toggle, "toggle bit not alternated in upload segment");
    const std::size_t n = 7 - ((cmd >> 1) & 0x07);
    data_.insert(data_.end(), r.begin() + 1, r.begin() + 1 + std::ptrdiff_t(n));
    if (announced_size_ && data_.size() > *announced_size_)
      return fail_local(abort_code::too_long, "upload longer than the size announced");
    if (cmd & 0x01) {
      if (announced_size_ && data_.size() != *announced_size_)
        return fail_local(abort_code::length_mismatch, "upload shorter than the size announced");
      finished_ = true;
      return Action{Step::done, {}, false, 0, {}};
    }
    if (data_.size() > (1u << 20)) return fail_local(abort_code::out_of_memory, "upload larger than 1 MiB");
    toggle_ = !toggle_;
    SdoPayload p{};
    p[0] = std::uint8_t(0x60 | (toggle_ ? 0x10 : 0));
    return Action{Step::send, p, false, 0, {}};
  }
  // download
  if (!initiated_) {
    if (scs != 3) return fail_local(abort_code::bad_command, "unexpected response to download request");
    if (!same_object()) return fail_local(abort_code::bad_command, "download response names another object");
    initiated_ = true;
    if (!segmented_) {
      finished_ = true;
      return Action{Step::done, {}, false, 0, {}};
    }
    return Action{Step::send, next_download_segment(), false, 0, {}};
  }
  if (scs != 1) return fail_local(abort_code::bad_command, "unexpected response to download segment");
  if (bool(cmd & 0x10) != toggle_) return fail_local(abort_code::toggle, "toggle bit not alternated in download acknowledge");
  if (offset_ >= data_.size()) {
    finished_ = true;
    return Action{Step::done, {}, false, 0, {}};
  }
  toggle_ = !toggle_;
  return Action{Step::send, next_download_segment(), false, 0, {}};
}

}  // namespace cellvisor::canopen

namespace cellvisor::canopen {

namespace {
std::string obj_text(std::span<const std::uint8_t> d) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "0x%04X:%02X", unsigned(d[1] | d[2] << 8), unsigned(d[3]));
  return buf;
}
std::string bytes_text(std::span<const std::uint8_t> d) {
  std::string s;
  char buf[4];
  for (auto b : d) {
    std::snprintf(buf, sizeof buf, "%s%02X", s.empty() ? "" : " ", b);
    s += buf;
  }
  return s.empty() ? "(no data)" : s;
}
std::string value_text(std::span<const std::uint8_t> d) {
  char buf[24];
  std::snprintf(buf, sizeof buf, "0x%0*llX", int(d.size() * 2), static_cast<unsigned long long>(from_le(d)));
  return std::string(buf) + " (" + std::to_string(d.size()) + (d.size() == 1 ? " byte)" : " bytes)");
}
std::string sdo_text(const can::Frame& f, bool request) {
  if (f.len != 8) return "malformed SDO (" + std::to_string(f.len) + " bytes)";
  std::span<const std::uint8_t> d(f.data.data(), 8);
  const std::uint8_t cmd = d[0];
  const int cs = cmd >> 5;
  if (cs == 4) return "abort " + obj_text(d) + ": " + abort_text(std::uint32_t(from_le(d.subspan(4, 4))));
  const bool e = cmd & 2, sz = cmd & 1;
  const std::size_t n_exp = sz ? 4 - ((cmd >> 2) & 3) : 4;
  const std::size_t n_seg = 7 - ((cmd >> 1) & 7);
  const std::string toggle = (cmd & 0x10) ? " toggle 1" : " toggle 0";
  if (request) {
    switch (cs) {
      case 0: return "download segment" + toggle + ": " + bytes_text(d.subspan(1, n_seg)) + ((cmd & 1) ? " (last)" : "");
      case 1:
        if (e) return "download " + obj_text(d) + " = " + value_text(d.subspan(4, n_exp));
        return "download " + obj_text(d) + " segmented, " + std::to_string(from_le(d.subspan(4, 4))) + " bytes";
      case 2: return "upload " + obj_text(d);
      case 3: return "upload segment" + toggle;
      default: return "SDO command " + std::to_string(cs) + " (block transfer, not supported)";
    }
  }
  switch (cs) {
    case 0: return "upload segment" + toggle + ": " + bytes_text(d.subspan(1, n_seg)) + ((cmd & 1) ? " (last)" : "");
    case 1: return "download segment acknowledged" + toggle;
    case 2:
      if (e) return "upload " + obj_text(d) + " = " + value_text(d.subspan(4, n_exp));
      return "upload " + obj_text(d) + " segmented, " + std::to_string(from_le(d.subspan(4, 4))) + " bytes";
    case 3: return "download " + obj_text(d) + " done";
    default: return "SDO command " + std::to_string(cs);
  }
}
}  // namespace

std::string describe(const can::Frame& f) {
  if (f.error) return "error frame";
  const auto c = classify(f);
  const std::string node = "node " + std::to_string(c.node);
  std::span<const std::uint8_t> d(f.data.data(), f.len);
  switch (c.kind) {
    case FrameKind::nmt: {
      auto m = decode_nmt(f);
      if (!m) return "NMT malformed: " + bytes_text(d);
      return std::string("NMT ") + to_string(m->command) + (m->node ? " node " + std::to_string(m->node) : " all nodes");
    }
    case FrameKind::sync: return f.len ? "SYNC counter " + std::to_string(f.data[0]) : "SYNC";
    case FrameKind::emcy: {
      auto e = decode_emcy(f);
      if (!e) return "EMCY " + node + ": malformed: " + bytes_text(d);
      char buf[64];
      std::snprintf(buf, sizeof buf, "0x%04X ", e->code);
      char reg[32];
      std::snprintf(reg, sizeof reg, " (error register 0x%02X)", e->error_register);
      return "EMCY " + node + ": " + buf + emcy_text(e->code) + reg;
    }
    case FrameKind::tpdo: return "TPDO" + std::to_string(c.pdo) + " " + node + ": " + bytes_text(d);
    case FrameKind::rpdo: return "RPDO" + std::to_string(c.pdo) + " " + node + ": " + bytes_text(d);
    case FrameKind::sdo_request: return "SDO request " + node + ": " + sdo_text(f, true);
    case FrameKind::sdo_response: return "SDO response " + node + ": " + sdo_text(f, false);
    case FrameKind::heartbeat: {
      auto s = decode_heartbeat(f);
      if (!s) return "heartbeat " + node + ": malformed: " + bytes_text(d);
      if (*s == NmtState::boot_up) return "boot-up " + node;
      return "heartbeat " + node + ": " + to_string(*s);
    }
    case FrameKind::other: break;
  }
  char buf[16];
  std::snprintf(buf, sizeof buf, f.extended ? "%08X" : "%03X", f.id);
  return std::string("frame ") + buf + ": " + bytes_text(d);
}

}  // namespace cellvisor::canopen
