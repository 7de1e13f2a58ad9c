// A device's own thread: an io_context run by one thread, where every call into the device, its
// timers, its socket I/O and its completions run. A device that spins or blocks then holds only
// this thread, never the supervisor's; the supervisor posts calls here and the watchdog reads
// which one is running and since when.
#pragma once

#include <atomic>
#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/post.hpp>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

namespace cellvisor::server {

// Which call into a device is running and since when (steady clock). begin() and end() bracket
// every call the host makes; the watchdog reads running() from its own thread.
class CallMonitor {
 public:
  using SteadyClock = std::chrono::steady_clock;
  struct Running {
    std::string call;  // "execute()", "status()"
    SteadyClock::time_point since;
    std::uint64_t number = 0;  // counts calls, so the same overrun is told once
  };

  void begin(const char* call) {
    std::lock_guard lock(mutex_);
    call_ = call;
    since_ = SteadyClock::now();
    ++number_;
  }
  void end() {
    std::lock_guard lock(mutex_);
    call_ = nullptr;
  }
  std::optional<Running> running() const {
    std::lock_guard lock(mutex_);
    if (!call_) return std::nullopt;
    return Running{call_, since_, number_};
  }

 private:
  mutable std::mutex mutex_;
  const char* call_ = nullptr;  // string literals only
  SteadyClock::time_point since_{};
  std::uint64_t number_ = 0;
};

class DeviceThread {
 public:
  using SteadyClock = std::chrono::steady_clock;

  // Starts the thread; `name` is for its OS name (top, gdb) and the logs.
  explicit DeviceThread(const std::string& name);
  // Stops the loop and joins. A stuck thread must be buried instead (see bury()).
  ~DeviceThread();
  DeviceThread(const DeviceThread&) = delete;
  DeviceThread& operator=(const DeviceThread&) = delete;

  boost::asio::io_context::executor_type executor() { return io_.get_executor(); }
  CallMonitor& monitor() { return monitor_; }

  // Runs fn on the thread as the call `what` (a string literal), timed by monitor().
  template <class F>
  void post(const char* what, F&& fn) {
    boost::asio::post(io_, [this, what, fn = std::forward<F>(fn)]() mutable {
      monitor_.begin(what);
      struct End {
        CallMonitor& m;
        ~End() { m.end(); }
      } end{monitor_};
      fn();
    });
  }

  // Liveness beyond the host's own calls (a device's timer or I/O handler that never returns):
  // posts a no-op if none is outstanding, and tells how long the outstanding one has waited.
  void probe();
  std::optional<SteadyClock::duration> probe_age() const;

  // Stops the loop (handlers not yet run are dropped) and waits up to `grace` for the thread to
  // leave it. False if it did not: it is then stuck, and the caller must bury() this object.
  bool stop(std::chrono::milliseconds grace);

  // For a thread that will not return: it cannot be killed, so it is detached, and this object
  // (its io_context, which the thread still uses) is never destroyed. Reachable to the end, so
  // a leak checker does not report it.
  static void bury(std::unique_ptr<DeviceThread> t);

 private:
  boost::asio::io_context io_;
  boost::asio::executor_work_guard<boost::asio::io_context::executor_type> work_;
  CallMonitor monitor_;
  std::atomic<std::int64_t> probe_sent_{0};  // steady-clock ns of the outstanding probe; 0: none
  std::mutex exit_mutex_;
  std::condition_variable exit_cv_;
  bool exited_ = false;
  std::thread thread_;
};

// Keeps `p` (what a stuck thread may still use: its device, the device's context) alive until
// the process ends, reachable so a leak checker does not report it.
void keep_until_exit(std::shared_ptr<void> p);

// Keeps the shared library that holds `address` (a function of a plugin) loaded until the
// process ends, whatever dlclose() is called later: a stuck thread may still run its code.
void pin_library_of(const void* address);

}  // namespace cellvisor::server
