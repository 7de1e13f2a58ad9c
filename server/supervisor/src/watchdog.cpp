#include <pthread.h>

#include <algorithm>
#include <cellvisor/server/watchdog.hpp>

namespace cellvisor::server {

Watchdog::Watchdog(std::chrono::nanoseconds limit) : limit_(limit) {
  thread_ = std::thread([this] { run(); });
  pthread_setname_np(thread_.native_handle(), "watchdog");
}

Watchdog::~Watchdog() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  cv_.notify_all();
  thread_.join();
}

std::uint64_t Watchdog::watch(CallMonitor& monitor, DeviceThread* thread, Report report) {
  std::lock_guard lock(mutex_);
  const auto id = next_id_++;
  watched_.emplace(id, Watched{&monitor, thread, std::move(report)});
  return id;
}

void Watchdog::unwatch(std::uint64_t id) {
  std::lock_guard lock(mutex_);
  watched_.erase(id);
}

// A tick of a tenth of the limit (at most 100 ms): an overrun is told at most a tick late, and
// a probe (one post per device per tick) costs nothing a device would notice.
void Watchdog::run() {
  const auto tick = std::clamp<std::chrono::nanoseconds>(limit_ / 10, std::chrono::milliseconds(1),
                                                         std::chrono::milliseconds(100));
  std::unique_lock lock(mutex_);
  while (!stopping_) {
    cv_.wait_for(lock, tick, [this] { return stopping_; });
    if (stopping_) break;
    for (auto& [id, w] : watched_) check(w);
  }
}

void Watchdog::check(Watched& w) {
  const auto now = std::chrono::steady_clock::now();
  if (auto r = w.monitor->running(); r && now - r->since >= limit_) {
    if (r->number != w.reported_call) {
      w.reported_call = r->number;
      w.report(r->call, now - r->since);
    }
    return;
  }
  if (!w.thread) return;
  if (auto age = w.thread->probe_age()) {
    if (*age >= limit_ && !w.probe_reported) {
      w.probe_reported = true;
      w.report("a handler of its own (a timer, I/O or completion)", *age);
    }
    return;
  }
  w.probe_reported = false;
  w.thread->probe();
}

}  // namespace cellvisor::server
