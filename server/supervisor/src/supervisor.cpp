#include <spdlog/spdlog.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <charconv>
#include <boost/asio/post.hpp>
#include <boost/asio/strand.hpp>
#include <cellvisor/clocks.hpp>
#include <cellvisor/server/device_settings.hpp>
#include <cellvisor/device_json.hpp>
#include <cellvisor/server/device_thread.hpp>
#include <cellvisor/server/devhost/hosted_device.hpp>
#include <cellvisor/server/devhost/link.hpp>
#include <cellvisor/server/json_schema.hpp>
#include <cellvisor/server/supervisor.hpp>
#include <condition_variable>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <mutex>
#include <set>

namespace cellvisor::server {

using packml::Command;
using packml::Mode;
using packml::State;

// ---------------------------------------------------------------------------------------------
// The way back from a device to the supervisor's thread: what a device reports (completion,
// event, fault) is posted through it. Closed when the device is destroyed or abandoned; from
// then on nothing it sends arrives, even a handler already queued.
struct Supervisor::Outbox : std::enable_shared_from_this<Outbox> {
  explicit Outbox(boost::asio::io_context& io) : io_(io) {}

  template <class F>
  void post(F f) {
    std::lock_guard lock(mutex_);
    if (!open_) return;
    boost::asio::post(io_, [self = shared_from_this(), f = std::move(f)]() mutable {
      if (self->is_open()) f();
    });
  }
  void close() {
    std::lock_guard lock(mutex_);
    open_ = false;
  }
  bool is_open() {
    std::lock_guard lock(mutex_);
    return open_;
  }

 private:
  boost::asio::io_context& io_;
  std::mutex mutex_;
  bool open_ = true;
};

struct Supervisor::DeviceSlot {
  DeviceSpec spec;
  DevicePtr device{nullptr, nullptr};
  std::unique_ptr<DeviceThread> thread;  // null: the device runs on the supervisor's thread
  CallMonitor direct_monitor;            // the calls of a device without a thread
  std::shared_ptr<Outbox> outbox;
  std::uint64_t watch_id = 0;
  bool abandoned = false;
  std::string abandoned_why;
  std::map<std::uint64_t, std::function<void(Json)>>
      status_waiters;  // device.status not yet answered
  std::uint64_t next_status = 1;
  std::unique_ptr<Context> context;
  devhost::HostedDevice* hosted = nullptr;  // the device, when it runs in a device host
  std::string host;                         // its "host" ("process", "dds:<name>"), or ""

  CallMonitor& monitor() { return thread ? thread->monitor() : direct_monitor; }
  LifecycleState state = LifecycleState::unconfigured;
  DeviceDescription description;
  std::string fault;
  // Faulted by a fault routed into the net: the recovery sub-net brings it back (reset_fault);
  // until then no other task starts on it, not even after Clear or a restart.
  bool recovering = false;
  std::string recovering_code;  // the code of the fault it recovers from
  std::uint64_t steps = 0;
  Duration busy{};
  int running = 0;
  TimePoint busy_since{};
  bool stopping = false;  // emergency_stop() posted to its thread and not yet returned
  // A lost host is brought back (attach()) on a thread of its own, kept for the next time: the
  // first message to a new host opens Fast DDS's shared-memory port to it from the sending
  // thread, and that port is taken for dead when the thread ends. Unwatched, since attach() is
  // bounded by the host's attach timeout; after `device`, so that it is joined first.
  std::unique_ptr<DeviceThread> attacher;
  bool attaching = false;
  std::optional<std::string> attach_error;  // the last attach's failure, not yet reported
  std::vector<std::function<void()>> attach_waiters;
};

struct Supervisor::Step {
  InstructionId id = 0;
  petri::TransitionId transition = 0;  // meaningless for manual instructions
  bool manual = false;
  DeviceSlot* device = nullptr;
  std::string instruction;
  TimePoint started{};
  std::vector<int> workpieces;
  std::unique_ptr<Timer> timeout;
  std::function<void(Outcome)> manual_done;
};

// Called from the device's thread. It keeps what it needs (name, outbox) as copies: an
// abandoned device's context outlives its slot.
class Supervisor::Context final : public DeviceContext, public Logger {
 public:
  Context(Supervisor& sup, DeviceSlot& slot, const Cell& cell)
      : sup_(sup),
        slot_(slot),
        name_(slot.spec.name),
        outbox_(slot.outbox),
        cell_(&cell),
        executor_(slot.thread ? boost::asio::any_io_executor(slot.thread->executor())
                              : boost::asio::any_io_executor(boost::asio::make_strand(sup.io_))) {}

  // The cell whose paths and frames the device sees, once a reloaded cell has moved in place.
  void bind(const Cell& cell) { cell_ = &cell; }

  const std::string& name() const override { return name_; }
  boost::asio::any_io_executor executor() override { return executor_; }
  Clock& clock() override { return sup_.clock_; }
  Logger& logger() override { return *this; }
  void emit(std::string_view event, Json data) override {
    outbox_->post([&sup = sup_, &slot = slot_, e = std::string(event),
                   d = std::move(data)]() mutable { sup.on_device_event(slot, e, std::move(d)); });
  }
  void fault(std::string code, std::string message) override {
    outbox_->post([&sup = sup_, &slot = slot_, code = std::move(code),
                   message = std::move(message)] { sup.on_device_fault(slot, code, message); });
  }
  std::filesystem::path resolve_path(std::string_view path) const override {
    return cell_->resolve(path);
  }
  std::optional<Json> frame(std::string_view name) const override {
    auto it = cell_->frames.find(std::string(name));
    if (it == cell_->frames.end()) return std::nullopt;
    return *it;
  }
  void log(LogLevel level, std::string_view message) override {
    static constexpr spdlog::level::level_enum map[] = {spdlog::level::trace, spdlog::level::debug,
                                                        spdlog::level::info, spdlog::level::warn,
                                                        spdlog::level::err};
    spdlog::log(map[static_cast<int>(level)], "[{}] {}", name_, message);
  }

