// The supervisor's side of a hosted device: a Device that forwards every call of the contract
// to a cellvisor-devhost over DDS (Link), so the supervisor drives it as it drives a plugin in
// its own process.
//
// Calls the supervisor waits for (configure, check, activate, deactivate, reset_fault, status)
// wait at most `reply_timeout` for the host's answer, under the supervisor's watchdog as every
// call; execute, cancel and emergency_stop are sent and not waited for (requests go out only
// once the host's reader is matched, over reliable QoS). The host never runs an instruction id
// twice: an id sent again is answered with its known outcome.
//
// Host lost (its liveliness lapsed, or another run of it answers): the device faults with code
// `host_lost`, naming the device and the host, and its running instructions fail with
// `host_lost`. attach() brings it back: it starts the host again (a "process" host: the old one
// is killed first, a hung host included) or waits for it (a "dds:" host, restarted by whoever
// runs it), and configures a host that was restarted with the same configuration.
#pragma once

#include <sys/types.h>

#include <cellvisor/device.hpp>
#include <chrono>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

namespace cellvisor::server::devhost {

struct HostSpec {
  enum class Kind { dds, process };
  Kind kind = Kind::dds;
  std::string name;  // the host's name: from "dds:<name>", or made up for a process host
  std::string device;  // the device's name in the cell, for messages
  int domain = 0;
  std::string partition;  // the cell's DDS partition ("": the default)
  std::chrono::milliseconds lease{1000};
  std::chrono::milliseconds reply_timeout{1000};
  std::chrono::milliseconds attach_timeout{10000};
  // A process host: the program, the plugin file it loads, its log (may be empty), and the
  // watchdog limit it applies to the device's calls.
  std::filesystem::path program;
  std::filesystem::path plugin;
  std::filesystem::path log;
  std::chrono::milliseconds watchdog{2000};
};

// "process" or "dds:<name>" as the cell file says it; how it is shown.
std::string describe_host(const HostSpec& h);

class HostedDevice final : public Device {
 public:
  // `type` is the device's type in the cell; `frames` the cell's frames and `cell_dir` its
  // folder, sent to the host with the configuration.
  HostedDevice(HostSpec spec, std::string type, Json frames, std::filesystem::path cell_dir);
  ~HostedDevice() override;

  // Starts (process) or finds (dds) the host and waits until it answers, at most
  // attach_timeout; a host that was restarted after configure() is configured again. Not a call
  // of the Device contract: the supervisor makes it from its own thread, before configure()
  // and before the reset after the host was lost. Throws, naming the host.
  void attach();
  // The host vanished since the last attach().
  bool lost() const;
  const HostSpec& host() const;
  // The host's process (a process host), or 0.
  pid_t host_pid() const;

  void configure(const Json& config, DeviceContext& ctx) override;
  void activate() override;
  void deactivate() override;
  DeviceDescription describe() const override;
  void execute(Instruction instruction, Completion done) override;
  void cancel(InstructionId id) override;
  void emergency_stop() override;
  std::optional<std::string> check(const Instruction& instruction) override;
  bool reset_fault() override;
  Json status() const override;
  void query_outcome(const Instruction& instruction, OutcomeAnswer answer) override;

  struct Impl;

 private:
  std::shared_ptr<Impl> impl_;
};

}  // namespace cellvisor::server::devhost
