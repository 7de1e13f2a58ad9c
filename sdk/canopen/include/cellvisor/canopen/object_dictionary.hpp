// An object dictionary as a CANopen slave keeps it, with the checks an SDO server answers
// with abort codes: existence, access, length, range, and a device's own validation.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <map>
#include <optional>
#include <span>
#include <string>
#include <vector>

namespace cellvisor::canopen {

enum class DataType : std::uint8_t {
  boolean = 0x01,
  i8 = 0x02,
  i16 = 0x03,
  i32 = 0x04,
  u8 = 0x05,
  u16 = 0x06,
  u32 = 0x07,
  visible_string = 0x09,
  domain = 0x0F,
  i64 = 0x15,
  u64 = 0x1B,
};
// Size in bytes; 0 for strings and domains (any length).
std::size_t size_of(DataType t);
bool is_signed(DataType t);
const char* to_string(DataType t);

enum class Access { ro, wo, rw, const_ };

struct ObjectEntry {
  std::uint16_t index = 0;
  std::uint8_t sub = 0;
  std::string name;
  DataType type = DataType::u32;
  Access access = Access::rw;
  bool pdo_mappable = false;
  std::vector<std::uint8_t> value;
  std::optional<std::int64_t> min, max;  // for integer types, checked on every SDO write
  // Device-specific check of a new value (already length- and range-checked); returns 0 to
  // accept or the abort code to answer with.
  std::function<std::uint32_t(std::span<const std::uint8_t>)> validate;
  // Runs after a write (SDO or PDO) has been stored, for the device to react.
  std::function<void()> changed;
  // Runs before a read, for a value the device computes on demand.
  std::function<void()> refresh;

  std::uint64_t raw() const;
  std::int64_t as_signed() const;
};

class ObjectDictionary {
 public:
  ObjectEntry& add(std::uint16_t index, std::uint8_t sub, std::string name, DataType type, Access access,
                   std::uint64_t initial = 0, bool pdo_mappable = false);
  ObjectEntry& add_string(std::uint16_t index, std::uint8_t sub, std::string name, Access access,
                          const std::string& initial);
  void remove_range(std::uint16_t first, std::uint16_t last);

  ObjectEntry* find(std::uint16_t index, std::uint8_t sub);
  const ObjectEntry* find(std::uint16_t index, std::uint8_t sub) const;
  bool has_index(std::uint16_t index) const;

  // As an SDO server sees them: 0 on success, else the abort code.
  std::uint32_t read(std::uint16_t index, std::uint8_t sub, std::vector<std::uint8_t>& out);
  // Checks only, without storing (an SDO server checks a segmented download before taking data).
  std::uint32_t check_writable(std::uint16_t index, std::uint8_t sub) const;
  std::uint32_t write(std::uint16_t index, std::uint8_t sub, std::span<const std::uint8_t> data);
  // The device's own access, without the access checks but with `changed`.
  void set(std::uint16_t index, std::uint8_t sub, std::uint64_t raw, bool notify = false);
  std::uint64_t get(std::uint16_t index, std::uint8_t sub) const;
  std::int64_t get_signed(std::uint16_t index, std::uint8_t sub) const;

  const std::map<std::uint32_t, ObjectEntry>& entries() const { return entries_; }

 private:
  static std::uint32_t key(std::uint16_t index, std::uint8_t sub) { return std::uint32_t(index) << 8 | sub; }
  std::map<std::uint32_t, ObjectEntry> entries_;
};

// The server side of SDO over one object dictionary: expedited and segmented transfers in both
// directions. Block transfer is answered with "command specifier not valid".
class SdoServer {
 public:
  explicit SdoServer(ObjectDictionary& od) : od_(&od) {}
  // One request of the client; the response to send, if one is due (none after a client abort).
  std::optional<std::array<std::uint8_t, 8>> handle(std::span<const std::uint8_t> request);
  // The client did not continue in time: the abort to send, if a transfer was open.
  std::optional<std::array<std::uint8_t, 8>> timeout();
  void reset();
  bool busy() const { return state_ != State::idle; }

 private:
  enum class State { idle, uploading, downloading };
  std::array<std::uint8_t, 8> abort(std::uint16_t index, std::uint8_t sub, std::uint32_t code);

  ObjectDictionary* od_;
  State state_ = State::idle;
  std::uint16_t index_ = 0;
  std::uint8_t sub_ = 0;
  bool toggle_ = false;
  std::vector<std::uint8_t> buffer_;
  std::size_t offset_ = 0;
  std::optional<std::size_t> expected_;
};

}  // namespace cellvisor::canopen
