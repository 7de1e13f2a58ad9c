#include <algorithm>
#include <cellvisor/can/bus.hpp>
#include <string>

namespace cellvisor::can {
namespace {

constexpr std::uint32_t kErrorFlag = 0x20000000U;  // CAN_ERR_FLAG as candump prints it
constexpr std::uint32_t kExtendedMask = 0x1FFFFFFFU;
constexpr std::uint32_t kStandardMask = 0x7FFU;
constexpr char kHex[] = "0123456789ABCDEF";

int hex_value(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

bool valid_fd_length(std::size_t n) {
  return n <= 8 || n == 12 || n == 16 || n == 20 || n == 24 || n == 32 || n == 48 || n == 64;
}

[[noreturn]] void fail(std::string_view text, std::size_t column, const std::string& why) {
  std::string shown(text.substr(0, 80));
  throw std::invalid_argument("CAN frame \"" + shown + "\": " + why + " (column " +
                              std::to_string(column + 1) + ")");
}

// Appends the bits of value, most significant first, as the wire sends them.
void push_bits(std::vector<bool>& bits, std::uint32_t value, int count) {
  for (int i = count - 1; i >= 0; --i) bits.push_back(((value >> i) & 1U) != 0);
}

std::uint32_t crc15(const std::vector<bool>& bits) {
  std::uint32_t crc = 0;
  for (bool b : bits) {
    const bool top = ((crc >> 14) & 1U) != 0;
    crc = (crc << 1) & 0x7FFFU;
    if (b != top) crc ^= 0x4599U;
  }
  return crc;
}

std::uint32_t count_stuff_bits(const std::vector<bool>& bits) {
  if (bits.empty()) return 0;
  std::uint32_t stuffed = 0;
  bool last = bits[0];
  int run = 1;
  for (std::size_t i = 1; i < bits.size(); ++i) {
    if (bits[i] == last) {
      ++run;
    } else {
      last = bits[i];
      run = 1;
    }
    if (run == 5) {
      // The stuff bit is the complement and starts the next run itself.
      ++stuffed;
      last = !last;
      run = 1;
    }
  }
  return stuffed;
}

}  // namespace

bool operator==(const Frame& a, const Frame& b) {
  if (a.id != b.id || a.extended != b.extended || a.rtr != b.rtr || a.error != b.error ||
      a.fd != b.fd || a.len != b.len)
    return false;
  if (a.rtr) return true;  // a remote frame carries no data, only its length code
  const std::size_t n = std::min<std::size_t>(a.len, a.data.size());
  return std::equal(a.data.begin(), a.data.begin() + static_cast<std::ptrdiff_t>(n), b.data.begin());
}

std::string to_string(const Frame& f) {
  std::string out;
  out.reserve(16 + 2 * std::size_t{f.len});
  auto put_hex = [&out](std::uint32_t v, int digits) {
    for (int i = digits - 1; i >= 0; --i) out.push_back(kHex[(v >> (4 * i)) & 0xFU]);
  };
  if (f.error)
    put_hex((f.id & kExtendedMask) | kErrorFlag, 8);
  else if (f.extended)
    put_hex(f.id & kExtendedMask, 8);
  else
    put_hex(f.id & kStandardMask, 3);
  out.push_back('#');
  if (f.fd) {
    out.push_back('#');
    out.push_back('0');  // flags (BRS, ESI) are not modelled
  } else if (f.rtr) {
    out.push_back('R');
    if (f.len > 0 && f.len <= 8) out.push_back(kHex[f.len]);
    return out;
  }
  const std::size_t n = std::min<std::size_t>(f.len, f.data.size());
  for (std::size_t i = 0; i < n; ++i) put_hex(f.data[i], 2);
  return out;
}

Frame parse_frame(std::string_view text) {
  Frame f;
  const auto hash = text.find('#');
  if (hash == std::string_view::npos) fail(text, text.size(), "no '#' between identifier and data");
  const auto id_text = text.substr(0, hash);
  if (id_text.size() != 3 && id_text.size() != 8)
    fail(text, 0, "identifier must have 3 (11-bit) or 8 (29-bit) hex digits, not " +
                      std::to_string(id_text.size()));
  std::uint32_t id = 0;
  for (std::size_t i = 0; i < id_text.size(); ++i) {
    const int v = hex_value(id_text[i]);
    if (v < 0) fail(text, i, std::string("'") + id_text[i] + "' is not a hex digit");
    id = (id << 4) | static_cast<std::uint32_t>(v);
  }
  if (id_text.size() == 3) {
    if (id > kStandardMask) fail(text, 0, "11-bit identifier above 7FF");
    f.id = id;
  } else if ((id & kErrorFlag) != 0) {
    if ((id & 0xC0000000U) != 0) fail(text, 0, "error frame identifier with EFF/RTR flags");
    f.error = true;
    f.id = id & kExtendedMask;
  } else {
    if (id > kExtendedMask) fail(text, 0, "29-bit identifier above 1FFFFFFF");
    f.extended = true;
    f.id = id;
  }

  std::size_t pos = hash + 1;
  if (pos < text.size() && text[pos] == '#') {
    if (f.error) fail(text, pos, "an error frame cannot be CAN FD");
    f.fd = true;
    ++pos;
    if (pos >= text.size() || hex_value(text[pos]) < 0) fail(text, pos, "CAN FD flags digit missing");
    ++pos;
  } else if (pos < text.size() && (text[pos] == 'R' || text[pos] == 'r')) {
    if (f.error) fail(text, pos, "an error frame cannot be a remote frame");
    f.rtr = true;
    ++pos;
    if (pos < text.size()) {
      const int v = hex_value(text[pos]);
      if (v < 0 || v > 8 || pos + 1 != text.size()) fail(text, pos, "remote frame length must be one digit 0-8");
      f.len = static_cast<std::uint8_t>(v);
    }
    return f;
  }

  const std::size_t max_len = f.fd ? 64 : 8;
  std::size_t n = 0;
  while (pos < text.size()) {
    if (text[pos] == '.') {
      ++pos;
      continue;
    }
    if (pos + 1 >= text.size()) fail(text, pos, "odd number of hex digits in the data");
    const int hi = hex_value(text[pos]);
    const int lo = hex_value(text[pos + 1]);
    if (hi < 0) fail(text, pos, std::string("'") + text[pos] + "' is not a hex digit");
    if (lo < 0) fail(text, pos + 1, std::string("'") + text[pos + 1] + "' is not a hex digit");
    if (n >= max_len) fail(text, pos, "more than " + std::to_string(max_len) + " data bytes");
    f.data[n++] = static_cast<std::uint8_t>((hi << 4) | lo);
    pos += 2;
  }
  if (f.fd && !valid_fd_length(n))
    fail(text, text.size(), "CAN FD length " + std::to_string(n) + " is not one of 0-8,12,16,20,24,32,48,64");
  f.len = static_cast<std::uint8_t>(n);
  return f;
}

Frame make_frame(std::uint32_t id, std::initializer_list<std::uint8_t> data, bool extended) {
  if (data.size() > 8) throw std::invalid_argument("CAN frame: " + std::to_string(data.size()) + " data bytes, at most 8");
  if (id > (extended ? kExtendedMask : kStandardMask))
    throw std::invalid_argument("CAN frame: identifier " + std::to_string(id) + " out of range");
  Frame f;
  f.id = id;
  f.extended = extended;
  f.len = static_cast<std::uint8_t>(data.size());
  std::copy(data.begin(), data.end(), f.data.begin());
  return f;
}

std::uint32_t frame_bits(const Frame& f, BitStuffing stuffing) {
  constexpr std::uint32_t kTail = 1 + 1 + 1 + 7 + 3;  // CRC delimiter, ACK slot and delimiter, EOF, IFS
  if (f.error) return 14 + 3;
  if (f.fd) {
    // SOF, arbitration, control (with FDF, BRS, ESI and the 4-bit DLC), data, stuff count,
    // CRC-17/21 with its fixed stuff bits, then the tail.
    const std::uint32_t n = f.len;
    const std::uint32_t header = f.extended ? 1 + 29 + 2 + 1 + 4 + 3 : 1 + 11 + 1 + 4 + 3;
    const std::uint32_t crc = n <= 16 ? 17 : 21;
    const std::uint32_t stuffable = header + 8 * n;
    const std::uint32_t dynamic = stuffing == BitStuffing::none ? 0 : (stuffable - 1) / 4;
    const std::uint32_t fixed = stuffing == BitStuffing::none ? 0 : (crc + 4 + 3) / 4;
    return stuffable + dynamic + 4 + crc + fixed + kTail;
  }
  const std::uint32_t data_bytes = f.rtr ? 0 : std::min<std::uint32_t>(f.len, 8);
  const std::uint32_t dlc = std::min<std::uint32_t>(f.len, 15);
  std::vector<bool> bits;
  bits.reserve(160);
  bits.push_back(false);  // SOF
  if (f.extended) {
    push_bits(bits, (f.id >> 18) & 0x7FFU, 11);
    bits.push_back(true);  // SRR
    bits.push_back(true);  // IDE
    push_bits(bits, f.id & 0x3FFFFU, 18);
    bits.push_back(f.rtr);
    bits.push_back(false);  // r1
    bits.push_back(false);  // r0
  } else {
    push_bits(bits, f.id & kStandardMask, 11);
    bits.push_back(f.rtr);
    bits.push_back(false);  // IDE
    bits.push_back(false);  // r0
  }
  push_bits(bits, dlc, 4);
  for (std::uint32_t i = 0; i < data_bytes; ++i) push_bits(bits, f.data[i], 8);
  push_bits(bits, crc15(bits), 15);
  const auto stuffable = static_cast<std::uint32_t>(bits.size());
  std::uint32_t stuff = 0;
  switch (stuffing) {
    case BitStuffing::exact: stuff = count_stuff_bits(bits); break;
    case BitStuffing::worst_case: stuff = (stuffable - 1) / 4; break;
    case BitStuffing::none: stuff = 0; break;
  }
  return stuffable + stuff + kTail;
}

bool passes(const std::vector<Filter>& filters, const Frame& f) {
  if (filters.empty() || f.error) return true;
  for (const auto& flt : filters) {
    const bool match = ((f.id & flt.mask) == (flt.id & flt.mask)) && f.extended == flt.extended;
    if (match != flt.invert) return true;
  }
  return false;
}

const char* to_string(BusState s) {
  switch (s) {
    case BusState::active: return "active";
    case BusState::error_warning: return "error-warning";
    case BusState::error_passive: return "error-passive";
    case BusState::bus_off: return "bus-off";
    case BusState::disconnected: return "disconnected";
  }
  return "unknown";
}

}  // namespace cellvisor::can
