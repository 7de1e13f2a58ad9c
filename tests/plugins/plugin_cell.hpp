// A supervisor in process, in virtual time, with the real device plugins loaded from their
// shared libraries, a listener on the devices' virtual CAN buses, and helpers to run one
// instruction at a time in Manual mode.
#pragma once

// Options are written as designated initializers naming only what a test changes.
#pragma GCC diagnostic ignored "-Wmissing-field-initializers"

#include <cellvisor/can/bus.hpp>
#include <cellvisor/canopen/protocol.hpp>
#include <cellvisor/canopen/simulated_drive.hpp>
#include <cellvisor/clocks.hpp>
#include "support/virtual_time.hpp"
#include <cellvisor/server/supervisor.hpp>
#include <gtest/gtest.h>

#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace plugintest {

using namespace cellvisor;
using namespace cellvisor::server;
using namespace std::chrono_literals;

inline std::string plugin_file(const std::string& name) {
  return std::string(CELLVISOR_PLUGIN_DIR) + "/cellvisor_" + name + ".so";
}

// A bus name of the running test, so tests never share a wire.
inline std::string unique_bus(const std::string& suffix) {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  return std::string("virtual:") + info->test_suite_name() + "-" + info->name() + "-" + suffix;
}

struct SeenFrame {
  TimePoint at;
  can::Frame frame;
};

class PluginCell {
 public:
  // The cell file name is only used to resolve the cell's relative paths (assemblies).
  explicit PluginCell(const std::string& text,
                      const std::string& file = std::string(CELLVISOR_SOURCE_DIR) + "/cells/test.json",
                      bool real_time = false)
      : clock(real_time ? static_cast<Clock&>(real_clock) : virtual_clock) {
    // Every plugin the test binary depends on; a missing one shows as "no plugin provides".
    for (const char* p : {"linear_stage", "modular_robot", "sim_device", "dds_sensor"})
      if (std::filesystem::exists(plugin_file(p))) plugins.load(plugin_file(p));
    sup = std::make_unique<Supervisor>(io, clock, plugins, parse_cell(text, file));
    diagnostics = sup->prepare();
    sup->subscribe([this](const Event& e) { events.push_back(e); });
  }
  ~PluginCell() {
    sup.reset();
    for (auto& b : spies) b->close();
  }

  // Records every frame on a bus from now on (the listener is one more node on the wire).
  std::vector<SeenFrame>& listen(const std::string& uri) {
    auto& seen = *frames.emplace_back(std::make_unique<std::vector<SeenFrame>>());
    spies.push_back(can::open_bus(uri, io.get_executor(), clock));
    spies.back()->on_receive([this, &seen](const can::Frame& f) { seen.push_back({clock.now(), f}); });
    return seen;
  }

  // A simulated drive owned by the test (the device then runs with "simulate": false).
  canopen::SimulatedDrive& add_drive(const std::string& uri, canopen::SimulatedDriveOptions o) {
    drive_buses.push_back(can::open_bus(uri, io.get_executor(), clock));
    drives.push_back(std::make_unique<canopen::SimulatedDrive>(*drive_buses.back(), clock, io.get_executor(), o));
    drives.back()->power_on();
    return *drives.back();
  }

  bool run_until(const std::function<bool()>& pred, Duration limit = 600s) {
    const TimePoint deadline = clock.now() + limit;
    if (!clock.is_virtual()) {
      for (;;) {
        if (io.stopped()) io.restart();
        io.run_one_for(std::chrono::milliseconds(10));
        if (pred()) return true;
        if (clock.now() >= deadline) return false;
      }
    }
    return test::run_virtual_until(io, virtual_clock, pred, deadline);
  }
  void run_for(Duration d) {
    bool reached = false;
    clock.schedule(clock.now() + d, io.get_executor(), [&reached] { reached = true; });
    run_until([&] { return reached; }, d + 1ms);
  }
  bool run_until_state(packml::State s, Duration limit = 600s) {
    return run_until([&] { return sup->state() == s; }, limit);
  }

  // Activates the devices, waits for Idle, switches to Manual mode.
  void bring_up_manual() {
    sup->bring_up();
    ASSERT_TRUE(run_until_state(packml::State::Idle)) << sup->state_reason();
    ASSERT_TRUE(sup->set_mode(packml::Mode::Manual).ok);
  }

  // Starts one instruction in Manual mode; the outcome appears in the returned slot.
  std::shared_ptr<std::optional<Outcome>> start(const std::string& device, const std::string& instruction,
                                                Json args) {
    auto out = std::make_shared<std::optional<Outcome>>();
    auto r = sup->execute_manual(device, instruction, std::move(args), [out](Outcome o) { *out = std::move(o); });
    if (!r.ok) *out = Outcome::failure("refused_by_supervisor", r.error);
    return out;
  }
  Outcome execute(const std::string& device, const std::string& instruction, Json args, Duration limit = 120s) {
    auto out = start(device, instruction, std::move(args));
    if (!run_until([&] { return out->has_value(); }, limit)) return Outcome::failure("test_timeout", "no outcome");
    return **out;
  }

  Json status(const std::string& device) { return sup->device_status_json(device)["status"]; }

  std::vector<Event> of_kind(const std::string& kind) const {
    std::vector<Event> out;
    for (const auto& e : events)
      if (e.kind == kind) out.push_back(e);
    return out;
  }

  // The plugins outlive the io_context: handlers still queued when it is destroyed hold code
  // and data of the plugin libraries.
  PluginRegistry plugins;
  boost::asio::io_context io;
  VirtualClock virtual_clock;
  RealClock real_clock;
  Clock& clock;
  std::unique_ptr<Supervisor> sup;
  std::vector<Diagnostic> diagnostics;
  std::vector<Event> events;
  std::vector<std::unique_ptr<std::vector<SeenFrame>>> frames;
  std::vector<std::unique_ptr<can::Bus>> spies;
  std::vector<std::unique_ptr<can::Bus>> drive_buses;
  std::vector<std::unique_ptr<canopen::SimulatedDrive>> drives;
};

// SDO requests (client to server) of a node that write the given object.
inline std::vector<SeenFrame> sdo_writes(const std::vector<SeenFrame>& seen, canopen::NodeId node,
                                         std::uint16_t index, std::uint8_t sub = 0) {
  std::vector<SeenFrame> out;
  for (const auto& s : seen) {
    const auto& f = s.frame;
    if (f.id != 0x600u + node || f.len < 4) continue;
    const std::uint8_t cs = f.data[0] >> 5;
    if ((cs == 1) && f.data[1] == (index & 0xFF) && f.data[2] == (index >> 8) && f.data[3] == sub)
      out.push_back(s);
  }
  return out;
}

// The 32-bit value of an expedited SDO download frame.
inline std::int32_t sdo_value(const can::Frame& f) {
  return std::int32_t(std::uint32_t(f.data[4]) | std::uint32_t(f.data[5]) << 8 | std::uint32_t(f.data[6]) << 16 |
                      std::uint32_t(f.data[7]) << 24);
}

inline bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

}  // namespace plugintest
