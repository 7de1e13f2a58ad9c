#include <cellvisor/can/socketcand.hpp>
#include <cstdio>

namespace cellvisor::can::socketcand {
namespace {

bool is_space(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\n'; }

int hex_value(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

std::string shown(const Element& e) {
  std::string s = "< " + e.verb;
  for (const auto& a : e.args) s += ' ' + a;
  s += " >";
  return s.size() > 120 ? s.substr(0, 120) + "..." : s;
}

[[noreturn]] void fail(const Element& e, const std::string& why) {
  throw ProtocolError("socketcand element \"" + shown(e) + "\": " + why);
}

void parse_id(const Element& e, const std::string& text, Frame& f) {
  // socketcand writes 3 or 8 digits; python-can writes no leading zeros, so an identifier of
  // 4 to 8 digits can only be a 29-bit one.
  if (text.empty() || text.size() > 8)
    fail(e, "identifier \"" + text + "\" must have 1 to 3 (11-bit) or 4 to 8 (29-bit) hex digits");
  std::uint32_t id = 0;
  for (char c : text) {
    const int v = hex_value(c);
    if (v < 0) fail(e, "identifier \"" + text + "\" is not hex");
    id = (id << 4) | static_cast<std::uint32_t>(v);
  }
  f.extended = text.size() > 3;
  if (f.extended ? id > 0x1FFFFFFFU : id > 0x7FFU) fail(e, "identifier \"" + text + "\" out of range");
  f.id = id;
}

}  // namespace

void ElementReader::feed(std::string_view bytes) {
  for (char c : bytes) {
    if (!inside_) {
      if (is_space(c)) continue;
      if (c != '<') {
        reset();
        throw ProtocolError(std::string("socketcand stream: '") + (c >= 32 && c < 127 ? std::string(1, c) : "\\x" + std::to_string(static_cast<unsigned char>(c))) +
                            "' outside an element (expected '<')");
      }
      inside_ = true;
      current_.clear();
      continue;
    }
    if (c == '>') {
      std::size_t a = 0;
      std::size_t b = current_.size();
      while (a < b && is_space(current_[a])) ++a;
      while (b > a && is_space(current_[b - 1])) --b;
      ready_.push_back(current_.substr(a, b - a));
      inside_ = false;
      current_.clear();
      continue;
    }
    if (c == '<') {
      reset();
      throw ProtocolError("socketcand stream: '<' inside an element");
    }
    if (current_.size() >= max_) {
      reset();
      throw ProtocolError("socketcand stream: element longer than " + std::to_string(max_) + " bytes");
    }
    current_.push_back(c);
  }
}

std::optional<std::string> ElementReader::next() {
  if (ready_.empty()) return std::nullopt;
  std::string s = std::move(ready_.front());
  ready_.pop_front();
  return s;
}

void ElementReader::reset() {
  inside_ = false;
  current_.clear();
  ready_.clear();
}

Element split(std::string_view inside) {
  Element e;
  std::size_t i = 0;
  bool first = true;
  while (i < inside.size()) {
    while (i < inside.size() && is_space(inside[i])) ++i;
    if (i >= inside.size()) break;
    std::size_t j = i;
    while (j < inside.size() && !is_space(inside[j])) ++j;
    std::string word(inside.substr(i, j - i));
    if (first)
      e.verb = std::move(word);
    else
      e.args.push_back(std::move(word));
    first = false;
    i = j;
  }
  return e;
}

std::string format_send(const Frame& f) {
  char buf[32];
  if (f.extended)
    std::snprintf(buf, sizeof buf, "< send %08X %u", f.id & 0x1FFFFFFFU, unsigned{f.len});
  else
    std::snprintf(buf, sizeof buf, "< send %03X %u", f.id & 0x7FFU, unsigned{f.len});
  std::string s = buf;
  for (std::size_t i = 0; i < f.len && i < f.data.size(); ++i) {
    std::snprintf(buf, sizeof buf, " %02X", unsigned{f.data[i]});
    s += buf;
  }
  s += " >";
  return s;
}

std::string format_frame(const Frame& f, std::chrono::system_clock::time_point t) {
  using namespace std::chrono;
  const auto us = duration_cast<microseconds>(t.time_since_epoch()).count();
  char buf[64];
  if (f.extended)
    std::snprintf(buf, sizeof buf, "< frame %08X %lld.%06lld ", f.id & 0x1FFFFFFFU,
                  static_cast<long long>(us / 1'000'000), static_cast<long long>(us % 1'000'000));
  else
    std::snprintf(buf, sizeof buf, "< frame %03X %lld.%06lld ", f.id & 0x7FFU,
                  static_cast<long long>(us / 1'000'000), static_cast<long long>(us % 1'000'000));
  std::string s = buf;
  for (std::size_t i = 0; i < f.len && i < f.data.size(); ++i) {
    std::snprintf(buf, sizeof buf, "%02X", unsigned{f.data[i]});
    s += buf;
  }
  s += " >";
  return s;
}

Frame parse_send(const Element& e) {
  if (e.verb != "send") fail(e, "not a send element");
  if (e.args.size() < 2) fail(e, "send needs an identifier and a length");
  Frame f;
  parse_id(e, e.args[0], f);
  const std::string& dlc = e.args[1];
  if (dlc.size() != 1 || dlc[0] < '0' || dlc[0] > '8') fail(e, "length \"" + dlc + "\" is not 0 to 8");
  f.len = static_cast<std::uint8_t>(dlc[0] - '0');
  if (e.args.size() != 2U + f.len)
    fail(e, "length " + dlc + " but " + std::to_string(e.args.size() - 2) + " data bytes");
  for (std::size_t i = 0; i < f.len; ++i) {
    const std::string& b = e.args[2 + i];
    if (b.empty() || b.size() > 2) fail(e, "data byte \"" + b + "\" is not one or two hex digits");
    int v = 0;
    for (char c : b) {
      const int h = hex_value(c);
      if (h < 0) fail(e, "data byte \"" + b + "\" is not hex");
      v = (v << 4) | h;
    }
    f.data[i] = static_cast<std::uint8_t>(v);
  }
  return f;
}

TimedFrame parse_frame_element(const Element& e) {
  if (e.verb != "frame") fail(e, "not a frame element");
  if (e.args.size() < 2 || e.args.size() > 3) fail(e, "frame needs an identifier, a time and the data");
  TimedFrame out;
  parse_id(e, e.args[0], out.frame);
  const std::string& t = e.args[1];
  const auto dot = t.find('.');
  if (dot == std::string::npos || dot == 0 || dot + 1 == t.size() || t.size() - dot - 1 > 9)
    fail(e, "time \"" + t + "\" is not SECONDS.FRACTION");
  long long sec = 0;
  long long frac = 0;
  for (std::size_t i = 0; i < t.size(); ++i) {
    if (i == dot) continue;
    if (t[i] < '0' || t[i] > '9') fail(e, "time \"" + t + "\" is not a number");
    if (i < dot) {
      sec = sec * 10 + (t[i] - '0');
      // system_clock counts nanoseconds in 64 bits: about 292 years either side of 1970.
      if (sec > 9'000'000'000LL) fail(e, "time \"" + t + "\" beyond the year 2255");
    } else {
      frac = frac * 10 + (t[i] - '0');
    }
  }
  for (std::size_t digits = t.size() - dot - 1; digits < 9; ++digits) frac *= 10;
  out.time = std::chrono::system_clock::time_point(std::chrono::duration_cast<std::chrono::system_clock::duration>(
      std::chrono::seconds(sec) + std::chrono::nanoseconds(frac)));
  if (e.args.size() == 3) {
    const std::string& d = e.args[2];
    if (d.size() % 2 != 0) fail(e, "data \"" + d + "\" has an odd number of hex digits");
    if (d.size() > 16) fail(e, "data \"" + d + "\" longer than 8 bytes");
    for (std::size_t i = 0; i < d.size(); i += 2) {
      const int hi = hex_value(d[i]);
      const int lo = hex_value(d[i + 1]);
      if (hi < 0 || lo < 0) fail(e, "data \"" + d + "\" is not hex");
      out.frame.data[i / 2] = static_cast<std::uint8_t>((hi << 4) | lo);
    }
    out.frame.len = static_cast<std::uint8_t>(d.size() / 2);
  }
  return out;
}

}  // namespace cellvisor::can::socketcand
