// A master and simulated drives on one virtual: bus, in virtual time.
#pragma once

// Options are written as designated initializers naming only what a test changes.
#pragma GCC diagnostic ignored "-Wmissing-field-initializers"

#include <boost/asio/io_context.hpp>
#include <cellvisor/can/bus.hpp>
#include <cellvisor/canopen/cia402_drive.hpp>
#include <cellvisor/canopen/master.hpp>
#include <cellvisor/canopen/simulated_drive.hpp>
#include <cellvisor/clocks.hpp>
#include "support/virtual_time.hpp"
#include <gtest/gtest.h>

#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace cotest {

using namespace cellvisor;
using namespace cellvisor::canopen;
using namespace std::chrono_literals;

inline std::string unique_bus() {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  return std::string("virtual:co-") + info->test_suite_name() + "-" + info->name();
}

struct VirtualCell {
  boost::asio::io_context io;
  VirtualClock clock;
  boost::asio::executor_work_guard<boost::asio::io_context::executor_type> work{io.get_executor()};
  std::string uri = unique_bus();
  std::unique_ptr<can::Bus> master_bus;
  std::unique_ptr<Master> master;
  std::vector<std::unique_ptr<can::Bus>> drive_buses;
  std::vector<std::unique_ptr<SimulatedDrive>> drives;

  explicit VirtualCell(MasterOptions mo = {}, can::BusOptions bo = {}) {
    master_bus = can::open_bus(uri, io.get_executor(), clock, bo);
    master = std::make_unique<Master>(*master_bus, clock, io.get_executor(), mo);
  }

  SimulatedDrive& add_drive(SimulatedDriveOptions o, can::BusOptions bo = {}) {
    drive_buses.push_back(can::open_bus(uri, io.get_executor(), clock, bo));
    drives.push_back(std::make_unique<SimulatedDrive>(*drive_buses.back(), clock, io.get_executor(), o));
    return *drives.back();
  }

  // Runs the event loop until pred() holds or `limit` of virtual time has passed.
  bool run_until(const std::function<bool()>& pred, Duration limit = 10s) {
    return test::run_virtual_until(io, clock, pred, clock.now() + limit);
  }
  void run_for(Duration d) {
    const TimePoint deadline = clock.now() + d;
    // A timer at the deadline guarantees the loop reaches it even when nothing else is due.
    bool reached = false;
    clock.schedule(deadline, io.get_executor(), [&reached] { reached = true; });
    run_until([&] { return reached; }, d + 1ms);
  }

  // Waits for a handler-style operation to complete and returns its Status.
  Status await(const std::function<void(DoneHandler)>& op, Duration limit = 30s) {
    std::optional<Status> result;
    op([&result](const Status& s) { result = s; });
    if (!run_until([&] { return result.has_value(); }, limit))
      return Status::failure("test_timeout", "operation did not complete within the test's limit");
    return *result;
  }
};

}  // namespace cotest
