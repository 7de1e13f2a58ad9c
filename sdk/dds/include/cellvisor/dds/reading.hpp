// cellvisor::dds::Reading, the sample type of sensor topics (idl/Reading.idl), and its CDR form.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace cellvisor::dds {

struct Reading {
  std::string sensor;    // at most 255 bytes
  std::string quantity;  // at most 63 bytes
  std::string unit;      // at most 31 bytes
  double value = 0;
  std::int64_t stamp_ns = 0;
  std::uint32_t sequence = 0;

  bool operator==(const Reading&) const = default;
};

// The DDS type name of Reading.
inline constexpr const char* kReadingTypeName = "cellvisor::dds::Reading";
// The largest serialized Reading, with the 4-byte encapsulation header.
std::uint32_t reading_max_size();
// The size encode(r) gives, without encoding (strings over their bound are not checked here).
std::uint32_t encoded_size(const Reading& r);

// Plain CDR, little-endian, with the encapsulation header (00 01 00 00); alignment counted from
// after the header, 8-byte values on 8. Throws std::invalid_argument if a string is over its bound.
std::vector<std::uint8_t> encode(const Reading& r);
// The reading, or nothing if the bytes are not one (short, a string over its bound or without
// its terminating NUL, an unknown encapsulation). Big-endian CDR is read too.
std::optional<Reading> decode(const std::uint8_t* data, std::size_t size);

}  // namespace cellvisor::dds
