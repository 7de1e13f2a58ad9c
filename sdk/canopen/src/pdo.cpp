#include <cellvisor/canopen/pdo.hpp>

#include <cstdio>
#include <stdexcept>

namespace cellvisor::canopen {

unsigned PdoMapping::bits() const {
  unsigned total = 0;
  for (const auto& e : entries) total += e.bits;
  return total;
}

void PdoMapping::check() const {
  if (entries.size() > 8)
    throw std::invalid_argument("PDO mapping has " + std::to_string(entries.size()) + " entries (at most 8)");
  for (const auto& e : entries) {
    if (e.bits == 0 || e.bits % 8 != 0 || e.bits > 64) {
      char buf[128];
      std::snprintf(buf, sizeof buf, "PDO mapping entry %04X:%02X has %u bits (a whole number of bytes, 8..64)",
                    e.index, e.sub, unsigned(e.bits));
      throw std::invalid_argument(buf);
    }
  }
  if (bits() > 64)
    throw std::invalid_argument("PDO mapping " + to_string() + " is " + std::to_string(bits()) +
                                " bits long (at most 64)");
}

std::vector<std::uint8_t> PdoMapping::pack(std::span<const std::uint64_t> values) const {
  check();
  if (values.size() != entries.size())
    throw std::invalid_argument("PDO mapping " + to_string() + " takes " + std::to_string(entries.size()) +
                                " values, got " + std::to_string(values.size()));
  std::vector<std::uint8_t> out;
  out.reserve(bytes());
  for (std::size_t i = 0; i < entries.size(); ++i)
    for (unsigned b = 0; b < entries[i].bits / 8u; ++b) out.push_back(std::uint8_t(values[i] >> (8 * b)));
  return out;
}

std::vector<std::uint64_t> PdoMapping::unpack(std::span<const std::uint8_t> data) const {
  check();
  if (data.size() < bytes())
    throw std::invalid_argument("PDO of " + std::to_string(data.size()) + " bytes is shorter than its mapping " +
                                to_string() + " (" + std::to_string(bytes()) + " bytes)");
  std::vector<std::uint64_t> out;
  out.reserve(entries.size());
  std::size_t at = 0;
  for (const auto& e : entries) {
    std::uint64_t v = 0;
    for (unsigned b = 0; b < e.bits / 8u; ++b) v |= std::uint64_t(data[at++]) << (8 * b);
    out.push_back(v);
  }
  return out;
}

std::string PdoMapping::to_string() const {
  std::string s;
  for (const auto& e : entries) {
    char buf[24];
    std::snprintf(buf, sizeof buf, "%s%04X:%02X/%u", s.empty() ? "" : " ", e.index, e.sub, unsigned(e.bits));
    s += buf;
  }
  return s.empty() ? "(empty)" : s;
}

}  // namespace cellvisor::canopen
