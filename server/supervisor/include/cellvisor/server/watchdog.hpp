// Times every call into the cell's devices from a thread of its own: a call (or, for a device on
// a thread of its own, any handler of the device) that has not returned within the limit is
// reported once, from the watchdog's thread, naming the call.
#pragma once

#include <cellvisor/server/device_thread.hpp>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <mutex>
#include <string>
#include <thread>

namespace cellvisor::server {

class Watchdog {
 public:
  using SteadyDuration = std::chrono::steady_clock::duration;
  // The call that overran ("execute()") and how long it has run. Runs on the watchdog's thread
  // with the watchdog locked: post, do not block.
  using Report = std::function<void(const std::string& call, SteadyDuration elapsed)>;

  explicit Watchdog(std::chrono::nanoseconds limit);
  ~Watchdog();
  Watchdog(const Watchdog&) = delete;
  Watchdog& operator=(const Watchdog&) = delete;

  std::chrono::nanoseconds limit() const { return limit_; }

  // Watches a device's calls; `thread` (may be null: a device on the supervisor's thread) is
  // probed for handlers the monitor does not see. Both must outlive unwatch().
  std::uint64_t watch(CallMonitor& monitor, DeviceThread* thread, Report report);
  // After this returns, nothing more is reported for the device.
  void unwatch(std::uint64_t id);

 private:
  struct Watched {
    CallMonitor* monitor;
    DeviceThread* thread;
    Report report;
    std::uint64_t reported_call = 0;  // the call number already told
    bool probe_reported = false;
  };
  void run();
  void check(Watched& w);

  std::chrono::nanoseconds limit_;
  std::mutex mutex_;
  std::condition_variable cv_;
  bool stopping_ = false;
  std::map<std::uint64_t, Watched> watched_;
  std::uint64_t next_id_ = 1;
  std::thread thread_;
};

}  // namespace cellvisor::server
