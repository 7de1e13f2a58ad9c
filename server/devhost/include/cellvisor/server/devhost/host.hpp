// cellvisor-devhost's core: one device of a plugin, in this process, served over a Link.
//
// Calls arrive as requests from the supervisor's proxy (HostedDevice) and run on the device's
// own thread (DeviceThread), timed by a watchdog: a call that does not return within the limit
// is reported as a fault ("watchdog") and the host exits, since a stuck thread cannot be taken
// back; whoever supervises the host (cellvisord for "host": "process", systemd elsewhere)
// restarts it.
//
// Instruction ids: the host records every instruction it starts (the log, one JSON line when it
// starts and one when it ends, read back at start), so an execute re-sent with an id it already
// has, running or finished, or one a previous run of the host started, never runs again: it
// answers the known outcome (one that a previous run started and did not finish failed with
// "interrupted").
//
// A host that loses its proxy (no liveliness within the lease) stops the device
// (emergency_stop()): nothing keeps moving without a supervisor.
#pragma once

#include <chrono>
#include <filesystem>
#include <memory>
#include <string>

namespace cellvisor::server {
class PluginRegistry;
}

namespace cellvisor::server::devhost {

struct HostOptions {
  std::string name;
  int domain = 0;
  std::chrono::milliseconds lease{1000};
  std::chrono::milliseconds watchdog{2000};
  std::filesystem::path log;  // empty: no record kept across runs
  std::string partition;      // the DDS partition of the cell it serves ("": the default)
};

class Host {
 public:
  Host(HostOptions options, const PluginRegistry& plugins);
  ~Host();
  Host(const Host&) = delete;
  Host& operator=(const Host&) = delete;

  // Serves until stop() (from any thread, a signal handler's io_context included).
  void run();
  void stop();

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

}  // namespace cellvisor::server::devhost
