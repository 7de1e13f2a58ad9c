// The cell on the data bus. `cellvisord --dds` publishes, on Fast DDS, the cell's PackML state
// and mode, its steps, its devices' lifecycle and status, and each robot's joint states, so that
// programs outside the TCP API (a plant dashboard, a historian, another supervisor, ROS 2 tools)
// follow the cell without a bridge. Topic and type names are ROS 2's (`rt/<cell>/...`,
// `pkg::msg::dds_::Name_`), the types are in idl/CellBus.idl, installed with the SDK; topics,
// QoS and fields are in docs/distributed.md.
//
// It reads the supervisor only through its events and device_status(), on the supervisor's
// thread, and never changes anything: the bus is for watching a cell, the API for running it.
#pragma once

#include <boost/asio/io_context.hpp>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace cellvisor::server {
class Supervisor;
}

namespace cellvisor::server::bus {

struct BusError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

struct CellBusOptions {
  int domain = 0;              // the DDS domain id (0 to 232)
  double joint_rate_hz = 30;   // joint-state samples per second and robot
  double status_rate_hz = 1;   // device status samples per second and device
};

// A name as a token of a ROS 2 topic name: letters, digits and single underscores; any other
// character becomes an underscore, repeats collapse, none is left at either end, and a leading
// digit gets an underscore before it. "light-machining" -> "light_machining". Throws BusError
// for a name with nothing left.
std::string ros_token(const std::string& name);

class CellBus {
 public:
  // Joins the domain and publishes the cell's state and devices at once; throws BusError when
  // Fast DDS refuses.
  CellBus(boost::asio::io_context& io, Supervisor& sup, CellBusOptions options);
  ~CellBus();
  CellBus(const CellBus&) = delete;
  CellBus& operator=(const CellBus&) = delete;

  // The DDS topic names written so far ("rt/light_machining/state", ...).
  std::vector<std::string> topics() const;

 private:
  struct Impl;
  std::shared_ptr<Impl> impl_;
};

}  // namespace cellvisor::server::bus
