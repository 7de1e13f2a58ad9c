// What the CANopen device plugins share: one bus and its master, a CiA 402 drive per axis
// (with an in-process simulated drive on the same bus when the device is simulated), and the
// asynchronous bring-up, re-enable, quick stop and disable of all axes together.
#pragma once

#include <cellvisor/can/bus.hpp>
#include <cellvisor/canopen/cia402_drive.hpp>
#include <cellvisor/canopen/master.hpp>
#include <cellvisor/canopen/sequence.hpp>
#include <cellvisor/canopen/simulated_drive.hpp>
#include <cellvisor/device.hpp>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace cellvisor::axes {

// The master's heartbeat period (BusSettings::master_heartbeat).
inline constexpr int kMasterHeartbeatMs = 100;
// In real time: how late a heartbeat may be on a loaded 2-core machine (canopen_hub_bench put the
// largest gap at 300 ms idle and 620 ms beside a busy neighbour), and the timeouts that cover it.
inline constexpr int kRealTimeLatenessMs = 700;
inline constexpr std::uint16_t kRealTimeHeartbeatTimeoutMs = 1500;
inline constexpr std::uint16_t kRealTimeMasterHeartbeatTimeoutMs = 2000;

// One axis in the drive's units (increments, increments/s, increments/s^2).
struct AxisSettings {
  std::string name;  // how messages name the drive: "robotA.j1"
  canopen::NodeId node = 1;
  std::int32_t min_position = 0;  // 0x607D:1
  std::int32_t max_position = 0;  // 0x607D:2
  std::uint32_t max_velocity = 0;  // 0x607F
  std::uint32_t acceleration = 0;  // 0x6083 and 0x6084
  std::uint32_t quick_stop_deceleration = 0;  // 0x6085
  std::uint32_t following_error_window = 0;   // 0x6065
  std::int32_t initial_position = 0;  // where a simulated drive stands when it powers up
};

struct BusSettings {
  std::string uri;
  bool simulate = false;
  Duration sync_period{};  // zero: the master sends no SYNC
  canopen::Cia402Options drive;  // name is set per axis
  Duration boot_timeout = std::chrono::seconds(5);
  Duration master_heartbeat = std::chrono::milliseconds(kMasterHeartbeatMs);
  // Control period of the simulated drives; a longer one makes a long simulation cheaper.
  Duration simulation_tick = std::chrono::milliseconds(1);
  // Options of the buses opened (bit rate of a virtual bus's timing model; 0 turns it off).
  can::BusOptions bus_options{};
};

// The settings both CANopen plugins take, as JSON Schema properties (plugin.hpp, "Settings"):
// bus, node, simulate, simulation_tick_ms, eds, sdo_timeout_ms, heartbeat_ms,
// heartbeat_timeout_ms and master_heartbeat_timeout_ms. A plugin adds its own beside them.
Json bus_settings_properties();

// The schema of a number setting above `exclusive_min` and at most `max`, with its default and
// what it means.
Json number_setting(Json exclusive_min, Json max, Json fallback, const char* what);

// Reads the "bus" setting (a string, as the schema says): a bus the SDK can open (virtual:,
// socketcan:, socketcand:), and a virtual: bus when the cell runs in virtual time (hardware
// cannot follow a clock that jumps). Throws ConfigError at "/bus".
std::string read_bus_uri(const Json& config, const Clock& clock);

// Reads the timing settings (their types and ranges checked by the schema): sdo_timeout_ms
// (how long the master waits for each SDO answer; a slow gateway or an emulated machine needs
// more), heartbeat_ms (the drives' producer time), heartbeat_timeout_ms (the master's consumer
// time, longer than heartbeat_ms) and master_heartbeat_timeout_ms (the drives' consumer time of
// the master's 100 ms heartbeat). Heartbeat defaults: 350 and 500 ms in virtual time; in real
// time 1500 and 2000 ms, and shorter ones than the heartbeat period plus kRealTimeLatenessMs are
// refused with ConfigError naming the setting and the least it may be.
void read_bus_timing(const Json& config, canopen::Cia402Options& options, const Clock& clock);

// Reads the optional "eds" setting (a path, relative to the cell file, to the drives' EDS): the
// PDOs they have and the objects that map are then taken from it. Throws ConfigError at "/eds".
void read_eds(const Json& config, DeviceContext& ctx, canopen::Cia402Options& options);

// One axis as read from its drive by SDO once it stood still (AxisGroup::read_standing).
struct AxisReading {
  std::int32_t position = 0;     // position actual value 0x6064
  std::int32_t target = 0;       // target position 0x607A (PP: the last target; CSP: set-point)
  std::uint16_t statusword = 0;  // 0x6041
  std::optional<std::uint32_t> window;  // position window 0x6067, if the drive has one
};

