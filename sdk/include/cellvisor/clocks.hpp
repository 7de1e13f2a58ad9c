// The two clocks of the SDK and the event loop that drives virtual time. The supervisor uses
// them, and so can any tool or test that runs devices on its own.
#pragma once

#include <boost/asio/io_context.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/steady_timer.hpp>
#include <cellvisor/clock.hpp>
#include <map>
#include <mutex>
#include <queue>
#include <unordered_map>
#include <vector>

namespace cellvisor {

// Real time: the steady clock, timers on Asio's steady_timer. Thread-safe: in real time each
// device schedules its timers from its own thread.
class RealClock final : public Clock {
 public:
  RealClock()
      : start_(std::chrono::steady_clock::now()), start_system_(std::chrono::system_clock::now()) {}

  TimePoint now() const override {
    return TimePoint(std::chrono::duration_cast<Duration>(std::chrono::steady_clock::now() - start_));
  }
  bool is_virtual() const override { return false; }

  TimerId schedule(TimePoint deadline, boost::asio::any_io_executor ex,
                   std::function<void()> fn) override {
    auto timer = std::make_shared<boost::asio::steady_timer>(ex);
    timer->expires_at(start_ + deadline.time_since_epoch());
    std::lock_guard lock(mutex_);
    const TimerId id = ++next_id_;
    timers_.emplace(id, timer);
    timer->async_wait([this, id, timer, fn = std::move(fn)](const boost::system::error_code& ec) {
      if (ec) return;  // cancelled
      {
        std::lock_guard erase_lock(mutex_);
        timers_.erase(id);
      }
      fn();
    });
    return id;
  }
  bool cancel(TimerId id) override {
    std::lock_guard lock(mutex_);
    auto it = timers_.find(id);
    if (it == timers_.end()) return false;
    it->second->cancel();
    timers_.erase(it);
    return true;
  }
  std::chrono::system_clock::time_point to_system(TimePoint t) const override {
    return start_system_ + std::chrono::duration_cast<std::chrono::system_clock::duration>(
                               t.time_since_epoch());
  }

 private:
  std::chrono::steady_clock::time_point start_;
  std::chrono::system_clock::time_point start_system_;
  std::mutex mutex_;
  std::unordered_map<TimerId, std::shared_ptr<boost::asio::steady_timer>> timers_;
  TimerId next_id_ = 0;
};

// Virtual time: the clock stands still while handlers are ready and jumps to the earliest
// deadline when none is. Timers with equal deadlines run in the order they were scheduled,
// so a simulation is deterministic. Not thread-safe: in virtual time the supervisor runs every
// device on its own thread (not a thread per device), so the loop below sees all the work there is.
class VirtualClock final : public Clock {
 public:
  explicit VirtualClock(std::chrono::system_clock::time_point epoch = std::chrono::system_clock::now())
      : epoch_(epoch) {}

  TimePoint now() const override { return now_; }
  bool is_virtual() const override { return true; }

  TimerId schedule(TimePoint deadline, boost::asio::any_io_executor ex,
                   std::function<void()> fn) override {
    const TimerId id = ++next_id_;
    if (deadline < now_) deadline = now_;
    queue_.push(Entry{deadline, id});
    pending_.emplace(id, Pending{std::move(ex), std::move(fn)});
    return id;
  }
  bool cancel(TimerId id) override { return pending_.erase(id) > 0; }
  std::chrono::system_clock::time_point to_system(TimePoint t) const override {
    return epoch_ + std::chrono::duration_cast<std::chrono::system_clock::duration>(
                        t.time_since_epoch());
  }

  bool has_pending() const { return !pending_.empty(); }

  // Called by advance() when no handler is ready and no timer is pending: nothing can happen
  // any more but outside input. A hook returns true when it posted work (the supervisor holds a
  // cell that waits for what can no longer come). Hooks run on the loop's thread.
  using IdleHook = std::function<bool()>;
  std::uint64_t add_idle_hook(IdleHook hook) {
    const std::uint64_t id = ++next_hook_;
    idle_hooks_.emplace(id, std::move(hook));
    return id;
  }
  void remove_idle_hook(std::uint64_t id) { idle_hooks_.erase(id); }

  // Moves the clock to the earliest pending deadline and posts every timer due then. With no
  // timer pending it asks the idle hooks instead. Returns false when nothing was posted.
  bool advance() {
    drop_cancelled();
    if (queue_.empty()) {
      bool posted = false;
      auto hooks = idle_hooks_;  // a hook may remove itself
      for (auto& [id, hook] : hooks) posted = hook() || posted;
      return posted;
    }
    now_ = queue_.top().deadline;
    while (!queue_.empty() && queue_.top().deadline == now_) {
      const TimerId id = queue_.top().id;
      queue_.pop();
      auto it = pending_.find(id);
      if (it == pending_.end()) continue;
      auto p = std::move(it->second);
      pending_.erase(it);
      boost::asio::post(p.ex, std::move(p.fn));
    }
    return true;
  }

 private:
  struct Entry {
    TimePoint deadline;
    TimerId id;
    bool operator>(const Entry& o) const {
      return deadline != o.deadline ? deadline > o.deadline : id > o.id;
    }
  };
  struct Pending {
    boost::asio::any_io_executor ex;
    std::function<void()> fn;
  };
  void drop_cancelled() {
    while (!queue_.empty() && !pending_.contains(queue_.top().id)) queue_.pop();
  }

  std::chrono::system_clock::time_point epoch_;
  TimePoint now_{};
  std::priority_queue<Entry, std::vector<Entry>, std::greater<>> queue_;
  std::unordered_map<TimerId, Pending> pending_;
  TimerId next_id_ = 0;
  std::map<std::uint64_t, IdleHook> idle_hooks_;
  std::uint64_t next_hook_ = 0;
};

// Runs io until it is stopped, in virtual time: every ready handler first, then the clock
// jumps to the next deadline; with nothing scheduled it waits for outside input (sockets,
// signals) as a real-time loop would.
inline void run_virtual(boost::asio::io_context& io, VirtualClock& clock) {
  auto guard = boost::asio::make_work_guard(io);
  while (!io.stopped()) {
    while (io.poll() > 0) {
    }
    if (io.stopped()) break;
    if (!clock.advance()) io.run_one();
  }
}

}  // namespace cellvisor
