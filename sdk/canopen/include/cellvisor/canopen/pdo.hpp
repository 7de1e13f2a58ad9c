// PDO mapping: which objects a PDO carries, and packing values into and out of its bytes.
#pragma once

#include <cellvisor/can/bus.hpp>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace cellvisor::canopen {

struct PdoEntry {
  std::uint16_t index = 0;
  std::uint8_t sub = 0;
  std::uint8_t bits = 0;  // 8, 16, 32 (multiples of 8 are what this stack maps)

  // The 32-bit value of a mapping parameter sub-index: (index << 16) | (sub << 8) | bits.
  std::uint32_t encode() const { return std::uint32_t(index) << 16 | std::uint32_t(sub) << 8 | bits; }
  static PdoEntry decode(std::uint32_t v) {
    return PdoEntry{std::uint16_t(v >> 16), std::uint8_t(v >> 8), std::uint8_t(v)};
  }
  friend bool operator==(const PdoEntry&, const PdoEntry&) = default;
};

struct PdoMapping {
  std::vector<PdoEntry> entries;

  unsigned bits() const;
  std::size_t bytes() const { return (bits() + 7) / 8; }
  // Throws std::invalid_argument when the entries exceed 64 bits or one is not a whole byte.
  void check() const;
  // values[i] is the raw value of entries[i], truncated to its width, little-endian.
  std::vector<std::uint8_t> pack(std::span<const std::uint64_t> values) const;
  // Raw values, zero-extended; throws std::invalid_argument when data is shorter than the mapping.
  std::vector<std::uint64_t> unpack(std::span<const std::uint8_t> data) const;
  std::string to_string() const;  // "6041:00/16 6064:00/32"
};

// Transmission types of 0x1400/0x1800 sub 2.
namespace transmission {
inline constexpr std::uint8_t synchronous_acyclic = 0;
inline constexpr std::uint8_t every_sync = 1;
inline constexpr std::uint8_t event_manufacturer = 254;
inline constexpr std::uint8_t event_profile = 255;
}  // namespace transmission

// Bit 31 of a PDO COB-ID parameter: the PDO is not valid (disabled).
inline constexpr std::uint32_t pdo_disabled = 0x80000000u;

// What a PDO is: its COB-ID, how it is sent and what it maps. Written by
// Master::configure_pdo in the order CiA 301 asks (disable, clear, map, count, type, enable).
struct PdoConfig {
  bool transmit = true;  // TPDO (drive -> master) or RPDO (master -> drive)
  int number = 1;        // 1..4
  std::uint32_t cob_id = 0;  // 0: the predefined one for the node
  std::uint8_t transmission_type = transmission::event_profile;
  std::uint16_t inhibit_100us = 0;
  std::uint16_t event_timer_ms = 0;
  PdoMapping mapping;
  bool enabled = true;

  std::uint16_t communication_index() const { return std::uint16_t((transmit ? 0x1800 : 0x1400) + number - 1); }
  std::uint16_t mapping_index() const { return std::uint16_t((transmit ? 0x1A00 : 0x1600) + number - 1); }
};

}  // namespace cellvisor::canopen
