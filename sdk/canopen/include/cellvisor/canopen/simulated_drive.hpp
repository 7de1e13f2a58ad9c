// A simulated CiA 402 servo drive: a CANopen slave on a can::Bus with its object dictionary,
// NMT, SDO server, PDOs, SYNC, heartbeat (producer and consumer of the master's), EMCY, the
// CiA 402 power state machine and a trapezoidal profile, all timed through the cell's Clock.
// Units are the drive's: positions in increments, velocities in increments/s.
#pragma once

#include <boost/asio/any_io_executor.hpp>
#include <cellvisor/can/bus.hpp>
#include <cellvisor/canopen/cia402.hpp>
#include <cellvisor/canopen/object_dictionary.hpp>
#include <cellvisor/canopen/protocol.hpp>
#include <cellvisor/clock.hpp>
#include <memory>
#include <string>
#include <vector>

namespace cellvisor::canopen {

struct SimulatedDriveOptions {
  NodeId node = 1;
  std::uint32_t vendor_id = 0x00000CE1;
  std::uint32_t product_code = 0x00000402;
  std::uint32_t revision = 0x00010000;
  std::uint32_t serial = 0;  // 0: the node id
  std::string device_name = "cellvisor drive-sim";
  Duration tick = std::chrono::milliseconds(1);   // motion control period
  std::uint16_t heartbeat_ms = 0;                 // 0x1017 after boot and reset
  std::uint32_t max_velocity = 200'000;           // 0x607F, increments/s
  std::uint32_t acceleration = 400'000;           // 0x6083 and 0x6084 defaults
  std::uint32_t following_error_window = 20'000;  // 0x6065
  std::int32_t min_position = -10'000'000;        // 0x607D:1
  std::int32_t max_position = 10'000'000;         // 0x607D:2
  std::int32_t initial_position = 0;
  bool record_sync = false;  // keep the arrival time of every SYNC (for jitter figures)
  // TPDOs the drive has (0x1800.. and 0x1A00..), 0 to 4; fewer than 4 is a drive not exactly
  // like ours, whose missing PDO parameters answer SDO abort 0x06020000.
  int tpdo_count = 4;
  // Fault injection: SDO writes to these objects are answered with the abort code.
  struct RefusedWrite {
    std::uint16_t index = 0;
    std::uint8_t sub = 0;
    std::uint32_t abort_code = 0x06090030;  // value range of parameter exceeded
  };
  std::vector<RefusedWrite> refused_writes;
};

class SimulatedDrive {
 public:
  SimulatedDrive(can::Bus& bus, Clock& clock, boost::asio::any_io_executor ex, SimulatedDriveOptions options = {});
  ~SimulatedDrive();
  SimulatedDrive(const SimulatedDrive&) = delete;
  SimulatedDrive& operator=(const SimulatedDrive&) = delete;

  // Powers up: initialisation, the boot-up frame, pre-operational.
  void power_on();
  // Goes silent at once, as if its supply were cut.
  void power_off();

  // Fault injection.
  void inject_overcurrent();              // EMCY 0x2310 and fault
  void set_heartbeat_silent(bool silent); // stops producing heartbeats (the drive keeps working)
  void set_refuse_enable(bool refuse);    // ignores "enable operation", stays switched on

  NodeId node() const;
  bool powered() const;
  NmtState nmt_state() const;
  cia402::State state() const;
  cia402::Mode mode() const;
  std::uint16_t statusword() const;
  std::int32_t position() const;          // actual
  std::int32_t demand() const;            // position demand of the profile
  std::int32_t velocity() const;          // actual, increments/s
  std::int32_t following_error() const;
  std::uint16_t error_code() const;       // 0x603F
  std::uint64_t sync_count() const;
  std::uint64_t rpdo_count() const;
  // SYNCs in CSP at which no new set-point had arrived since the previous one (the drive then
  // holds its last set-point, which shows as a stall in the motion).
  std::uint64_t missed_setpoints() const;
  const std::vector<TimePoint>& sync_times() const;
  ObjectDictionary& dictionary();

 private:
  struct Impl;
  std::shared_ptr<Impl> impl_;
};

}  // namespace cellvisor::canopen
