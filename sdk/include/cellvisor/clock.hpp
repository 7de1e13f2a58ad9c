// The one clock of a cell. Every wait of a device goes through it, so the same device code
// runs in real time against hardware and in virtual time as a discrete-event simulation.
#pragma once

#include <boost/asio/any_io_executor.hpp>
#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>

namespace cellvisor {

// Time of the cell: nanoseconds since the supervisor's clock started.
struct CellClock {
  using rep = std::int64_t;
  using period = std::nano;
  using duration = std::chrono::nanoseconds;
  using time_point = std::chrono::time_point<CellClock>;
  static constexpr bool is_steady = true;
};
using Duration = CellClock::duration;
using TimePoint = CellClock::time_point;
using TimerId = std::uint64_t;

// Seconds as a double, for logs, JSON and reports.
inline double to_seconds(Duration d) { return std::chrono::duration<double>(d).count(); }
inline double to_seconds(TimePoint t) { return to_seconds(t.time_since_epoch()); }
inline Duration from_seconds(double s) {
  return std::chrono::duration_cast<Duration>(std::chrono::duration<double>(s));
}

// RealClock may be used from any thread (each device has its own in real time); VirtualClock
// only from the supervisor's thread, where every device runs in virtual time.
class Clock {
 public:
  virtual ~Clock() = default;
  virtual TimePoint now() const = 0;
  // True when time only advances as the event loop jumps from deadline to deadline.
  virtual bool is_virtual() const = 0;
  // Calls fn on ex once the clock reaches deadline; a deadline in the past runs at once.
  virtual TimerId schedule(TimePoint deadline, boost::asio::any_io_executor ex,
                           std::function<void()> fn) = 0;
  // Returns false if the timer already ran or was cancelled.
  virtual bool cancel(TimerId id) = 0;
  // Wall-clock time corresponding to a cell time point (for journals and logs).
  virtual std::chrono::system_clock::time_point to_system(TimePoint t) const = 0;

  TimerId schedule_after(Duration d, boost::asio::any_io_executor ex, std::function<void()> fn) {
    return schedule(now() + d, std::move(ex), std::move(fn));
  }
};

// A one-shot timer owned by its user: destroying or restarting it cancels the pending call,
// so a callback never runs after its owner is gone.
class Timer {
 public:
  Timer(Clock& clock, boost::asio::any_io_executor ex) : clock_(&clock), ex_(std::move(ex)) {}
  Timer(const Timer&) = delete;
  Timer& operator=(const Timer&) = delete;
  ~Timer() { cancel(); }

  void start_at(TimePoint deadline, std::function<void()> fn) {
    cancel();
    auto armed = std::make_shared<bool>(true);
    armed_ = armed;
    id_ = clock_->schedule(deadline, ex_, [armed, fn = std::move(fn)] {
      if (!*armed) return;
      *armed = false;
      fn();
    });
  }
  void start_after(Duration d, std::function<void()> fn) { start_at(clock_->now() + d, std::move(fn)); }
  void cancel() {
    if (armed_ && *armed_) {
      *armed_ = false;
      clock_->cancel(id_);
    }
    armed_.reset();
  }
  bool pending() const { return armed_ && *armed_; }

 private:
  Clock* clock_;
  boost::asio::any_io_executor ex_;
  std::shared_ptr<bool> armed_;
  TimerId id_ = 0;
};

}  // namespace cellvisor
