// Frames written as candump shows them, so expectations read like a bus trace.
#pragma once

#include <cellvisor/can/bus.hpp>
#include <cellvisor/canopen/protocol.hpp>

#include <cstdio>
#include <stdexcept>
#include <string>
#include <vector>

namespace wire {

inline std::string str(const cellvisor::can::Frame& f) {
  char buf[16];
  std::snprintf(buf, sizeof buf, f.extended ? "%08X#" : "%03X#", f.id);
  std::string s = buf;
  for (int i = 0; i < f.len; ++i) {
    std::snprintf(buf, sizeof buf, "%02X", f.data[std::size_t(i)]);
    s += buf;
  }
  return s;
}

inline std::string hex(const std::vector<std::uint8_t>& b) {
  std::string s;
  char buf[4];
  for (auto x : b) {
    std::snprintf(buf, sizeof buf, "%02X", x);
    s += buf;
  }
  return s;
}

inline std::string hex(const cellvisor::canopen::SdoPayload& p) { return hex(std::vector<std::uint8_t>(p.begin(), p.end())); }

inline std::vector<std::uint8_t> bytes(const std::string& h) {
  if (h.size() % 2) throw std::invalid_argument("odd hex: " + h);
  std::vector<std::uint8_t> out;
  for (std::size_t i = 0; i < h.size(); i += 2) out.push_back(std::uint8_t(std::stoul(h.substr(i, 2), nullptr, 16)));
  return out;
}

inline cellvisor::can::Frame frame(std::uint32_t id, const std::string& h) {
  cellvisor::can::Frame f;
  f.id = id;
  const auto b = bytes(h);
  f.len = std::uint8_t(b.size());
  for (std::size_t i = 0; i < b.size(); ++i) f.data[i] = b[i];
  return f;
}

}  // namespace wire