class AxisGroup {
 public:
  AxisGroup(DeviceContext& ctx, BusSettings bus, std::vector<AxisSettings> axes);
  ~AxisGroup();
  AxisGroup(const AxisGroup&) = delete;
  AxisGroup& operator=(const AxisGroup&) = delete;

  // Opens the bus the first time and waits for it to carry frames (boot_timeout at most); then
  // for every axis at once: boot-up (a simulated drive
  // powers on, a booted node is reset), Cia402Drive::configure, the motion parameters by SDO,
  // fault reset, enable and the mode (CSP starts streaming the actual position).
  void bring_up(canopen::cia402::Mode mode, canopen::DoneHandler done);
  // After a restart, before bring_up(): opens the bus and reads every axis by SDO once it
  // stands (two readings of 0x6064 `standstill_poll` apart agree, for at most `standstill_limit`):
  // statusword, position, target and position window. Sends no NMT command, no controlword, no
  // PDO, no SYNC and no heartbeat of the master's: nothing moves because of it (a drive still
  // moving when asked finishes or stops by itself, its master's heartbeat having stopped).
  void read_standing(std::function<void(const canopen::Status&, std::vector<AxisReading>)> done,
                     Duration standstill_limit,
                     Duration standstill_poll = std::chrono::milliseconds(100));
  // Reads every axis's position actual value by SDO (Cia402Drive::read_position) and, in CSP,
  // makes it the set-point: for the first motion after a bring-up or a reset, so that nothing
  // is planned from, or streamed towards, a stale position.
  void refresh_positions(canopen::DoneHandler done);
  // Enables every axis again (after a quick stop) and sets the mode.
  void enable(canopen::cia402::Mode mode, canopen::DoneHandler done);
  // Stops streaming and quick-stops every axis; done when all are stopped (or failed to).
  void quick_stop(canopen::DoneHandler done);
  void disable(canopen::DoneHandler done);

  // Drive faults (EMCY, fault state, heartbeat lost) and the bus going down (disconnected,
  // bus-off), from the end of a successful bring-up
  // until reporting is turned off (deactivation).
  void on_fault(std::function<void(const canopen::Status&)> handler) { fault_handler_ = std::move(handler); }
  void set_fault_reporting(bool on) { reporting_ = on; }

  std::size_t size() const { return axes_.size(); }
  const AxisSettings& axis(std::size_t i) const { return axes_[i]; }
  bool open() const { return master_ != nullptr; }
  bool simulated_drives() const { return settings_.simulate; }
  std::uint16_t master_heartbeat_timeout_ms() const {
    return settings_.drive.master_heartbeat_timeout_ms;
  }
  canopen::Master& master() { return *master_; }
  canopen::Cia402Drive& drive(std::size_t i) { return *drives_[i]; }
  const canopen::Cia402Drive& drive(std::size_t i) const { return *drives_[i]; }
  canopen::SimulatedDrive* simulated(std::size_t i) { return sims_.empty() ? nullptr : sims_[i].get(); }
  // Called after each SYNC, before the drives send their CSP set-points.
  void on_sync(std::function<void()> handler) { sync_handler_ = std::move(handler); }

 private:
  void open_bus();
  // The master's heartbeat and SYNC, once the drives are to be run (bring-up).
  void start_cyclic();
  void read_axis(std::size_t i, std::shared_ptr<std::vector<AxisReading>> out, TimePoint until,
                 Duration poll, canopen::DoneHandler done);
  void wait_standstill(std::size_t i, std::shared_ptr<std::vector<AxisReading>> out,
                       TimePoint until, Duration poll, std::string drive,
                       canopen::DoneHandler done);
  void bring_up_axes(canopen::cia402::Mode mode, canopen::DoneHandler done);
  // Stops streaming, then runs `stop` on every drive at once.
  void stop_all(void (canopen::Cia402Drive::*stop)(canopen::DoneHandler), canopen::DoneHandler done);
  canopen::Step boot_step(std::size_t i);
  canopen::Step parameter_step(std::size_t i);
  canopen::Step mode_step(std::size_t i, canopen::cia402::Mode mode);

  DeviceContext& ctx_;
  BusSettings settings_;
  std::vector<AxisSettings> axes_;
  std::unique_ptr<can::Bus> bus_;
  std::unique_ptr<canopen::Master> master_;
  std::vector<std::unique_ptr<canopen::Cia402Drive>> drives_;
  std::vector<std::unique_ptr<can::Bus>> sim_buses_;
  std::vector<std::unique_ptr<canopen::SimulatedDrive>> sims_;
  std::function<void(const canopen::Status&)> fault_handler_;
  std::function<void()> sync_handler_;
  bool reporting_ = false;
  bool cyclic_ = false;
  std::vector<std::unique_ptr<Timer>> standstill_timers_;
};

}  // namespace cellvisor::axes