 private:
  Supervisor& sup_;
  DeviceSlot& slot_;
  const std::string name_;
  std::shared_ptr<Outbox> outbox_;
  const Cell* cell_;
  boost::asio::any_io_executor executor_;
};

// ---------------------------------------------------------------------------------------------
Json Event::to_json() const {
  Json j = data;
  j["seq"] = seq;
  j["time"] = to_seconds(time);
  j["kind"] = kind;
  return j;
}

Json RunStatistics::to_json() const {
  Json d = Json::array();
  const double span = to_seconds(makespan);
  for (const auto& s : devices)
    d.push_back({{"device", s.device},
                 {"steps", s.steps},
                 {"busy_s", to_seconds(s.busy)},
                 {"utilisation", span > 0 ? to_seconds(s.busy) / span : 0.0}});
  return {{"workpieces_done", workpieces_done},     {"makespan_s", span},
          {"mean_cycle_s", to_seconds(mean_cycle)}, {"steps_completed", steps_completed},
          {"steps_failed", steps_failed},           {"devices", d}};
}

Supervisor::Supervisor(boost::asio::io_context& io, Clock& clock, const PluginRegistry& plugins,
                       Cell cell, SupervisorOptions options)
    : io_(io),
      clock_(clock),
      plugins_(plugins),
      options_(options),
      threads_(!clock.is_virtual() && options.device_threads.value_or(true)),
      watchdog_(std::make_unique<Watchdog>(options.watchdog)),
      cell_(std::move(cell)),
      alive_(std::make_shared<bool>(true)) {
  reset_net();
  // In virtual time the loop knows when nothing is left to happen: no handler ready, no timer
  // pending. A run that waits then can never go on by itself, so it holds at once and says why.
  if (auto* v = dynamic_cast<VirtualClock*>(&clock_)) {
    virtual_clock_ = v;
    idle_hook_ = v->add_idle_hook([this] {
      if (!stuck()) return false;
      std::weak_ptr<bool> alive = alive_;
      boost::asio::post(io_, [this, alive] {
        if (alive.lock() && stuck())
          enter(State::Holding,
                "nothing can happen any more: no step is running, no timer is pending and no "
                "transition can fire; " +
                    waiting_description());
      });
      return true;
    });
  }
}

Supervisor::~Supervisor() {
  if (virtual_clock_) virtual_clock_->remove_idle_hook(idle_hook_);
  alive_.reset();
  steps_.clear();
  // Devices go before their contexts, while the plugin libraries are still loaded.
  for (auto& d : devices_) retire(*d);
  devices_.clear();
  watchdog_.reset();
}

static std::string seconds_text(std::chrono::nanoseconds d) {
  return fmt::format("{:.3g} s", to_seconds(d));
}

// Runs one call into a device and waits for it. f must capture by value only: after the
// watchdog gives up on it, it may still run (or return) when the caller is long gone.
template <class F>
Supervisor::CallResult Supervisor::run_call(DeviceSlot& slot, const char* what, F f) {
  if (!slot.thread) {
    CallResult r{true, nullptr};
    slot.direct_monitor.begin(what);
    try {
      f();
    } catch (...) {
      r.error = std::current_exception();
    }
    slot.direct_monitor.end();
    return r;
  }
  struct Shared {
    std::mutex mutex;
    std::condition_variable cv;
    bool done = false;
    std::exception_ptr error;
  };
  auto shared = std::make_shared<Shared>();
  slot.thread->post(what, [shared, f = std::move(f)]() mutable {
    std::exception_ptr error;
    try {
      f();
    } catch (...) {
      error = std::current_exception();
    }
    std::lock_guard lock(shared->mutex);
    shared->done = true;
    shared->error = error;
    shared->cv.notify_all();
  });
  // The same rule as the watchdog's: the call running on the device's thread (ours, or one
  // before it) overran the limit. A call merely queued behind slow ones is waited for.
  const auto limit = options_.watchdog;
  const auto slice = std::clamp<std::chrono::nanoseconds>(limit / 20, std::chrono::milliseconds(1),
                                                          std::chrono::milliseconds(50));
  std::unique_lock lock(shared->mutex);
  for (;;) {
    if (shared->cv.wait_for(lock, slice, [&] { return shared->done; }))
      return {true, shared->error};
    const auto now = std::chrono::steady_clock::now();
    std::optional<std::pair<std::string, std::chrono::nanoseconds>> overdue;
    if (auto running = slot.thread->monitor().running(); running && now - running->since >= limit)
      overdue.emplace(running->call, now - running->since);
    else if (auto age = slot.thread->probe_age(); !running && age && *age >= limit)
      overdue.emplace("a handler of its own (a timer, I/O or completion)", *age);
    if (overdue) {
      lock.unlock();
      abandon(slot, overdue->first, overdue->second);
      return {false, nullptr};
    }
  }
}

// Calls into a device and waits for it; anything it throws becomes a device fault.
template <class F>
bool Supervisor::guarded(DeviceSlot& slot, const char* what, F&& f) {
  if (slot.abandoned || !slot.device) return false;
  auto r = run_call(slot, what, std::forward<F>(f));
  if (!r.returned) return false;
  if (!r.error) return true;
  try {
    std::rethrow_exception(r.error);
  } catch (const ConfigError& e) {
    throw;
  } catch (const std::exception& e) {
    on_device_fault(slot, "exception", std::string(what) + " threw: " + e.what());
  } catch (...) {
    on_device_fault(slot, "exception", std::string(what) + " threw a non-standard exception");
  }
  return false;
}

// Calls into a device without waiting (execute, cancel, emergency stop). What it throws becomes
// a device fault on the supervisor's thread, followed by on_throw. On the supervisor's thread
// (virtual time) this is guarded() as it always was, so the order of events does not change.
template <class F>
void Supervisor::post_call(DeviceSlot& slot, const char* what, F f,
                           std::function<void()> on_throw) {
  if (slot.abandoned || !slot.device) return;
  if (!slot.thread) {
    if (!guarded(slot, what, std::move(f)) && on_throw) on_throw();
    return;
  }
  slot.thread->post(what, [this, &slot, outbox = slot.outbox, what, f = std::move(f),
                           on_throw = std::move(on_throw)]() mutable {
    std::string error;
    try {
      f();
      return;
    } catch (const std::exception& e) {
      error = std::string(what) + " threw: " + e.what();
    } catch (...) {
      error = std::string(what) + " threw a non-standard exception";
    }
    outbox->post([this, &slot, error = std::move(error), on_throw = std::move(on_throw)] {
      on_device_fault(slot, "exception", error);
      if (on_throw) on_throw();
    });
  });
}

// The e-stop of one device. On a device thread, the slot is `stopping` until emergency_stop()
// has returned (or thrown, or the watchdog abandoned the device), so that Aborted means every
// device has taken it.
void Supervisor::emergency_stop(DeviceSlot& slot) {
  if (slot.abandoned || !slot.device) return;
  if (!slot.thread) {
    guarded(slot, "emergency_stop()", [dev = slot.device.get()] { dev->emergency_stop(); });
    return;
  }
  slot.stopping = true;
  auto stopped = [this, &slot] {
    slot.stopping = false;
    schedule_pump();
  };
  post_call(
      slot, "emergency_stop()",
      [dev = slot.device.get(), outbox = slot.outbox, stopped] {
        dev->emergency_stop();
        outbox->post(stopped);
      },
      stopped);
}

// A device whose call did not return in time. A thread cannot be killed safely, so the device is
// left where it is: it gets no more calls, what it reports is dropped, its running steps fail
// with `watchdog`, and its thread, device object and plugin library stay until the process ends.
void Supervisor::abandon(DeviceSlot& slot, const std::string& call,
                         std::chrono::nanoseconds elapsed) {
  if (slot.abandoned) return;
  slot.abandoned = true;
  slot.stopping = false;
  schedule_pump();
  slot.outbox->close();
  watchdog_->unwatch(slot.watch_id);
  slot.watch_id = 0;
  const std::string message =
      call + " did not return within " + seconds_text(options_.watchdog) + " (" +
      seconds_text(elapsed) +
      " so far); the device is abandoned: no more calls go to it and its thread is left "
      "behind (restart cellvisord or reload the cell to get it back)";
  slot.abandoned_why = call + " did not return within " + seconds_text(options_.watchdog);
  spdlog::error("[{}] watchdog: {}", slot.spec.name, message);
  on_device_fault(slot, "watchdog", message);
  answer_status_waiters(slot, "status() not answered: the device was abandoned by the watchdog");
  std::vector<InstructionId> running;
  for (const auto& [id, step] : steps_)
    if (step->device == &slot) running.push_back(id);
  for (auto id : running)
    on_step_done(id, Outcome::failure("watchdog", "device " + slot.spec.name +
                                                      " abandoned: " + slot.abandoned_why));
}

void Supervisor::answer_status_waiters(DeviceSlot& slot, const std::string& why) {
  auto waiters = std::move(slot.status_waiters);
  slot.status_waiters.clear();
  for (auto& [id, done] : waiters) done(status_json(slot, {{"error", why}}));
}

std::vector<std::string> Supervisor::abandoned_devices() const {
  std::vector<std::string> out;
  for (const auto& d : devices_)
    if (d->abandoned) out.push_back(d->spec.name + ": " + d->abandoned_why);
  return out;
}

// The end of a slot: its thread stopped and joined, then the device, then its context. A thread
// that does not stop is stuck: it and everything it may still touch are kept until exit.
void Supervisor::retire(DeviceSlot& slot) {
  if (slot.outbox) slot.outbox->close();
  slot.attacher.reset();  // joined: an attach() still running ends within its attach timeout
  if (slot.watch_id) watchdog_->unwatch(slot.watch_id);
  slot.watch_id = 0;
  if (alive_)
    answer_status_waiters(slot, "status() not answered: the device was removed");
  else
    slot.status_waiters.clear();  // the supervisor is going: nobody is left to answer
  if (slot.thread && !slot.abandoned &&
      !slot.thread->stop(
          std::chrono::duration_cast<std::chrono::milliseconds>(options_.watchdog))) {
    slot.abandoned = true;
    slot.abandoned_why = "its thread did not stop within " + seconds_text(options_.watchdog);
  }
  if (!slot.abandoned) {
    slot.device.reset();
    slot.context.reset();
    slot.thread.reset();
    return;
  }
  spdlog::warn(
      "[{}] abandoned ({}): its thread is left running; the device and its plugin stay loaded "
      "until exit",
      slot.spec.name, slot.abandoned_why);
  if (slot.device) {
    // The plugin's own destroy function says which library the device's code is in.
    const void* code = nullptr;
    auto destroy = slot.device.get_deleter();
    static_assert(sizeof destroy == sizeof code);
    std::memcpy(&code, &destroy, sizeof code);
    pin_library_of(code);
  }
  keep_until_exit(std::shared_ptr<void>(std::move(slot.device)));
  keep_until_exit(std::shared_ptr<void>(std::move(slot.context)));
  DeviceThread::bury(std::move(slot.thread));
}

std::vector<Diagnostic> Supervisor::prepare() {
  return create_devices(cell_, devices_);
}

// A device in a device host: a HostedDevice stands in for the plugin's device. The host is
// started (process) or found (dds) first, on this thread and outside the watchdog (it may take
// a while), then configured through the proxy as any device.
void Supervisor::create_hosted(const Cell& cell, DeviceSlot& slot, DeviceCheckInput& input) {
  const DeviceSpec& spec = slot.spec;
  const std::string file = cell.file.string();
  const std::string ptr = "/devices/" + pointer_token(spec.name);
  const std::string at = spec.host.empty() ? ptr : ptr + "/host";
  const std::string how =
      spec.host.empty() ? "\"process\" (cellvisord --isolate-plugins)" : "\"" + spec.host + "\"";
  auto refuse = [&](std::string pointer, std::string message) {
    input.device_errors.push_back({file, std::move(pointer), std::move(message)});
    slot.state = LifecycleState::fault;
  };
  const bool dds = slot.host.rfind("dds:", 0) == 0;
  if (!options_.hosting.contact ||
      (slot.host != "process" && (!dds || !devhost::check_host_name(slot.host.substr(4)).empty())))
    return;  // not asked now, or a host the cell schema has refused already
  if (clock_.is_virtual()) {
    refuse(at, "device \"" + spec.name + "\" runs in a device host (" + how +
                   "), and a hosted device runs in real time only: its host keeps the wall "
                   "clock; run the cell without --virtual-time, or the device in cellvisord");
    return;
  }
  devhost::HostSpec h;
  h.device = spec.name;
  h.domain = options_.hosting.domain;
  h.lease = options_.hosting.lease;
  h.attach_timeout = options_.hosting.attach_timeout;
  h.watchdog = std::chrono::duration_cast<std::chrono::milliseconds>(options_.watchdog);
  // The proxy's calls wait for the host well within the watchdog's limit.
  h.reply_timeout = std::max(std::chrono::milliseconds(10), h.watchdog / 2);
  const bool known = plugins_.has_type(spec.type);
  if (slot.host == "process") {
    if (!known) {
      std::string types;
      for (const auto& t : plugins_.types()) types += (types.empty() ? "" : ", ") + t;
      refuse(ptr + "/type", "no plugin provides device type \"" + spec.type +
                                "\" for its process host (loaded types: " +
                                (types.empty() ? "none" : types) + ")");
      return;
    }
    h.kind = devhost::HostSpec::Kind::process;
    // Unique on the machine while this cellvisord runs; a host name has at most 64 characters.
    std::string device = spec.name;
    if (device.size() > 40)
      device = device.substr(0, 32) + fmt::format("{:08x}", std::hash<std::string>{}(spec.name) & 0xffffffffu);
    static std::atomic<unsigned> hosts_started{0};  // a reloaded cell's hosts get new names
    h.name = "cellvisord-" + std::to_string(::getpid()) + "-" + std::to_string(++hosts_started) +
             "-" + device;
    h.program = options_.hosting.program;
    h.plugin = plugins_.plugin_of(spec.type).file;
    if (!options_.hosting.log_dir.empty()) h.log = options_.hosting.log_dir / (spec.name + ".log");
  } else {
    h.kind = devhost::HostSpec::Kind::dds;
    h.name = slot.host.substr(4);
  }
  h.partition = cell.dds.partition;
  // Settings are checked here when this cellvisord knows the type, else by the host.
  Json config = spec.config;
  if (known) {
    CheckedSettings settings =
        check_device_settings(file, spec, plugins_.settings_schema(spec.type));
    if (!settings.diagnostics.empty()) {
      for (auto& d : settings.diagnostics) input.device_errors.push_back(std::move(d));
      slot.state = LifecycleState::fault;
      return;
    }
    config = std::move(settings.config);
  }
  slot.spec.config = config;
  try {
    auto proxy = std::make_unique<devhost::HostedDevice>(h, spec.type, cell.frames, cell.directory());
    slot.hosted = proxy.get();
    slot.device = DevicePtr(proxy.release(), [](Device* d) { delete d; });
    slot.hosted->attach();
    auto description = std::make_shared<DeviceDescription>();
    auto r = run_call(slot, "configure()",
                      [dev = slot.device.get(), ctx = slot.context.get(), config, description] {
                        dev->configure(config, *ctx);
                        *description = dev->describe();
                      });
    if (!r.returned) throw std::runtime_error(slot.abandoned_why);
    if (r.error) std::rethrow_exception(r.error);
    slot.description = *description;
    slot.state = LifecycleState::inactive;
    input.described.emplace(spec.name, slot.description);
    spdlog::info("[{}] runs in {} on DDS domain {}", spec.name, devhost::describe_host(h),
                 h.domain);
  } catch (const ConfigError& e) {
    refuse(ptr + e.pointer(), e.what());
  } catch (const std::exception& e) {
    refuse(at, "device \"" + spec.name + "\" (" + spec.type + ", host " + how +
                   ") could not be configured: " + e.what());
  }
}

std::vector<Diagnostic> Supervisor::create_devices(
    const Cell& cell, std::vector<std::unique_ptr<DeviceSlot>>& devices) {
  DeviceCheckInput input;
  const std::string file = cell.file.string();
  for (const auto& spec : cell.devices) {
    auto slot = std::make_unique<DeviceSlot>();
    slot->spec = spec;
    slot->outbox = std::make_shared<Outbox>(io_);
    if (threads_) slot->thread = std::make_unique<DeviceThread>(spec.name);
    slot->context = std::make_unique<Context>(*this, *slot, cell);
    {
      DeviceSlot* s = slot.get();
      auto report = [this, s, outbox = slot->outbox](const std::string& call,
                                                     Watchdog::SteadyDuration elapsed) {
        if (!threads_) {
          // The device runs on the supervisor's thread, which is the one stuck: say so, nothing
          // more.
          spdlog::error(
              "[{}] watchdog: {} has not returned after {}; the device runs on the supervisor's "
              "thread "
              "(virtual time), so the cell cannot answer until it does",
              s->spec.name, call, seconds_text(elapsed));
          return;
        }
        outbox->post([this, s, call, elapsed] { abandon(*s, call, elapsed); });
      };
      slot->watch_id = watchdog_->watch(slot->monitor(), slot->thread.get(), std::move(report));
    }
    const std::string ptr = "/devices/" + pointer_token(spec.name);
    slot->host = spec.host.empty() && options_.hosting.isolate_all ? "process" : spec.host;
    if (!slot->host.empty()) {
      create_hosted(cell, *slot, input);
      devices.push_back(std::move(slot));
      continue;
    }
    if (!plugins_.has_type(spec.type)) {
      std::string known;
      for (const auto& t : plugins_.types()) known += (known.empty() ? "" : ", ") + t;
      input.device_errors.push_back({file, ptr + "/type",
                                     "no plugin provides device type \"" + spec.type +
                                         "\" (loaded types: " + (known.empty() ? "none" : known) +
                                         ")"});
      devices.push_back(std::move(slot));
      continue;
    }
    // Settings the type's schema refuses never reach configure(); every mistake is told.
    CheckedSettings settings =
        check_device_settings(file, spec, plugins_.settings_schema(spec.type));
    if (!settings.diagnostics.empty()) {
      for (auto& d : settings.diagnostics) input.device_errors.push_back(std::move(d));
      slot->state = LifecycleState::fault;
      devices.push_back(std::move(slot));
      continue;
    }
    slot->spec.config = settings.config;
    try {
      slot->device = plugins_.create(spec.type);
      auto description = std::make_shared<DeviceDescription>();
      auto r = run_call(*slot, "configure()",
                        [dev = slot->device.get(), ctx = slot->context.get(),
                         config = std::move(settings.config), description] {
                          dev->configure(config, *ctx);
                          *description = dev->describe();
                        });
      if (!r.returned) throw std::runtime_error(slot->abandoned_why);
      if (r.error) std::rethrow_exception(r.error);
      slot->description = *description;
      slot->state = LifecycleState::inactive;
      input.described.emplace(spec.name, slot->description);
    } catch (const ConfigError& e) {
      input.device_errors.push_back({file, ptr + e.pointer(), e.what()});
      slot->state = LifecycleState::fault;
    } catch (const std::exception& e) {
      input.device_errors.push_back({file, ptr,
                                     "device \"" + spec.name + "\" (" + spec.type +
                                         ") could not be configured: " + e.what()});
      slot->state = LifecycleState::fault;
    } catch (...) {
      input.device_errors.push_back({file, ptr,
                                     "device \"" + spec.name + "\" (" + spec.type +
                                         ") could not be configured: a non-standard exception"});
      slot->state = LifecycleState::fault;
    }
    devices.push_back(std::move(slot));
  }
  // On the device's own thread and under its watchdog, as configure() ran.
  input.check_instruction = [this, &devices](
                                const std::string& name,
                                const Instruction& instruction) -> std::optional<std::string> {
    for (auto& slot : devices) {
      if (slot->spec.name != name || !slot->device || slot->state != LifecycleState::inactive)
        continue;
      auto answer = std::make_shared<std::optional<std::string>>();
      auto r = run_call(*slot, "check()", [dev = slot->device.get(), instruction, answer] {
        *answer = dev->check(instruction);
      });
      if (!r.returned) return slot->abandoned_why;
      if (r.error) {
        try {
          std::rethrow_exception(r.error);
        } catch (const std::exception& e) {
          return std::string("check() threw: ") + e.what();
        } catch (...) {
          return std::string("check() threw a non-standard exception");
        }
      }
      return *answer;
    }
    return std::nullopt;
  };
  auto out = std::move(input.device_errors);
  for (auto& d : check_bindings(cell, input)) out.push_back(std::move(d));
  return out;
}

// Devices go before their contexts (a device may use its context until it is destroyed).
void Supervisor::destroy_devices(std::vector<std::unique_ptr<DeviceSlot>>& slots) {
  for (auto& d : slots) retire(*d);
  slots.clear();
}

// No batch is under way: the states in which the cell may be replaced or a new run begun.
static bool between_runs(packml::State s) {
  return s == packml::State::Idle || s == packml::State::Stopped || s == packml::State::Complete ||
         s == packml::State::Aborted;
}

std::optional<std::string> Supervisor::reload_refusal() const {
  if (!between_runs(state_))
    return std::string("the cell cannot be reloaded in state ") + packml::to_string(state_) +
           " (only in Idle, Stopped, Complete or Aborted)";
  if (!steps_.empty())
    return std::string("the cell cannot be reloaded while a manual instruction runs");
  return std::nullopt;
}

ReloadResult Supervisor::reload(Cell cell, Json analysis) {
  ReloadResult r;
  auto done = [&] {
    r.state = state_;
    r.generation = generation_;
    return r;
  };
  if (auto why = reload_refusal()) {
    r.error = *why;
    return done();
  }
  std::vector<std::unique_ptr<DeviceSlot>> fresh;
  r.diagnostics = create_devices(cell, fresh);
  if (!r.diagnostics.empty()) {
    destroy_devices(fresh);
    return done();
  }
  // The old devices are let go as at shutdown. A failure here is only logged: the device is
  // destroyed next, and its fault must not move the new cell.
  for (auto& d : devices_) {
    if (!d->device || d->abandoned || d->state != LifecycleState::active) continue;
    auto call = run_call(*d, "deactivate()", [dev = d->device.get()] { dev->deactivate(); });
    if (!call.returned) continue;  // abandoned, and said so
    if (!call.error) {
      set_device_state(*d, LifecycleState::inactive);
      continue;
    }
    try {
      std::rethrow_exception(call.error);
    } catch (const std::exception& e) {
      spdlog::warn("[{}] deactivate() threw while the cell was reloaded: {}", d->spec.name,
                   e.what());
    } catch (...) {
      spdlog::warn("[{}] deactivate() threw a non-standard exception while the cell was reloaded",
                   d->spec.name);
    }
  }
  destroy_devices(devices_);
  devices_ = std::move(fresh);
  const std::string previous = cell_.name;
  cell_ = std::move(cell);
  for (auto& d : devices_) d->context->bind(cell_);
  analysis_ = std::move(analysis);
  ++generation_;
  reset_net();  // steps kept to be sent again belonged to the old net: they go with it
  spdlog::info(
      "cell \"{}\" reloaded from {} (generation {}): {} devices, {} places, {} transitions",
      cell_.name, cell_.file.string(), generation_, cell_.devices.size(), cell_.net.place_count(),
      cell_.net.transition_count());
  publish("cell.reloaded", {{"cell", cell_.name},
                            {"previous", previous},
                            {"generation", generation_},
                            {"file", cell_.file.string()},
                            {"parameters", cell_.parameters}});
  // Straight to Idle (or Stopped, naming a device that would not activate) before the caller
  // answers, so a Start sent right after the reply is valid.
  enter(State::Resetting, "cell.reload");
  check_state_complete();
  r.ok = true;
  return done();
}

std::optional<std::string> Supervisor::new_run_refusal() const {
  if (!between_runs(state_))
    return std::string(
               "a new run can begin only in Idle, Stopped, Complete or Aborted; the cell is ") +
           packml::to_string(state_) + " (stop or abort it first)";
  if (!steps_.empty()) return std::string("a new run cannot begin while a manual instruction runs");
  if (!recording_error_.empty()) return unrecorded_refusal("a new run");
  return std::nullopt;
}

CommandResult Supervisor::new_run(const std::string& by) {
  if (auto why = new_run_refusal()) return {false, *why, state_};
  std::int64_t run = run_ + 1;
  if (run_hook_) {
    try {
      run = run_hook_(cell_);
    } catch (const std::exception& e) {
      return {false, std::string("a new run cannot begin: ") + e.what(), state_};
    }
  }
  const std::int64_t previous = run_;
  run_ = run;
  reset_net();  // the initial marking; interrupted steps and statistics of the old run go
  Json d = {{"run", run_},
            {"previous", previous},
            {"cell", cell_.name},
            {"parameters", cell_.parameters}};
  if (!by.empty()) d["by"] = by;
  publish("run", std::move(d));
  spdlog::info("run {} of {} begins (new run{})", run_, cell_.name, by.empty() ? "" : " by " + by);
  // Straight to Idle before the caller answers, so a Start sent right after the reply is valid.
  enter(State::Resetting, "cell.new_run");
  check_state_complete();
  return {true, {}, state_};
}

bool Supervisor::activate(DeviceSlot& slot) {
  if (!slot.device || slot.abandoned) return false;
  if (slot.state == LifecycleState::active) return true;
  if (slot.state == LifecycleState::fault) {
    if (slot.hosted && slot.hosted->lost()) {
      // The operator's reset brings a lost host back: started again (process) or found again
      // (dds), configured again if it was restarted. That takes up to the attach timeout, so it
      // runs on a thread of its own and the supervisor answers meanwhile: the caller sees
      // `attaching` and is called again once it is done (schedule_pump, attach_waiters).
      if (slot.attaching) return false;
      if (slot.attach_error) {
        slot.fault = "host_lost: " + *slot.attach_error;
        slot.attach_error.reset();
        spdlog::error("[{}] {}", slot.spec.name, slot.fault);
        return false;
      }
      start_attach(slot);
      return false;
    }
    auto cleared = std::make_shared<bool>(false);
    if (!guarded(slot, "reset_fault()",
                 [dev = slot.device.get(), cleared] { *cleared = dev->reset_fault(); }) ||
        !*cleared)
      return false;
    set_device_state(slot, LifecycleState::inactive);
  }
  if (guarded(slot, "activate()", [dev = slot.device.get()] { dev->activate(); }) &&
      slot.state != LifecycleState::fault) {
    set_device_state(slot, LifecycleState::active);
    return true;
  }
  return false;
}

void Supervisor::start_attach(DeviceSlot& slot) {
  if (!slot.attacher) slot.attacher = std::make_unique<DeviceThread>(slot.spec.name + "-attach");
  slot.attaching = true;
  slot.fault = "host_lost: its host is being brought back";
  spdlog::info("[{}] bringing back {}", slot.spec.name, devhost::describe_host(slot.hosted->host()));
  slot.attacher->post("attach()", [this, &slot, hosted = slot.hosted, outbox = slot.outbox] {
    std::optional<std::string> error;
    try {
      hosted->attach();
    } catch (const std::exception& e) {
      error = e.what();
    } catch (...) {
      error = "attach() threw a non-standard exception";
    }
    outbox->post([this, &slot, error = std::move(error)] {
      slot.attaching = false;
      slot.attach_error = error;
      if (!error) slot.fault.clear();
      auto waiters = std::move(slot.attach_waiters);
      slot.attach_waiters.clear();
      for (auto& w : waiters) w();
      schedule_pump();
    });
  });
}

// The supervisor's own instruction: the device's reset_fault(), then activate() again. What
// those calls throw faults the device and may end this step already: only its id is used. A lost
// host is brought back first; the step goes on when that is done.
void Supervisor::reset_fault_step(DeviceSlot& slot, InstructionId id) {
  bool cleared = false;
  if (slot.state == LifecycleState::fault) {
    cleared = activate(slot);
    if (!cleared && slot.attaching) {
      slot.attach_waiters.push_back([this, &slot, id] {
        if (steps_.count(id)) reset_fault_step(slot, id);
      });
      return;
    }
  } else {
    auto ok = std::make_shared<bool>(false);
    cleared = guarded(slot, "reset_fault()",
                      [dev = slot.device.get(), ok] { *ok = dev->reset_fault(); }) &&
              *ok && activate(slot);
  }
  if (cleared) {
    slot.recovering = false;
    slot.fault.clear();
    on_step_done(id, Outcome::success({{"state", to_string(slot.state)}}));
  } else {
    on_step_done(id, Outcome::failure("fault_not_cleared",
                                      "device \"" + slot.spec.name + "\" still reports a fault" +
                                          (slot.fault.empty() ? "" : ": " + slot.fault)));
  }
}

void Supervisor::bring_up() {
  enter(State::Resetting, "bring-up");
}

void Supervisor::shut_down() {
  // Stopping cancels the running steps; their completions would only arrive after the loop
  // ends, so they are recorded as cancelled here (and kept to be sent again).
  if (packml::on_command(state_, Command::Stop)) enter(State::Stopping, "shutdown");
  auto running = std::move(steps_);
  steps_.clear();
  for (auto& [id, step] : running)
    finish_step(*step, Outcome::failure("cancelled", "cellvisord is shutting down"));
  for (auto& d : devices_) {
    if (d->device && !d->abandoned && d->state == LifecycleState::active) {
      guarded(*d, "deactivate()", [dev = d->device.get()] { dev->deactivate(); });
      if (d->state != LifecycleState::fault) set_device_state(*d, LifecycleState::inactive);
    }
  }
  for (auto& d : devices_)
    if (d->abandoned)
      spdlog::warn(
          "device \"{}\" was abandoned by the watchdog ({}); its thread is left behind at exit",
          d->spec.name, d->abandoned_why);
  if (state_ != State::Stopped) enter(State::Stopped, "shutdown");
}

void Supervisor::set_device_state(DeviceSlot& slot, LifecycleState s, const std::string& detail) {
  if (slot.state == s) return;
  slot.state = s;
  Json d = {{"device", slot.spec.name}, {"state", to_string(s)}};
  if (!detail.empty()) d["detail"] = detail;
  publish("device.state", std::move(d));
}

// ---------------------------------------------------------------------------------------------
void Supervisor::publish(std::string kind, Json data) {
  Event e{++seq_, clock_.now(), std::move(kind), std::move(data)};
  if (recorder_ && recording_error_.empty()) {
    // The state after the event goes with it: at state changes, new runs and resumes, and
    // every snapshot_every events, so a resume replays a short tail at most.
    const bool due = e.kind == "state" || e.kind == "run" || e.kind == "run.resumed" ||
                     e.kind == "cell.reloaded" || ++since_snapshot_ >= options_.snapshot_every;
    if (due) {
      since_snapshot_ = 0;
      const Json snapshot = snapshot_json();
      record(e, &snapshot);
    } else {
      record(e, nullptr);
    }
  }
  // A subscriber may unsubscribe itself (or others) while we iterate.
  for (auto it = subscribers_.begin(); it != subscribers_.end();) {
    auto next = std::next(it);
    auto fn = it->second;
    fn(e);
    it = next;
  }
}

// The journal keeps a gap-free prefix of the events: after the first event it could not take,
// it is given no more, and the pump holds the cell.
void Supervisor::record(const Event& e, const Json* snapshot) {
  try {
    recorder_(e, snapshot);
    return;
  } catch (const std::exception& ex) {
    recording_error_ = ex.what();
  } catch (...) {
    recording_error_ = "the event recorder threw a non-standard exception";
  }
  spdlog::error("{}; events from {} on are not recorded, the cell holds and will not run again",
                recording_error_, e.seq);
  schedule_pump();
}

std::string Supervisor::unrecorded_refusal(const std::string& what) const {
  return what + " refused: the cell does not run unrecorded (" + recording_error_ +
         "); restart cellvisord with a working journal";
}

std::uint64_t Supervisor::subscribe(Subscriber s) {
  const auto id = next_subscriber_++;
  subscribers_.emplace(id, std::move(s));
  return id;
}
void Supervisor::unsubscribe(std::uint64_t id) {
  subscribers_.erase(id);
}

void Supervisor::enter(State s, std::string reason) {
  const State from = state_;
  state_ = s;
  reason_ = std::move(reason);
  // Before the event, so that the snapshot recorded with it holds them.
  if (s == State::Starting && !run_started_) run_started_ = clock_.now();
  if (s == State::Complete) run_ended_ = clock_.now();
  Json d = {{"state", packml::to_string(s)}, {"from", packml::to_string(from)}};
  if (!reason_.empty()) d["reason"] = reason_;
  Json avail = Json::array();
  for (auto c : packml::available_commands(s)) avail.push_back(packml::to_string(c));
  d["commands"] = avail;
  publish("state", std::move(d));
  if (reason_.empty())
    spdlog::info("cell {} -> {}", packml::to_string(from), packml::to_string(s));
  else
    spdlog::info("cell {} -> {} ({})", packml::to_string(from), packml::to_string(s), reason_);

  switch (s) {
    case State::Aborting:
      // Posted to every device at once: one that is stuck does not delay the others.
      for (auto& d2 : devices_) emergency_stop(*d2);
      break;
    case State::Stopping:
      for (auto& [id, step] : steps_)
        if (step->device->device)
          post_call(*step->device, "cancel()",
                    [dev = step->device->device.get(), id = id] { dev->cancel(id); });
      break;
    default:
      break;
  }
  schedule_pump();
}

void Supervisor::schedule_pump() {
  if (pump_scheduled_) return;
  pump_scheduled_ = true;
  std::weak_ptr<bool> alive = alive_;
  boost::asio::post(io_, [this, alive] {
    if (!alive.lock()) return;
    pump_scheduled_ = false;
    pump();
  });
}

// Moves an acting state on once its work is done.
void Supervisor::check_state_complete() {
  const bool idle_devices = steps_.empty();
  switch (state_) {
    case State::Starting: {
      for (auto& d : devices_)
        if (!activate(*d)) {
          if (d->attaching) return;  // Starting waits for its host to come back
          enter(State::Held, "device \"" + d->spec.name + "\" is not active" +
                                 (d->fault.empty() ? "" : ": " + d->fault));
          return;
        }
      enter(State::Execute);
      return;
    }
    case State::Resetting: {
      if (net_->total_in_flight() == 0 && cell_.is_final(net_->marking())) reset_net();
      for (auto& d : devices_)
        if (!activate(*d)) {
          if (d->attaching) return;  // Resetting waits for its host to come back
          enter(State::Stopped, "device \"" + d->spec.name + "\" could not be activated" +
                                    (d->fault.empty() ? "" : ": " + d->fault));
          return;
        }
      enter(State::Idle);
      return;
    }
    case State::Clearing:
      // Clear is the operator's reset of an abort: latched e-stops and faults are released.
      for (auto& d : devices_) {
        if (!d->device) continue;
        if (d->state == LifecycleState::fault) {
          activate(*d);
        } else {
          auto cleared = std::make_shared<bool>(true);
          guarded(*d, "reset_fault()",
                  [dev = d->device.get(), cleared] { *cleared = dev->reset_fault(); });
          if (!*cleared) spdlog::warn("[{}] still reports a fault after clear", d->spec.name);
        }
      }
      enter(State::Stopped);
      return;
    case State::Completing:
      // A line's cell is complete once the next cell has every workpiece it handed over.
      if (!pending_handovers().empty()) return;
      enter(State::Complete);
      return;
    case State::Unholding:
    case State::Unsuspending:
      enter(State::Execute);
      return;
    case State::Holding:
      if (idle_devices) enter(State::Held, reason_);
      return;
    case State::Suspending:
      if (idle_devices) enter(State::Suspended, reason_);
      return;
    case State::Stopping:
      if (idle_devices) enter(State::Stopped, reason_);
      return;
    case State::Aborting:
      // Aborted once every device has taken its e-stop (or was abandoned by the watchdog).
      if (idle_devices && std::none_of(devices_.begin(), devices_.end(),
                                       [](const auto& d) { return d->stopping; }))
        enter(State::Aborted, reason_);
      return;
    default:
      return;
  }
}

void Supervisor::pump() {
  if (state_ != State::Execute) {
    check_state_complete();
    return;
  }
  if (!recording_error_.empty()) {
    enter(State::Holding, recording_error_);
    return;
  }
  if (mode_ == Mode::Production) {
    // Steps interrupted earlier go first, in the order they were interrupted; those on a
    // device that recovers from a routed fault wait for it, in their order.
    std::deque<Retry> waiting;
    while (!retries_.empty() && state_ == State::Execute && recording_error_.empty()) {
      auto r = std::move(retries_.front());
      retries_.pop_front();
      if (!startable(r.transition)) {
        waiting.push_back(std::move(r));
        continue;
      }
      dispatch(r.transition, std::move(r.workpieces), true);
    }
    for (auto it = waiting.rbegin(); it != waiting.rend(); ++it)
      retries_.push_front(std::move(*it));
    // A net of plain transitions can cycle forever; bound one pass so the loop stays responsive.
    for (int budget = 100000; budget > 0 && state_ == State::Execute && recording_error_.empty();
         --budget) {
      std::optional<petri::TransitionId> pick;
      for (auto t : net_->enabled())
        if (fires_itself(t) && startable(t)) {
          pick = t;
          break;
        }
      if (!pick) break;
      const auto& tr = cell_.net.transition(*pick);
      auto wp = take_workpieces(tr);
      if (tr.task) {
        net_->start(*pick);
        dispatch(*pick, std::move(wp));
        watch_invariants("the start of " + tr.name);
      } else {
        net_->fire(*pick);
        put_workpieces(tr, tr.out, wp);
        if (const auto& w = cell_.transitions[*pick].when)
          publish("fire", {{"transition", tr.name}, {"event", w->event}, {"device", w->device}});
        else
          publish("fire", {{"transition", tr.name}});
        watch_invariants(tr.name);
      }
      if (budget == 1) schedule_pump();
    }
  }
  if (state_ != State::Execute || !recording_error_.empty()) return;
  if (net_->total_in_flight() == 0 && retries_.empty()) {
    if (cell_.is_final(net_->marking())) {
      enter(State::Completing, "final marking reached");
      return;
    }
    const bool waiting_for_event = !waiting_for_events().empty() || waiting_for_handovers();
    if (!waiting_for_event && mode_ == Mode::Production)
      enter(State::Holding, "deadlock: no transition is enabled and the marking is not final; " +
                                waiting_description());
  }
}

bool Supervisor::stuck() const {
  if (state_ != State::Execute || mode_ != Mode::Production || !recording_error_.empty() ||
      pump_scheduled_)
    return false;
  if (!steps_.empty() || !retries_.empty() || net_->total_in_flight() != 0 ||
      cell_.is_final(net_->marking()) || waiting_for_handovers())
    return false;
  for (auto t : net_->enabled())
    if (fires_itself(t) && startable(t)) return false;  // the pump fires it
  return true;
}

bool Supervisor::startable(petri::TransitionId t) const {
  const auto& step = cell_.transitions[t].step;
  if (!step || step->instruction == reset_fault_instruction) return true;
  const DeviceSlot* slot = find_slot(step->device);
  return !slot || !slot->recovering;
}

bool Supervisor::fires_itself(petri::TransitionId t) const {
  const auto& w = cell_.transitions[t].when;
  if (!w) return true;
  const EventMeaning* e = cell_.find_event(w->device, w->event);
  return e && e->place;  // its event is a token: enabled means the event came
}

std::vector<petri::TransitionId> Supervisor::waiting_for_events() const {
  std::vector<petri::TransitionId> out;
  for (petri::TransitionId t = 0; t < cell_.net.transition_count(); ++t) {
    const auto& w = cell_.transitions[t].when;
    if (!w) continue;
    const EventMeaning* e = cell_.find_event(w->device, w->event);
    if (!e || !e->place) {
      if (net_->is_enabled(t)) out.push_back(t);
      continue;
    }
    // A buffered event's transition waits when all it lacks is the event's token.
    const auto& tr = cell_.net.transition(t);
    bool ready = net_->tokens(*e->place) == 0;
    for (const auto& a : tr.in)
      if (a.place != *e->place && net_->tokens(a.place) < a.weight) ready = false;
    for (const auto& a : tr.inhibit)
      if (net_->tokens(a.place) >= a.weight) ready = false;
    if (ready) out.push_back(t);
  }
  return out;
}

std::string Supervisor::waiting_description() const {
  std::string tokens;
  for (petri::PlaceId p = 0; p < cell_.net.place_count(); ++p) {
    if (net_->tokens(p) == 0) continue;
    tokens += (tokens.empty() ? "" : ", ") + cell_.net.place(p).name + " (" +
              std::to_string(net_->tokens(p)) + ")";
  }
  std::string s = tokens.empty() ? "no place holds a token" : "tokens in " + tokens;
  std::string waits;
  for (auto t : waiting_for_events()) {
    const auto& w = cell_.transitions[t].when;
    waits += (waits.empty() ? "" : ", ") +
             ("\"" + cell_.net.transition(t).name + "\" waits for event \"" + w->event +
              "\" of device \"" + w->device + "\"");
  }
  if (!waits.empty()) s += "; " + waits;
  return s;
}

// Workpiece identities ride on the tokens of workpiece places, first in first out. A place that
// is both input and output of a transition (a read arc) keeps its tokens where they are; the
// step is labelled with the workpiece at its front.
static bool is_read_arc(const petri::Transition& t, petri::PlaceId p) {
  auto has = [p](const std::vector<petri::Arc>& arcs) {
    for (const auto& a : arcs)
      if (a.place == p) return true;
    return false;
  };
  return has(t.in) && has(t.out);
}

std::vector<int> Supervisor::take_workpieces(const petri::Transition& t) {
  std::vector<int> moved, read;
  for (const auto& a : t.in) {
    if (cell_.places[a.place].kind != PlaceKind::workpiece) continue;
    auto& q = place_workpieces_[a.place];
    if (is_read_arc(t, a.place)) {
      if (!q.empty()) read.push_back(q.front());
      continue;
    }
    for (petri::Tokens i = 0; i < a.weight && !q.empty(); ++i) {
      moved.push_back(q.front());
      q.pop_front();
    }
  }
  // Read workpieces label the step but are not carried to the outputs.
  if (moved.empty() && !read.empty()) moved.push_back(-read.front());
  return moved;
}

void Supervisor::put_workpieces(const petri::Transition& t, const std::vector<petri::Arc>& arcs,
                                const std::vector<int>& workpieces) {
  std::size_t next = 0;
  for (const auto& a : arcs) {
    if (cell_.places[a.place].kind != PlaceKind::workpiece) continue;
    if (&arcs == &t.out && is_read_arc(t, a.place)) continue;
    const HandoverSpec* out = cell_.find_handover(a.place);
    for (petri::Tokens i = 0; i < a.weight; ++i) {
      int wp =
          next < workpieces.size() && workpieces[next] > 0 ? workpieces[next++] : next_workpiece_++;
      place_workpieces_[a.place].push_back(wp);
      if (out && out->outgoing) unacknowledged_[a.place].insert(wp);
    }
  }
}

std::optional<std::size_t> Supervisor::first_broken_invariant() const {
  if (watched_.empty()) return std::nullopt;
  std::vector<std::uint32_t> in_flight;
  if (watch_running_)
    for (petri::TransitionId t = 0; t < cell_.net.transition_count(); ++t)
      in_flight.push_back(net_->in_flight(t));
  for (std::size_t i : watched_)
    if (!cell_.properties[i].formula.args[0].holds(cell_.net, net_->marking(), in_flight))
      return i;
  return std::nullopt;
}

std::string Supervisor::broken_invariant() const {
  const auto i = first_broken_invariant();
  if (!i) return {};
  const petri::NamedFormula& p = cell_.properties[*i];
  return "property \"" + p.name + "\" is violated: " + p.formula.args[0].to_string(cell_.net) +
         " does not hold";
}

void Supervisor::watch_invariants(const std::string& after) {
  const auto broken = first_broken_invariant();
  if (!broken) {
    violated_.clear();
    return;
  }
  const petri::NamedFormula& p = cell_.properties[*broken];
  if (violated_ == p.name) return;  // already held for it
  violated_ = p.name;
  const std::string why = "property \"" + p.name + "\" violated after " + after + ": " +
                          p.formula.args[0].to_string(cell_.net) + " no longer holds";
  spdlog::error("{}", why);
  Json marking = Json::object();
  for (petri::PlaceId q = 0; q < cell_.net.place_count(); ++q)
    if (net_->tokens(q) > 0) marking[cell_.net.place(q).name] = net_->tokens(q);
  publish("property.violated", {{"property", p.name},
                                {"formula", p.formula.to_string(cell_.net)},
                                {"after", after},
                                {"marking", std::move(marking)}});
  if (state_ == State::Execute || state_ == State::Starting || state_ == State::Unholding ||
      state_ == State::Unsuspending)
    enter(State::Holding, why);
}

bool Supervisor::route_failure(petri::TransitionId t, const std::string& code,
                               const std::vector<int>& workpieces, Json& ev) {
  const auto& tr = cell_.net.transition(t);
  const auto& arcs = tr.failure_out(code);
  if (arcs.empty()) {
    retries_.push_back({t, workpieces});
    ev["routed"] = "retry";
    return false;
  }
  net_->fail(t, code);
  put_workpieces(tr, arcs, workpieces);
  ev["routed"] = "fail";
  if (&arcs != &tr.fail_out) ev["route"] = code;
  return true;
}

void Supervisor::reset_net() {
  net_ = std::make_unique<petri::PetriNet>(cell_.net);
  violated_.clear();
  watched_.clear();
  watch_running_ = false;
  for (std::size_t i = 0; i < cell_.properties.size(); ++i) {
    const petri::Formula& f = cell_.properties[i].formula;
    if (f.op == petri::Formula::Op::ag && f.args[0].is_state_predicate()) {
      watched_.push_back(i);
      watch_running_ = watch_running_ || f.mentions_running();
    }
  }
  place_workpieces_.assign(cell_.net.place_count(), {});
  next_workpiece_ = 1;
  for (petri::PlaceId p = 0; p < cell_.net.place_count(); ++p)
    if (cell_.places[p].kind == PlaceKind::workpiece)
      for (petri::Tokens i = 0; i < cell_.net.place(p).initial; ++i)
        place_workpieces_[p].push_back(next_workpiece_++);
  retries_.clear();
  interrupted_.clear();
  workpiece_times_.clear();
  steps_completed_ = steps_failed_ = 0;
  dropped_events_.clear();
  unacknowledged_.clear();
  for (const auto& h : cell_.handovers)
    if (h.outgoing) unacknowledged_[h.place];
  received_.clear();
  received_count_.clear();
  run_started_.reset();
  run_ended_.reset();
  for (auto& d : devices_) {
    d->steps = 0;
    d->busy = {};
    d->recovering = false;
  }
}

Json Supervisor::step_json(const Step& s) const {
  Json j = {{"device", s.device->spec.name}, {"instruction", s.instruction}, {"id", s.id}};
  if (!s.manual) j["transition"] = cell_.net.transition(s.transition).name;
  if (!s.workpieces.empty()) j["workpiece"] = std::abs(s.workpieces.front());
  return j;
}

void Supervisor::dispatch(petri::TransitionId t, std::vector<int> workpieces, bool retry) {
  const StepBinding& b = *cell_.transitions[t].step;
  DeviceSlot* slot = find_slot(b.device);
  auto step = std::make_unique<Step>();
  step->id = next_instruction_++;
  step->transition = t;
  step->device = slot;
  step->instruction = b.instruction;
  step->started = clock_.now();
  step->workpieces = std::move(workpieces);
  for (int wp : step->workpieces)
    if (wp > 0) workpiece_times_.try_emplace(wp, step->started, step->started);
  Step& s = *step;
  steps_.emplace(s.id, std::move(step));
  Json start = step_json(s);
  if (retry) start["retry"] = true;  // its inputs were taken when it first started
  publish("step.start", std::move(start));

  if (slot->running++ == 0) slot->busy_since = s.started;
  if (b.instruction == reset_fault_instruction && slot->device && !slot->abandoned) {
    reset_fault_step(*slot, s.id);
    return;
  }
  if (!slot->device || slot->state != LifecycleState::active) {
    on_step_done(s.id, Outcome::failure("device_unavailable", "device \"" + b.device + "\" is " +
                                                                  to_string(slot->state)));
    return;
  }
  if (b.timeout_s) {
    s.timeout = std::make_unique<Timer>(clock_, io_.get_executor());
    const InstructionId id = s.id;
    s.timeout->start_after(from_seconds(*b.timeout_s), [this, id] {
      auto it = steps_.find(id);
      if (it == steps_.end()) return;
      DeviceSlot& dev = *it->second->device;
      if (dev.device) post_call(dev, "cancel()", [d = dev.device.get(), id] { d->cancel(id); });
      on_step_done(
          id,
          Outcome::failure(
              "timeout",
              "no completion within " +
                  Json(*cell_.transitions[it->second->transition].step->timeout_s).dump() + " s"));
    });
  }
  const InstructionId id = s.id;
  std::weak_ptr<bool> alive = alive_;
  auto done_once = std::make_shared<bool>(false);
  Completion done = [this, alive, id, done_once, name = slot->spec.name,
                     outbox = slot->outbox](Outcome o) {
    if (*done_once) {
      spdlog::warn("[{}] completion of instruction {} called twice; ignored", name, id);
      return;
    }
    *done_once = true;
    outbox->post([this, alive, id, o = std::move(o)]() mutable {
      if (alive.lock()) on_step_done(id, std::move(o));
    });
  };
  post_call(
      *slot, "execute()",
      [dev = slot->device.get(), instruction = Instruction{id, b.instruction, b.args},
       done]() mutable { dev->execute(std::move(instruction), done); },
      [this, alive, id] {
        if (alive.lock()) on_step_done(id, Outcome::failure("exception", "execute() threw"));
      });
}

void Supervisor::on_step_done(InstructionId id, Outcome outcome) {
  auto it = steps_.find(id);
  if (it == steps_.end()) return;  // already ended (timed out, or cancelled at shutdown)
  auto step = std::move(it->second);
  steps_.erase(it);
  finish_step(*step, outcome);
}

void Supervisor::finish_step(Step& s, const Outcome& outcome) {
  const TimePoint now = clock_.now();
  DeviceSlot& dev = *s.device;
  if (dev.running > 0 && --dev.running == 0) dev.busy += now - dev.busy_since;
  ++dev.steps;
  Json d = step_json(s);
  d["duration"] = to_seconds(now - s.started);

  if (s.manual) {
    if (outcome.ok)
      d["result"] = outcome.result;
    else
      d["error"] = {{"code", outcome.code}, {"message", outcome.message}};
    publish(outcome.ok ? "step.complete" : "step.fail", d);
    if (s.manual_done) s.manual_done(outcome);
    schedule_pump();
    return;
  }
  const auto& tr = cell_.net.transition(s.transition);
  for (int wp : s.workpieces)
    if (wp > 0) workpiece_times_[wp].second = now;
  if (outcome.ok) {
    ++steps_completed_;
    net_->complete(s.transition);
    put_workpieces(tr, tr.out, s.workpieces);
    d["result"] = outcome.result;
    publish("step.complete", std::move(d));
    watch_invariants("the completion of " + tr.name);
  } else {
    ++steps_failed_;
    d["error"] = {{"code", outcome.code}, {"message", outcome.message}};
    const bool interrupted = (outcome.code == "cancelled" || outcome.code == "emergency_stop") &&
                             (state_ == State::Stopping || state_ == State::Aborting);
    // A step interrupted by Stop or Abort is sent again on the next Start. A failed one goes
    // into the net by its failure's route; without one, it is sent again on Unhold, and the
    // cell holds. Either way its inputs stay consumed: nothing is lost, and nothing the device
    // did finish is done twice.
    bool routed = false;
    if (interrupted) {
      retries_.push_back({s.transition, s.workpieces});
      d["routed"] = "retry";
    } else {
      routed = route_failure(s.transition, outcome.code, s.workpieces, d);
    }
    publish("step.fail", std::move(d));
    if (routed) watch_invariants("the failure of " + tr.name);
    if (!interrupted && !routed &&
        (state_ == State::Execute || state_ == State::Unholding || state_ == State::Unsuspending))
      enter(State::Holding, "step " + tr.name + " on " + dev.spec.name +
                                " failed: " + outcome.code +
                                (outcome.message.empty() ? "" : " (" + outcome.message + ")"));
  }
  schedule_pump();
}

void Supervisor::on_device_event(DeviceSlot& slot, const std::string& name, Json data) {
  const EventMeaning* spec = cell_.find_event(slot.spec.name, name);
  Json d = {{"device", slot.spec.name}, {"event", name}, {"data", data}};
  if (!spec) {
    d["outcome"] = "unused";  // no transition waits for it and the cell gives it no rule
    publish("device.event", std::move(d));
    return;
  }
  d["rule"] = std::string(to_string(spec->rule));
  if (spec->place) {
    // Kept in every state: the part the sensor saw is there when the cell runs again.
    try {
      net_->deposit(*spec->place);
    } catch (const petri::NetError& e) {
      d["outcome"] = "fault";
      publish("device.event", std::move(d));
      on_device_fault(slot, "event_overflow", e.what());
      return;
    }
    d["outcome"] = "buffered";
    d["buffered"] = net_->tokens(*spec->place);
    publish("device.event", std::move(d));
    watch_invariants("event \"" + name + "\" of device \"" + slot.spec.name + "\"");
    schedule_pump();
    return;
  }
  const bool running =
      state_ == State::Execute && mode_ == Mode::Production && recording_error_.empty();
  if (running) {
    for (petri::TransitionId t : net_->enabled()) {
      const auto& w = cell_.transitions[t].when;
      if (w && w->device == slot.spec.name && w->event == name) {
        d["outcome"] = "fired";
        publish("device.event", std::move(d));
        const auto& tr = cell_.net.transition(t);
        auto wp = take_workpieces(tr);
        net_->fire(t);
        put_workpieces(tr, tr.out, wp);
        publish("fire", {{"transition", tr.name}, {"event", name}, {"device", slot.spec.name}});
        watch_invariants(tr.name + " on event \"" + name + "\" of device \"" + slot.spec.name +
                         "\"");
        schedule_pump();
        return;  // one event fires one transition
      }
    }
  }
  const std::string why = running ? "no transition waiting for it is enabled"
                                  : std::string("the cell is ") + packml::to_string(state_) +
                                        (mode_ == Mode::Manual ? " in Manual mode" : "");
  if (spec->rule == EventRule::fault && running) {
    d["outcome"] = "fault";
    publish("device.event", std::move(d));
    on_device_fault(slot, "unexpected_event",
                    "event \"" + name + "\" came while " + why + " (rule fault)");
    return;
  }
  const std::uint64_t n = ++dropped_events_[{slot.spec.name, name}];
  spdlog::info("[{}] event \"{}\" dropped: {} (rule {}; {} dropped so far)", slot.spec.name, name,
               why, to_string(spec->rule), n);
  d["outcome"] = "dropped";
  d["reason"] = why;
  d["dropped"] = n;
  publish("device.event", std::move(d));
}

void Supervisor::on_device_fault(DeviceSlot& slot, const std::string& code,
                                 const std::string& message) {
  const bool recovering = slot.recovering;
  slot.fault = code + ": " + message;
  spdlog::error("[{}] fault {}", slot.spec.name, slot.fault);
  Json ev = {{"device", slot.spec.name}, {"code", code}, {"message", message}};
  const FaultOutcome o = slot.spec.fault_outcome(code);
  if (o.route && recovering) {
    // Its recovery sub-net already runs: the fault adds no tokens and the cell keeps running.
    ev["routed"] = "recovering";
    publish("device.fault", std::move(ev));
    return;
  }
  // A fault is routed into the net only while the cell produces, and only if every step running
  // on the device can be routed by the fault's code too (its task's on_failure or fail arcs).
  std::string not_routed;
  std::vector<InstructionId> running;
  for (const auto& [id, step] : steps_)
    if (step->device == &slot) running.push_back(id);
  if (o.route) {
    if (state_ != State::Execute || mode_ != Mode::Production)
      not_routed = std::string("the cell is ") + packml::to_string(state_) +
                   (mode_ == Mode::Manual ? " in Manual mode" : "");
    else if (!recording_error_.empty())
      not_routed = "the cell does not run unrecorded";
    else if (slot.abandoned)
      not_routed = "the device was abandoned";
    for (auto id : running) {
      if (!not_routed.empty()) break;
      const Step& st = *steps_.at(id);
      if (st.manual) {
        not_routed = "a manual instruction runs on the device";
      } else if (cell_.net.transition(st.transition).failure_out(code).empty()) {
        not_routed = "step " + cell_.net.transition(st.transition).name +
                     " runs on the device and has no route for failure code \"" + code +
                     "\" (on_failure or fail)";
      }
    }
    for (const auto& a : o.route->out)
      if (not_routed.empty() && net_->tokens(a.place) > 0xffffffffu - a.weight)
        not_routed = "place \"" + cell_.net.place(a.place).name + "\" is full";
  }
  if (o.route && not_routed.empty()) {
    // Into the net before the event, so the snapshot recorded with it holds the tokens.
    Json tokens = Json::object();
    for (const auto& a : o.route->out) {
      net_->deposit(a.place, a.weight);
      tokens[cell_.net.place(a.place).name] = a.weight;
    }
    slot.recovering = true;
    slot.recovering_code = code;
    ev["routed"] = o.route->code;
    ev["tokens"] = std::move(tokens);
    spdlog::info("[{}] fault {} routed into the net ({})", slot.spec.name, code,
                 ev["tokens"].dump());
    publish("device.fault", std::move(ev));
    set_device_state(slot, LifecycleState::fault, slot.fault);
    // Its running steps fail with the fault's code and go by their tasks' routes.
    for (auto id : running) {
      auto it = steps_.find(id);
      if (it == steps_.end()) continue;
      if (slot.device && !slot.abandoned)
        post_call(slot, "cancel()", [d = slot.device.get(), id] { d->cancel(id); });
      on_step_done(id, Outcome::failure(code, "device " + slot.spec.name + " fault: " + message));
    }
    watch_invariants("fault " + code + " of device " + slot.spec.name);
    schedule_pump();
    return;
  }
  ev["rule"] = std::string(to_string(o.rule));
  if (!not_routed.empty()) {
    ev["not_routed"] = not_routed;
    spdlog::warn("[{}] fault {} not routed into the net: {}", slot.spec.name, code, not_routed);
  }
  publish("device.fault", std::move(ev));
  set_device_state(slot, LifecycleState::fault, slot.fault);
  const std::string why = "device " + slot.spec.name + " fault: " + slot.fault +
                          (not_routed.empty() ? "" : " (not routed: " + not_routed + ")");
  if (o.rule == FaultRule::abort) {
    if (packml::on_command(state_, Command::Abort)) enter(State::Aborting, why);
  } else if (packml::on_command(state_, Command::Hold)) {
    enter(State::Holding, why);
  }
}

// ---------------------------------------------------------------------------------------------
CommandResult Supervisor::command(Command c) {
  if (!recording_error_.empty() &&
      (c == Command::Start || c == Command::Unhold || c == Command::Unsuspend))
    return {false, unrecorded_refusal(std::string("command ") + packml::to_string(c)), state_};
  if (!interrupted_.empty() &&
      (c == Command::Start || c == Command::Unhold || c == Command::Unsuspend))
    return {false, unresolved_refusal(std::string("command ") + packml::to_string(c)), state_};
  auto to = packml::on_command(state_, c);
  if (!to)
    return {false,
            std::string("command ") + packml::to_string(c) + " is not valid in state " +
                packml::to_string(state_),
            state_};
  // A stated invariant the marking breaks (found while running, or while Held or Suspended,
  // when there was nothing to hold) keeps the cell where it is until the marking is put right
  // (in Manual mode) or the run is stopped or aborted.
  if (c == Command::Unhold || c == Command::Unsuspend)
    if (auto broken = broken_invariant(); !broken.empty())
      return {false, std::string("command ") + packml::to_string(c) + " refused: " + broken,
              state_};
  enter(*to, std::string("command ") + packml::to_string(c));
  return {true, {}, state_};
}

CommandResult Supervisor::set_mode(Mode m) {
  if (m == mode_) return {true, {}, state_};
  if (!packml::mode_change_allowed(state_))
    return {false,
            std::string("mode change to ") + packml::to_string(m) + " is not allowed in state " +
                packml::to_string(state_),
            state_};
  mode_ = m;
  publish("mode", {{"mode", packml::to_string(m)}});
  schedule_pump();
  return {true, {}, state_};
}

CommandResult Supervisor::estop(const std::string& reason) {
  spdlog::warn("emergency stop: {}", reason);
  publish("estop", {{"reason", reason}});
  if (packml::on_command(state_, Command::Abort)) {
    enter(State::Aborting, "emergency stop: " + reason);  // stops every device
  } else {
    for (auto& d : devices_) emergency_stop(*d);
  }
  return {true, {}, state_};
}

CommandResult Supervisor::fire(const std::string& name) {
  if (mode_ != Mode::Manual) return {false, "net.fire needs Manual mode", state_};
  if (!recording_error_.empty()) return {false, unrecorded_refusal("net.fire"), state_};
  auto t = cell_.net.find_transition(name);
  if (!t) return {false, "no transition \"" + name + "\"", state_};
  if (!net_->is_enabled(*t)) return {false, "transition \"" + name + "\" is not enabled", state_};
  const auto& tr = cell_.net.transition(*t);
  auto wp = take_workpieces(tr);
  if (tr.task) {
    net_->start(*t);
    dispatch(*t, std::move(wp));
    watch_invariants("the start of " + tr.name);
  } else {
    net_->fire(*t);
    put_workpieces(tr, tr.out, wp);
    publish("fire", {{"transition", tr.name}, {"manual", true}});
    watch_invariants(tr.name);
  }
  return {true, {}, state_};
}

CommandResult Supervisor::execute_manual(const std::string& device, const std::string& instruction,
                                         Json args, std::function<void(Outcome)> done) {
  if (mode_ != Mode::Manual) return {false, "device.execute needs Manual mode", state_};
  if (!recording_error_.empty()) return {false, unrecorded_refusal("device.execute"), state_};
  if (state_ == State::Execute)
    return {false, "device.execute is not allowed while the cell is in Execute", state_};
  DeviceSlot* slot = find_slot(device);
  if (!slot) return {false, "no device \"" + device + "\"", state_};
  if (slot->state != LifecycleState::active)
    return {false, "device \"" + device + "\" is " + to_string(slot->state), state_};
  const InstructionSpec* spec = slot->description.find_instruction(instruction);
  if (!spec)
    return {false, "device \"" + device + "\" has no instruction \"" + instruction + "\"", state_};
  auto violations = JsonSchema(spec->args_schema).validate(args);
  if (!violations.empty())
    return {false,
            "invalid args at " + (violations[0].pointer.empty() ? "/" : violations[0].pointer) +
                ": " + violations[0].message,
            state_};
  auto step = std::make_unique<Step>();
  step->id = next_instruction_++;
  step->manual = true;
  step->device = slot;
  step->instruction = instruction;
  step->started = clock_.now();
  step->manual_done = std::move(done);
  const InstructionId id = step->id;
  publish("step.start", step_json(*step));
  steps_.emplace(id, std::move(step));
  if (slot->running++ == 0) slot->busy_since = clock_.now();
  std::weak_ptr<bool> alive = alive_;
  auto once = std::make_shared<bool>(false);
  Completion c = [this, alive, id, once, outbox = slot->outbox](Outcome o) {
    if (std::exchange(*once, true)) return;
    outbox->post([this, alive, id, o = std::move(o)]() mutable {
      if (alive.lock()) on_step_done(id, std::move(o));
    });
  };
  post_call(
      *slot, "execute()",
      [dev = slot->device.get(), ins = Instruction{id, instruction, std::move(args)}, c]() mutable {
        dev->execute(std::move(ins), c);
      },
      [this, alive, id] {
        if (alive.lock()) on_step_done(id, Outcome::failure("exception", "execute() threw"));
      });
  return {true, {}, state_};
}

// ---------------------------------------------------------------------------------------------
Supervisor::DeviceSlot* Supervisor::find_slot(const std::string& name) {
  for (auto& d : devices_)
    if (d->spec.name == name) return d.get();
  return nullptr;
}
const Supervisor::DeviceSlot* Supervisor::find_slot(const std::string& name) const {
  for (auto& d : devices_)
    if (d->spec.name == name) return d.get();
  return nullptr;
}

namespace {

// The "commands" member's value for each state, written once.
const std::string& commands_text(packml::State state) {
  static const auto texts = [] {
    std::array<std::string, packml::kStateCount> t;
    for (auto st : packml::all_states()) {
      std::string& s = t[static_cast<std::size_t>(st)];
      s = "[";
      for (auto c : packml::available_commands(st)) {
        if (s.size() > 1) s += ',';
        s += '"';
        s += packml::to_string(c);
        s += '"';
      }
      s += ']';
    }
    return t;
  }();
  return texts[static_cast<std::size_t>(state)];
}

void append_number(std::string& s, std::uint64_t v) {
  char buf[24];
  s.append(buf, std::to_chars(buf, buf + sizeof buf, v).ptr);
}

void append_number(std::string& s, std::int64_t v) {
  char buf[24];
  s.append(buf, std::to_chars(buf, buf + sizeof buf, v).ptr);
}

// The shortest text that reads back as `v`, with ".0" on an integral value so that it stays a
// floating-point number to a reader (as nlohmann-json writes it).
void append_number(std::string& s, double v) {
  char buf[32];
  char* end = std::to_chars(buf, buf + sizeof buf, v).ptr;
  if (std::find_if(buf, end, [](char c) { return c == '.' || c == 'e' || c == 'n' || c == 'i'; }) ==
      end) {
    *end++ = '.';
    *end++ = '0';
  }
  s.append(buf, end);
}

}  // namespace

std::string Supervisor::state_text() const {
  // Written as text, members in the sorted order of a JSON object here: cell.state is the API's
  // most frequent call, and a document built and then dumped costs it most of its time.
  auto text = [](const Json& v) { return v.dump(-1, ' ', false, Json::error_handler_t::replace); };
  using namespace std::string_view_literals;
  std::string s;
  s.reserve(256);
  s += "{\"commands\":"sv;
  s += commands_text(state_);
  if (!cell_.handovers.empty()) {
    std::size_t pending = 0;
    for (const auto& [p, wps] : unacknowledged_) pending += wps.size();
    s += ",\"handovers\":{\"pending\":"sv;
    append_number(s, pending);
    s += ",\"received\":"sv;
    append_number(s, received_.size());
    s += '}';
  }
  s += ",\"mode\":\""sv;
  s += packml::to_string(mode_);
  s += '"';
  if (!reason_.empty()) {
    s += ",\"reason\":"sv;
    s += text(reason_);
  }
  if (!recording_error_.empty()) {
    s += ",\"recording_error\":"sv;
    s += text(recording_error_);
  }
  s += ",\"run\":"sv;
  append_number(s, run_);
  s += ",\"state\":\""sv;
  s += packml::to_string(state_);
  s += '"';
  if (!interrupted_.empty()) {
    Json list = Json::array();
    for (const auto& [id, st] : interrupted_) list.push_back(interrupted_json(st));
    s += ",\"steps_interrupted\":"sv;
    s += text(list);
  }
  s += ",\"steps_running\":"sv;
  append_number(s, steps_.size());
  s += ",\"steps_to_retry\":"sv;
  append_number(s, retries_.size());
  s += ",\"time\":"sv;
  append_number(s, to_seconds(clock_.now()));
  s += clock_.is_virtual() ? ",\"virtual_time\":true}"sv : ",\"virtual_time\":false}"sv;
  return s;
}

Json Supervisor::state_json() const { return Json::parse(state_text()); }

Json Supervisor::marking_json() const {
  Json places = Json::object();
  for (petri::PlaceId p = 0; p < cell_.net.place_count(); ++p)
    places[cell_.net.place(p).name] = net_->tokens(p);
  Json enabled = Json::array();
  for (auto t : net_->enabled()) enabled.push_back(cell_.net.transition(t).name);
  Json running = Json::array();
  for (const auto& [id, s] : steps_) running.push_back(step_json(*s));
  for (const auto& [id, s] : interrupted_) {
    Json j = interrupted_json(s);
    j["interrupted"] = true;
    running.push_back(std::move(j));
  }
  return {{"places", places},
          {"enabled", enabled},
          {"running", running},
          {"final", cell_.is_final(net_->marking())}};
}

Json Supervisor::describe_json() const {
  Json places = Json::array();
  for (petri::PlaceId p = 0; p < cell_.net.place_count(); ++p) {
    const auto& pl = cell_.net.place(p);
    static const char* kinds[] = {"buffer", "workpiece", "resource"};
    Json j = {{"name", pl.name},
              {"initial", pl.initial},
              {"kind", kinds[static_cast<int>(cell_.places[p].kind)]}};
    if (pl.capacity) j["capacity"] = *pl.capacity;
    places.push_back(std::move(j));
  }
  Json transitions = Json::array();
  auto arcs = [&](const std::vector<petri::Arc>& a) {
    Json o = Json::object();
    for (const auto& x : a) o[cell_.net.place(x.place).name] = x.weight;
    return o;
  };
  for (petri::TransitionId t = 0; t < cell_.net.transition_count(); ++t) {
    const auto& tr = cell_.net.transition(t);
    const auto& info = cell_.transitions[t];
    Json j = {
        {"name", tr.name}, {"in", arcs(tr.in)}, {"out", arcs(tr.out)}, {"priority", tr.priority}};
    if (!tr.inhibit.empty()) j["inhibit"] = arcs(tr.inhibit);
    if (!tr.fail_out.empty()) j["fail"] = arcs(tr.fail_out);
    for (const auto& r : tr.fail_routes) j["on_failure"][r.code] = arcs(r.out);
    if (info.step) {
      j["do"] = {{"device", info.step->device},
                 {"instruction", info.step->instruction},
                 {"args", info.step->args}};
      if (info.step->timeout_s) j["timeout_s"] = *info.step->timeout_s;
    }
    if (info.when) j["when"] = {{"device", info.when->device}, {"event", info.when->event}};
    transitions.push_back(std::move(j));
  }
  Json j = {{"cell", cell_.name},
            {"description", cell_.description},
            {"file", cell_.file.string()},
            {"generation", generation_},
            {"parameters", cell_.parameters},
            {"frames", cell_.frames},
            {"devices", devices_json()},
            {"net", {{"places", places}, {"transitions", transitions}}}};
  if (!analysis_.is_null()) j["analysis"] = analysis_;
  // The stated properties, each with the start-up analysis' verdict when there was one.
  Json props = Json::array();
  for (std::size_t i = 0; i < cell_.properties.size(); ++i) {
    const auto& p = cell_.properties[i];
    Json e = {{"name", p.name},
              {"formula", petri::formula_to_json(cell_.net, p.formula)},
              {"text", p.formula.to_string(cell_.net)},
              {"watched", std::find(watched_.begin(), watched_.end(), i) != watched_.end()},
              {"verdict", "not analysed"}};
    if (i < cell_.property_pointers.size()) e["pointer"] = cell_.property_pointers[i];
    if (analysis_.is_object() && analysis_.contains("user_properties"))
      for (const auto& r : analysis_["user_properties"])
        if (r.value("name", "") == p.name) {
          e["verdict"] = r.value("verdict", "unknown");
          if (r.contains("counterexample")) e["counterexample"] = r["counterexample"];
        }
    props.push_back(std::move(e));
  }
  j["properties"] = std::move(props);
  return j;
}

Json Supervisor::devices_json() const {
  Json out = Json::array();
  for (const auto& d : devices_) {
    Json j = {{"name", d->spec.name},
              {"type", d->spec.type},
              {"state", to_string(d->state)},
              {"instructions", Json(d->description.instructions)},
              {"events", Json(d->description.events)}};
    if (!d->host.empty()) j["host"] = d->host;
    if (!d->fault.empty()) j["fault"] = d->fault;
    if (d->recovering) j["recovering"] = true;  // until its reset_fault step
    out.push_back(std::move(j));
  }
  return out;
}

Json Supervisor::device_model_json(const std::string& name) const {
  const DeviceSlot* d = find_slot(name);
  if (!d) throw std::out_of_range("no device \"" + name + "\"");
  return {{"device", d->spec.name}, {"type", d->spec.type}, {"model", d->description.model}};
}

// status() of a device, caught: what it throws is its answer, not a fault.
static Json status_of(const Device& dev) {
  try {
    return dev.status();
  } catch (const std::exception& e) {
    return {{"error", std::string("status() threw: ") + e.what()}};
  } catch (...) {
    return {{"error", "status() threw a non-standard exception"}};
  }
}

Json Supervisor::status_json(const DeviceSlot& d, Json status) const {
  Json j = {{"name", d.spec.name}, {"type", d.spec.type},  {"state", to_string(d.state)},
            {"steps", d.steps},    {"running", d.running}, {"status", std::move(status)}};
  if (!d.fault.empty()) j["fault"] = d.fault;
  if (d.recovering) j["recovering"] = true;  // until its reset_fault step
  if (d.abandoned) j["abandoned"] = d.abandoned_why;
  if (!d.host.empty()) j["host"] = d.host;
  return j;
}

Json Supervisor::device_status_json(const std::string& name) {
  DeviceSlot* d = find_slot(name);
  if (!d) throw std::out_of_range("no device \"" + name + "\"");
  if (!d->device) return status_json(*d, Json::object());
  if (d->abandoned)
    return status_json(*d, {{"error", "abandoned by the watchdog: " + d->abandoned_why}});
  auto status = std::make_shared<Json>(Json::object());
  auto r = run_call(*d, "status()", [dev = d->device.get(), status] { *status = status_of(*dev); });
  if (!r.returned)
    return status_json(*d, {{"error", "abandoned by the watchdog: " + d->abandoned_why}});
  return status_json(*d, *status);
}

void Supervisor::device_status(const std::string& name, std::function<void(Json)> done) {
  DeviceSlot* d = find_slot(name);
  if (!d) throw std::out_of_range("no device \"" + name + "\"");
  if (!d->thread || !d->device || d->abandoned) {
    done(device_status_json(name));
    return;
  }
  const auto id = d->next_status++;
  d->status_waiters.emplace(id, std::move(done));
  d->thread->post("status()", [this, d, id, dev = d->device.get(), outbox = d->outbox] {
    outbox->post([this, d, id, status = status_of(*dev)]() mutable {
      auto it = d->status_waiters.find(id);
      if (it == d->status_waiters.end()) return;
      auto answer = std::move(it->second);
      d->status_waiters.erase(it);
      answer(status_json(*d, std::move(status)));
    });
  });
}

RunStatistics Supervisor::statistics() const {
  RunStatistics r;
  const TimePoint now = clock_.now();
  if (run_started_) r.makespan = (run_ended_ ? *run_ended_ : now) - *run_started_;
  // A workpiece is done when it rests in a workpiece place named by a final marking.
  std::vector<bool> counted(cell_.net.place_count(), false);
  for (const auto& f : cell_.finals)
    for (const auto& [p, n] : f.tokens)
      if (cell_.places[p].kind == PlaceKind::workpiece && !counted[p]) {
        counted[p] = true;
        r.workpieces_done += net_->tokens(p);
      }
  r.steps_completed = steps_completed_;
  r.steps_failed = steps_failed_;
  Duration total{};
  for (const auto& [wp, span] : workpiece_times_) total += span.second - span.first;
  if (!workpiece_times_.empty()) r.mean_cycle = total / static_cast<long>(workpiece_times_.size());
  for (const auto& d : devices_) {
    Duration busy = d->busy;
    if (d->running > 0) busy += now - d->busy_since;
    r.devices.push_back({d->spec.name, d->steps, busy});
  }
  return r;
}

// ---------------------------------------------------------------------------------------------
// Snapshots and resume (docs/journal.md, docs/reliability.md). A snapshot is the supervisor's
// whole run state after one event; resume restores the newest and replays the events after it
// with the same engine calls and the same workpiece bookkeeping that produced them.

static std::int64_t ns_of(TimePoint t) {
  return t.time_since_epoch().count();
}
static TimePoint at_ns(std::int64_t ns) {
  return TimePoint(Duration(ns));
}

Json Supervisor::interrupted_json(const Interrupted& s) const {
  Json j = {{"device", s.device}, {"instruction", s.instruction}, {"id", s.id}};
  if (s.transition) j["transition"] = cell_.net.transition(*s.transition).name;
  if (!s.workpieces.empty()) j["workpiece"] = std::abs(s.workpieces.front());
  if (!s.why.empty()) j["device_says"] = s.why;
  return j;
}

std::string Supervisor::unresolved_refusal(const std::string& what) const {
  std::string list;
  for (const auto& [id, s] : interrupted_) {
    list += list.empty() ? "" : ", ";
    list += "step " + std::to_string(id) + " (" + s.device + " " + s.instruction;
    if (s.transition) list += ", " + cell_.net.transition(*s.transition).name;
    if (!s.workpieces.empty())
      list += ", workpiece " + std::to_string(std::abs(s.workpieces.front()));
    list += ")";
  }
  return what + " refused: " + std::to_string(interrupted_.size()) +
         (interrupted_.size() == 1 ? " interrupted step has" : " interrupted steps have") +
         " no known outcome; resolve each with journal.resolve: " + list;
}

Json Supervisor::snapshot_json() const {
  const auto& net = cell_.net;
  Json marking = Json::object(), workpieces = Json::object(), in_flight = Json::object();
  for (petri::PlaceId p = 0; p < net.place_count(); ++p) {
    marking[net.place(p).name] = net_->tokens(p);
    if (!place_workpieces_[p].empty())
      workpieces[net.place(p).name] =
          std::vector<int>(place_workpieces_[p].begin(), place_workpieces_[p].end());
  }
  for (petri::TransitionId t = 0; t < net.transition_count(); ++t)
    if (net_->in_flight(t)) in_flight[net.transition(t).name] = net_->in_flight(t);
  Json running = Json::array();
  auto step = [&](InstructionId id, std::optional<petri::TransitionId> t, const std::string& device,
                  const std::string& instruction, const std::vector<int>& wp, TimePoint started) {
    Json j = {{"id", id},
              {"device", device},
              {"instruction", instruction},
              {"workpieces", wp},
              {"started_ns", ns_of(started)}};
    if (t) j["transition"] = net.transition(*t).name;
    running.push_back(std::move(j));
  };
  for (const auto& [id, st] : steps_)
    step(id, st->manual ? std::nullopt : std::optional<petri::TransitionId>(st->transition),
         st->device->spec.name, st->instruction, st->workpieces, st->started);
  for (const auto& [id, st] : interrupted_)
    step(id, st.transition, st.device, st.instruction, st.workpieces, st.started);
  Json retries = Json::array();
  for (const auto& r : retries_)
    retries.push_back(
        {{"transition", net.transition(r.transition).name}, {"workpieces", r.workpieces}});
  Json devices = Json::object();
  for (const auto& d : devices_) {
    devices[d->spec.name] = {{"steps", d->steps}, {"busy_ns", d->busy.count()}};
    if (d->recovering) devices[d->spec.name]["recovering"] = d->recovering_code;
  }
  Json times = Json::array();
  for (const auto& [wp, span] : workpiece_times_)
    times.push_back({wp, ns_of(span.first), ns_of(span.second)});
  Json j = {{"run", run_},
            {"time_ns", ns_of(clock_.now())},
            {"state", packml::to_string(state_)},
            {"mode", packml::to_string(mode_)},
            {"reason", reason_},
            {"marking", marking},
            {"workpieces", workpieces},
            {"in_flight", in_flight},
            {"running", running},
            {"retries", retries},
            {"next_workpiece", next_workpiece_},
            {"next_instruction", next_instruction_},
            {"statistics",
             {{"steps_completed", steps_completed_},
              {"steps_failed", steps_failed_},
              {"devices", devices},
              {"workpiece_times", times}}}};
  Json dropped = Json::array();
  for (const auto& [key, n] : dropped_events_) dropped.push_back({key.first, key.second, n});
  j["dropped_events"] = std::move(dropped);
  if (!cell_.handovers.empty()) {
    Json waiting = Json::object(), received = Json::object();
    for (const auto& [p, wps] : unacknowledged_)
      if (!wps.empty()) waiting[net.place(p).name] = std::vector<int>(wps.begin(), wps.end());
    for (const auto& [id, at] : received_) received[id] = {at.first, at.second};
    j["handovers"] = {{"unacknowledged", std::move(waiting)}, {"received", std::move(received)}};
  }
  if (run_started_) j["run_started_ns"] = ns_of(*run_started_);
  if (run_ended_) j["run_ended_ns"] = ns_of(*run_ended_);
  return j;
}

void Supervisor::restore(const Json& s) {
  const auto& net = cell_.net;
  auto place = [&](const std::string& name) {
    auto p = net.find_place(name);
    if (!p)
      throw ResumeError("the snapshot names a place \"" + name + "\" this cell does not have");
    return *p;
  };
  auto transition = [&](const std::string& name) {
    auto t = net.find_transition(name);
    if (!t)
      throw ResumeError("the snapshot names a transition \"" + name + "\" this cell does not have");
    return *t;
  };
  petri::Marking m(net.place_count(), 0);
  for (const auto& [name, n] : s.at("marking").items()) m[place(name)] = n.get<petri::Tokens>();
  net_ = std::make_unique<petri::PetriNet>(net, std::move(m));
  for (const auto& [name, n] : s.at("in_flight").items())
    for (std::uint32_t i = 0; i < n.get<std::uint32_t>(); ++i)
      net_->resume_in_flight(transition(name));
  place_workpieces_.assign(net.place_count(), {});
  for (const auto& [name, ids] : s.at("workpieces").items())
    for (int wp : ids.get<std::vector<int>>()) place_workpieces_[place(name)].push_back(wp);
  next_workpiece_ = s.at("next_workpiece").get<int>();
  next_instruction_ = s.at("next_instruction").get<InstructionId>();
  retries_.clear();
  for (const auto& r : s.at("retries"))
    retries_.push_back({transition(r.at("transition").get<std::string>()),
                        r.at("workpieces").get<std::vector<int>>()});
  interrupted_.clear();
  for (const auto& r : s.at("running")) {
    Interrupted st;
    st.id = r.at("id").get<InstructionId>();
    if (r.contains("transition")) st.transition = transition(r.at("transition").get<std::string>());
    st.device = r.at("device").get<std::string>();
    st.instruction = r.at("instruction").get<std::string>();
    st.workpieces = r.at("workpieces").get<std::vector<int>>();
    st.started = at_ns(r.at("started_ns").get<std::int64_t>());
    interrupted_.emplace(st.id, std::move(st));
  }
  state_ = packml::parse_state(s.at("state").get<std::string>()).value_or(State::Held);
  mode_ = packml::parse_mode(s.at("mode").get<std::string>()).value_or(Mode::Production);
  reason_ = s.value("reason", "");
  const Json& st = s.at("statistics");
  steps_completed_ = st.at("steps_completed").get<std::uint64_t>();
  steps_failed_ = st.at("steps_failed").get<std::uint64_t>();
  for (auto& d : devices_)
    if (auto it = st.at("devices").find(d->spec.name); it != st.at("devices").end()) {
      d->steps = it->at("steps").get<std::uint64_t>();
      d->busy = Duration(it->at("busy_ns").get<std::int64_t>());
      d->recovering = it->contains("recovering");
      d->recovering_code = it->value("recovering", std::string());
    }
  workpiece_times_.clear();
  for (const auto& w : st.at("workpiece_times"))
    workpiece_times_[w.at(0).get<int>()] = {at_ns(w.at(1).get<std::int64_t>()),
                                            at_ns(w.at(2).get<std::int64_t>())};
  dropped_events_.clear();
  for (const auto& x : s.value("dropped_events", Json::array()))
    dropped_events_[{x.at(0).get<std::string>(), x.at(1).get<std::string>()}] =
        x.at(2).get<std::uint64_t>();
  if (auto h = s.find("handovers"); h != s.end()) {
    for (const auto& [name, wps] : h->at("unacknowledged").items()) {
      const petri::PlaceId p = place(name);
      if (!cell_.find_handover(p) || !cell_.find_handover(p)->outgoing)
        throw ResumeError("the snapshot has handovers from \"" + name +
                          "\", which hands nothing over in this cell");
      for (int wp : wps.get<std::vector<int>>()) unacknowledged_[p].insert(wp);
    }
    for (const auto& [id, at] : h->at("received").items()) {
      received_[id] = {at.at(0).get<std::string>(), at.at(1).get<int>()};
      ++received_count_[at.at(0).get<std::string>()];
    }
  }
  if (s.contains("run_started_ns")) run_started_ = at_ns(s["run_started_ns"].get<std::int64_t>());
  if (s.contains("run_ended_ns")) run_ended_ = at_ns(s["run_ended_ns"].get<std::int64_t>());
}

// One recorded event applied again, as the code that published it changed the run.
void Supervisor::replay(const Event& e) {
  const Json& d = e.data;
  auto transition = [&]() -> std::optional<petri::TransitionId> {
    auto it = d.find("transition");
    if (it == d.end() || !it->is_string()) return std::nullopt;
    auto t = cell_.net.find_transition(it->get<std::string>());
    if (!t)
      throw ResumeError("it names a transition \"" + it->get<std::string>() +
                        "\" this cell does not have");
    return t;
  };
  auto running = [&]() -> Interrupted* {
    auto it = interrupted_.find(d.at("id").get<InstructionId>());
    return it == interrupted_.end() ? nullptr : &it->second;
  };
  if (e.kind == "state") {
    state_ = packml::parse_state(d.at("state").get<std::string>()).value_or(state_);
    reason_ = d.value("reason", "");
    if (state_ == State::Starting && !run_started_) run_started_ = e.time;
    if (state_ == State::Complete) run_ended_ = e.time;
  } else if (e.kind == "mode") {
    mode_ = packml::parse_mode(d.at("mode").get<std::string>()).value_or(mode_);
  } else if (e.kind == "run" || e.kind == "cell.reloaded") {
    reset_net();
  } else if (e.kind == "step.start") {
    Interrupted st;
    st.id = d.at("id").get<InstructionId>();
    st.device = d.value("device", "");
    st.instruction = d.value("instruction", "");
    st.started = e.time;
    st.transition = transition();
    next_instruction_ = std::max(next_instruction_, st.id + 1);
    if (st.transition) {
      const auto& tr = cell_.net.transition(*st.transition);
      if (d.value("retry", false)) {
        auto it = std::find_if(retries_.begin(), retries_.end(),
                               [&](const Retry& r) { return r.transition == *st.transition; });
        if (it == retries_.end())
          throw ResumeError("a step is sent again that had not been kept to be");
        st.workpieces = std::move(it->workpieces);
        retries_.erase(it);
      } else {
        st.workpieces = take_workpieces(tr);
        net_->start(*st.transition);
      }
      for (int wp : st.workpieces)
        if (wp > 0) workpiece_times_.try_emplace(wp, e.time, e.time);
    }
    const InstructionId started_id = st.id;
    interrupted_[started_id] = std::move(st);
  } else if (e.kind == "step.complete" || e.kind == "step.fail") {
    Interrupted* st = running();
    if (!st) return;  // a manual step started before the snapshot's run, or already applied
    if (st->transition) {
      const auto& tr = cell_.net.transition(*st->transition);
      for (int wp : st->workpieces)
        if (wp > 0) workpiece_times_[wp].second = e.time;
      if (DeviceSlot* slot = find_slot(st->device)) ++slot->steps;
      if (e.kind == "step.complete") {
        ++steps_completed_;
        net_->complete(*st->transition);
        put_workpieces(tr, tr.out, st->workpieces);
        if (st->instruction == reset_fault_instruction)
          if (DeviceSlot* slot = find_slot(st->device)) slot->recovering = false;
      } else {
        ++steps_failed_;
        if (d.value("routed", "") == "fail") {
          // As it was routed then: by its code's route or the fail arcs.
          const auto* err = d.contains("error") && d["error"].is_object() ? &d["error"] : nullptr;
          const std::string code = err && err->contains("code") && (*err)["code"].is_string()
                                       ? (*err)["code"].get<std::string>()
                                       : "";
          net_->fail(*st->transition, code);
          put_workpieces(tr, tr.failure_out(code), st->workpieces);
        } else {
          retries_.push_back({*st->transition, st->workpieces});
        }
      }
    }
    const InstructionId id = st->id;
    interrupted_.erase(id);
  } else if (e.kind == "device.fault" && d.contains("tokens") && d["tokens"].is_object()) {
    // A fault routed into the net: its tokens, as they were put then, and the device recovering.
    if (DeviceSlot* slot = find_slot(d.value("device", ""))) {
      slot->recovering = true;
      slot->recovering_code = d.value("code", "");
    }
    for (auto& [place, n] : d["tokens"].items()) {
      auto p = cell_.net.find_place(place);
      if (!p)
        throw ResumeError("a routed fault names a place \"" + place + "\" this cell does not have");
      if (!n.is_number_unsigned() ||
          n.get<std::uint64_t>() > std::numeric_limits<petri::Tokens>::max())
        throw ResumeError("a routed fault puts " + n.dump() + " tokens into \"" + place +
                          "\", which is not a token count");
      net_->deposit(*p, n.get<petri::Tokens>());
    }
  } else if (e.kind == "device.event" && d.value("outcome", "") == "dropped") {
    dropped_events_[{d.value("device", ""), d.value("event", "")}] =
        d.value("dropped", std::uint64_t{0});
  } else if (e.kind == "device.event" && d.value("outcome", "") == "buffered") {
    // A device event kept as a token in its event place.
    const EventMeaning* spec = cell_.find_event(d.value("device", ""), d.value("event", ""));
    if (spec && spec->place) net_->deposit(*spec->place);
  } else if (e.kind == "handover.acked") {
    auto p = cell_.net.find_place(d.value("place", ""));
    if (!p || !cell_.find_handover(*p) || !cell_.find_handover(*p)->outgoing)
      throw ResumeError("it acknowledges a handover from \"" + d.value("place", "") +
                        "\", which hands nothing over in this cell");
    unacknowledged_[*p].erase(d.at("workpiece").get<int>());
  } else if (e.kind == "handover.received") {
    auto p = cell_.net.find_place(d.value("place", ""));
    if (!p || !cell_.find_handover(*p) || cell_.find_handover(*p)->outgoing)
      throw ResumeError("it receives a workpiece into \"" + d.value("place", "") +
                        "\", which receives no handover in this cell");
    const int wp = d.at("workpiece").get<int>();
    receive(*p, d.value("handover", ""), d.at("id").get<std::string>(), wp);
    next_workpiece_ = std::max(next_workpiece_, wp + 1);
  } else if (e.kind == "fire") {
    auto t = transition();
    if (!t) return;
    const auto& tr = cell_.net.transition(*t);
    auto wp = take_workpieces(tr);
    net_->fire(*t);
    put_workpieces(tr, tr.out, wp);
  }
}

std::map<InstructionId, QueriedOutcome> Supervisor::ask_outcomes(
    const std::map<InstructionId, Interrupted>& steps) {
  struct Answers {
    std::mutex mutex;
    std::condition_variable cv;
    std::map<InstructionId, QueriedOutcome> got;
  };
  auto answers = std::make_shared<Answers>();
  std::set<InstructionId> waiting;
  for (const auto& [id, st] : steps) {
    if (!st.transition) continue;  // a manual instruction is let go whatever became of it
    DeviceSlot* slot = find_slot(st.device);
    if (!slot || !slot->device || slot->abandoned) continue;
    // The journal records a step's device, instruction and transition; its args are the
    // transition's, from the same cell file (the run's hash says so).
    Instruction instruction{id, st.instruction, cell_.transitions[*st.transition].step->args};
    OutcomeAnswer answer = [answers, id = id](QueriedOutcome q) {
      std::lock_guard lock(answers->mutex);
      answers->got.try_emplace(id, std::move(q));
      answers->cv.notify_all();
    };
    auto r = run_call(*slot, "query_outcome()", [dev = slot->device.get(), instruction, answer] {
      dev->query_outcome(instruction, answer);
    });
    if (!r.returned) continue;
    if (r.error) {
      try {
        std::rethrow_exception(r.error);
      } catch (const std::exception& e) {
        spdlog::warn("[{}] query_outcome() of step {} threw: {}; its outcome is unknown", st.device,
                     id, e.what());
      } catch (...) {
        spdlog::warn("[{}] query_outcome() of step {} threw; its outcome is unknown", st.device,
                     id);
      }
      continue;
    }
    waiting.insert(id);
  }
  auto all_in = [&] {
    std::lock_guard lock(answers->mutex);
    for (auto id : waiting)
      if (!answers->got.contains(id)) return false;
    return true;
  };
  // A device that asks its hardware answers once its I/O is done: on its own thread in real
  // time, on this one (the supervisor's io_context, not running yet) otherwise.
  if (threads_) {
    const auto until = std::chrono::steady_clock::now() + options_.outcome_timeout;
    std::unique_lock lock(answers->mutex);
    answers->cv.wait_until(lock, until, [&] {
      for (auto id : waiting)
        if (!answers->got.contains(id)) return false;
      return true;
    });
  } else {
    const TimePoint until = clock_.now() + options_.outcome_timeout;
    while (!all_in() && clock_.now() < until) {
      if (io_.stopped()) io_.restart();
      if (virtual_clock_) {
        if (io_.poll() == 0 && !virtual_clock_->advance()) break;  // nothing left to happen
      } else {
        io_.run_one_for(std::chrono::milliseconds(10));
      }
    }
  }
  std::lock_guard lock(answers->mutex);
  for (auto id : waiting)
    if (!answers->got.contains(id)) {
      const auto& st = steps.at(id);
      spdlog::warn(
          "[{}] no answer from query_outcome() of step {} ({}) within {}; its outcome is "
          "unknown",
          st.device, id, st.instruction, seconds_text(options_.outcome_timeout));
    }
  return std::move(answers->got);
}

ResumeSummary Supervisor::resume(const Json* snapshot, const std::vector<Event>& tail,
                                 std::uint64_t last_seq) {
  reset_net();
  try {
    if (snapshot && !snapshot->is_null()) restore(*snapshot);
  } catch (const ResumeError& e) {
    throw ResumeError(std::string("the newest snapshot: ") + e.what());
  } catch (const std::exception& e) {
    throw ResumeError(std::string("the newest snapshot cannot be read: ") + e.what());
  }
  for (const auto& e : tail) {
    try {
      replay(e);
    } catch (const std::exception& ex) {
      throw ResumeError("event " + std::to_string(e.seq) + " (" + e.kind +
                        ") cannot be applied: " + ex.what());
    }
  }
  seq_ = last_seq;
  // The cell clock began again with this process: the run's times move by the time it lost, as
  // if the restart had taken no time, so durations and statistics stay meaningful.
  std::optional<TimePoint> last_time;
  if (!tail.empty())
    last_time = tail.back().time;
  else if (snapshot && snapshot->contains("time_ns"))
    last_time = at_ns((*snapshot)["time_ns"].get<std::int64_t>());
  if (last_time) {
    const Duration shift = clock_.now() - *last_time;
    if (run_started_) *run_started_ += shift;
    if (run_ended_) *run_ended_ += shift;
    for (auto& [wp, span] : workpiece_times_) {
      span.first += shift;
      span.second += shift;
    }
    for (auto& [id, st] : interrupted_) st.started += shift;
  }
  ResumeSummary sum;
  sum.was = state_;
  sum.workpieces_done = statistics().workpieces_done;
  sum.steps_running = interrupted_.size();
  const State was = state_;
  state_ = State::Stopped;  // until the devices are up; enter() below says where the cell is

  Json data = {{"run", run_},
               {"state", packml::to_string(was)},
               {"workpieces_done", sum.workpieces_done},
               {"steps_running", sum.steps_running},
               {"from_seq", tail.empty() ? last_seq : tail.front().seq}};
  publish("run.resumed", std::move(data));

  // What each device knows of its interrupted steps, asked before the devices are activated
  // (a bring-up may reset what a device could tell, a drive's target register for one), and
  // applied as a completion would have been.
  auto steps = std::move(interrupted_);
  interrupted_.clear();
  auto answers = ask_outcomes(steps);

  std::string inactive;
  for (auto& d : devices_)
    if (!activate(*d) && inactive.empty())
      inactive = "device \"" + d->spec.name + "\" is not active" +
                 (d->fault.empty() ? "" : ": " + d->fault);

  for (auto& [id, st] : steps) {
    DeviceSlot* slot = find_slot(st.device);
    QueriedOutcome q;
    if (slot && slot->recovering && st.transition && st.instruction != reset_fault_instruction) {
      // Nothing but reset_fault starts on a recovering device: this step ran when the routed
      // fault came, and failed by its code right after, whatever the device says of it now.
      q.kind = QueriedOutcome::Kind::failed;
      q.code = slot->recovering_code;
      q.message = "device " + st.device + " fault: " + q.code +
                  " (the journal ends before this step's failure)";
    } else if (auto it = answers.find(id); it != answers.end()) {
      q = std::move(it->second);
    }
    Json ev = interrupted_json(st);
    ev["resumed"] = true;
    if (!st.transition) {
      // A manual instruction belongs to no workpiece: it is reported and let go.
      ev["error"] = {{"code", "interrupted"},
                     {"message", "a manual instruction was running when cellvisord stopped"}};
      publish("step.fail", std::move(ev));
      continue;
    }
    const auto& tr = cell_.net.transition(*st.transition);
    using Kind = QueriedOutcome::Kind;
    if (q.kind == Kind::unknown) {
      st.why = q.message;  // what the device could tell, for the operator
      interrupted_.emplace(id, std::move(st));
      continue;
    }
    const TimePoint now = clock_.now();
    for (int wp : st.workpieces)
      if (wp > 0) workpiece_times_[wp].second = now;
    if (slot) ++slot->steps;
    if (q.kind == Kind::done) {
      ++steps_completed_;
      net_->complete(*st.transition);
      put_workpieces(tr, tr.out, st.workpieces);
      ev["result"] = q.result;
      publish("step.complete", std::move(ev));
      continue;
    }
    const bool failed = q.kind == Kind::failed;
    if (failed) ++steps_failed_;
    const std::string code = failed ? (q.code.empty() ? "failed" : q.code) : "not_started";
    ev["error"] = {{"code", code},
                   {"message", failed ? q.message : "the device never received it"}};
    if (failed) {
      route_failure(*st.transition, code, st.workpieces, ev);
    } else {
      retries_.push_back({*st.transition, st.workpieces});  // sent again on Unhold or Start
      ev["routed"] = "retry";
    }
    publish("step.fail", std::move(ev));
  }
  for (const auto& [id, st] : interrupted_) sum.unresolved.push_back(interrupted_json(st).dump());
  watch_invariants("the outcomes of the steps that ran before the restart");

  // A resumed cell does not move by itself: a producing cell comes back Held for the operator.
  std::string why = "resumed run " + std::to_string(run_) + " after a restart";
  if (!interrupted_.empty())
    why += "; " + unresolved_refusal("Unhold");
  else if (!inactive.empty())
    why += "; " + inactive;
  switch (was) {
    case State::Idle:
    case State::Resetting:
      enter(inactive.empty() && interrupted_.empty() ? State::Idle : State::Stopped, why);
      break;
    case State::Stopped:
    case State::Stopping:
    case State::Clearing:
      enter(State::Stopped, why);
      break;
    case State::Aborted:
    case State::Aborting:
      enter(State::Aborted, why);
      break;
    case State::Complete:
    case State::Completing:
      // Completing still waits for the next cell of the line to acknowledge what it was sent.
      enter(pending_handovers().empty() ? State::Complete : State::Completing, why);
      break;
    default:
      enter(State::Held, why);
      break;
  }
  sum.state = state_;
  return sum;
}

// ---------------------------------------------------------------------------------------------
// Handovers of a line. An outgoing workpiece stays in its place (the cell's exit, which nothing
// takes from) and is pending until acknowledged; an incoming one is journalled before it is
// acknowledged, so that after a restart of either cell it is neither lost nor received twice.

static std::string handover_id(const Cell& cell, std::int64_t run, int workpiece) {
  return cell.name + "/" + std::to_string(run) + "/" + std::to_string(workpiece);
}

std::vector<OutgoingHandover> Supervisor::pending_handovers() const {
  std::vector<OutgoingHandover> out;
  for (const auto& h : cell_.handovers) {
    if (!h.outgoing) continue;
    for (int wp : unacknowledged_.at(h.place)) {
      Json data = Json::object();
      if (auto it = workpiece_times_.find(wp); it != workpiece_times_.end())
        data["cycle_s"] = to_seconds(it->second.second - it->second.first);
      out.push_back({h.name, handover_id(cell_, run_, wp), cell_.name, run_, wp, std::move(data)});
    }
  }
  return out;
}

bool Supervisor::handover_acknowledged(const std::string& name, const std::string& id,
                                       const std::string& by) {
  // The id ends in the workpiece's number: "<cell>/<run>/<workpiece>".
  const auto slash = id.rfind('/');
  int wp = 0;
  if (slash == std::string::npos ||
      std::from_chars(id.data() + slash + 1, id.data() + id.size(), wp).ptr != id.data() + id.size())
    return false;
  for (const auto& h : cell_.handovers) {
    if (!h.outgoing || h.name != name) continue;
    auto& waiting = unacknowledged_[h.place];
    if (!waiting.contains(wp) || handover_id(cell_, run_, wp) != id) return false;
    waiting.erase(wp);
    publish("handover.acked", {{"handover", name},
                               {"id", id},
                               {"place", cell_.net.place(h.place).name},
                               {"workpiece", wp},
                               {"by", by}});
    schedule_pump();  // Completing may be done now
    return true;
  }
  return false;
}

void Supervisor::receive(petri::PlaceId place, const std::string& handover, const std::string& id,
                         int wp) {
  received_[id] = {handover, wp};
  ++received_count_[handover];
  net_->deposit(place);
  place_workpieces_[place].push_back(wp);
}

bool Supervisor::waiting_for_handovers() const {
  for (const auto& h : cell_.handovers) {
    if (h.outgoing) continue;
    auto it = received_count_.find(h.name);
    if ((it == received_count_.end() ? 0 : it->second) < h.expect) return true;
  }
  return false;
}

HandInResult Supervisor::hand_in(const IncomingHandover& in) {
  const HandoverSpec* spec = nullptr;
  for (const auto& h : cell_.handovers)
    if (!h.outgoing && h.name == in.name) spec = &h;
  HandInResult r;
  if (!spec) {
    r.reason = "cell " + cell_.name + " receives no handover \"" + in.name + "\"";
    return r;
  }
  if (auto it = received_.find(in.id); it != received_.end()) {
    r.kind = HandInResult::Kind::duplicate;
    r.workpiece = it->second.second;
    return r;
  }
  if (!recording_error_.empty()) {
    r.reason = unrecorded_refusal("receiving a workpiece");
    return r;
  }
  const int wp = next_workpiece_++;
  receive(spec->place, in.name, in.id, wp);
  const std::string& place = cell_.net.place(spec->place).name;
  publish("handover.received",
          {{"handover", in.name},
           {"id", in.id},
           {"place", place},
           {"workpiece", wp},
           {"from", {{"cell", in.cell}, {"run", in.run}, {"workpiece", in.workpiece}}},
           {"data", in.data}});
  if (!recording_error_.empty()) {
    // Not in the journal, so not acknowledged; the cell holds and refuses every later one.
    r.reason = unrecorded_refusal("receiving a workpiece");
    return r;
  }
  spdlog::info("workpiece {} of {} (run {}) arrived in {} as workpiece {}", in.workpiece, in.cell,
               in.run, place, wp);
  watch_invariants("the arrival of a workpiece in " + place);
  schedule_pump();
  r.kind = HandInResult::Kind::accepted;
  r.workpiece = wp;
  return r;
}

CommandResult Supervisor::resolve(InstructionId id, Resolution outcome, const std::string& by) {
  auto it = interrupted_.find(id);
  if (it == interrupted_.end()) {
    std::string list;
    for (const auto& [n, st] : interrupted_) list += (list.empty() ? "" : ", ") + std::to_string(n);
    return {false,
            "step " + std::to_string(id) + " is not an interrupted step" +
                (list.empty() ? " (there are none)" : " (interrupted: " + list + ")"),
            state_};
  }
  Interrupted st = std::move(it->second);
  interrupted_.erase(it);
  static const char* names[] = {"done", "retry", "failed"};
  Json ev = interrupted_json(st);
  ev["resolved"] = {{"outcome", names[static_cast<int>(outcome)]}, {"by", by}};
  if (!st.transition) {
    ev["error"] = {{"code", "interrupted"}, {"message", "resolved by the operator"}};
    publish("step.fail", std::move(ev));
    return {true, {}, state_};
  }
  const auto& tr = cell_.net.transition(*st.transition);
  const TimePoint now = clock_.now();
  for (int wp : st.workpieces)
    if (wp > 0) workpiece_times_[wp].second = now;
  if (DeviceSlot* slot = find_slot(st.device)) ++slot->steps;
  if (outcome == Resolution::done) {
    ++steps_completed_;
    net_->complete(*st.transition);
    put_workpieces(tr, tr.out, st.workpieces);
    ev["result"] = Json::object();
    publish("step.complete", std::move(ev));
  } else {
    ++steps_failed_;
    ev["error"] = {{"code", "interrupted"},
                   {"message", std::string("the operator resolved it as ") +
                                   names[static_cast<int>(outcome)]}};
    if (outcome == Resolution::failed) {
      route_failure(*st.transition, "interrupted", st.workpieces, ev);
    } else {
      retries_.push_back({*st.transition, st.workpieces});
      ev["routed"] = "retry";
    }
    publish("step.fail", std::move(ev));
  }
  spdlog::info("interrupted step {} ({} {}) resolved as {} by {}", id, st.device, st.instruction,
               names[static_cast<int>(outcome)], by);
  watch_invariants("the operator's resolution of an interrupted step of " + tr.name);
  if (interrupted_.empty() && state_ == State::Held &&
      reason_.find("interrupted step") != std::string::npos)
    reason_ =
        "resumed run " + std::to_string(run_) + " after a restart; every interrupted step resolved";
  return {true, {}, state_};
}

}  // namespace cellvisor::server
