#include <fcntl.h>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <boost/asio/io_context.hpp>
#include <boost/asio/post.hpp>
#include <cellvisor/clocks.hpp>
#include <cellvisor/device_json.hpp>
#include <cellvisor/server/cell.hpp>
#include <cellvisor/server/device_settings.hpp>
#include <cellvisor/server/device_thread.hpp>
#include <cellvisor/server/devhost/host.hpp>
#include <cellvisor/server/devhost/link.hpp>
#include <cellvisor/server/plugin_registry.hpp>
#include <cellvisor/server/watchdog.hpp>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <future>
#include <map>
#include <mutex>

namespace cellvisor::server::devhost {

namespace {

// What the host knows of an instruction it was asked to execute.
struct Record {
  std::string name;
  bool finished = false;
  bool this_run = true;  // started by this run of the host (else: read from the log)
  Outcome outcome;
};

}  // namespace

struct Host::Impl final : DeviceContext, Logger {
  HostOptions options;
  const PluginRegistry& plugins;
  boost::asio::io_context main_io;
  RealClock clock_;
  std::unique_ptr<DeviceThread> thread;
  std::unique_ptr<Watchdog> watchdog;
  std::unique_ptr<Link> link;

  // Touched on the device's thread only.
  DevicePtr device{nullptr, nullptr};
  std::string device_name = "device";
  std::string type;
  Json config;
  std::filesystem::path cell_dir = ".";
  Json frames = Json::object();
  DeviceDescription description;
  bool configured = false;
  std::map<InstructionId, Record> records;
  int log_fd = -1;

  Impl(HostOptions o, const PluginRegistry& p) : options(std::move(o)), plugins(p) {}

  // --- DeviceContext -------------------------------------------------------------------------
  const std::string& name() const override { return device_name; }
  boost::asio::any_io_executor executor() override { return thread->executor(); }
  Clock& clock() override { return clock_; }
  Logger& logger() override { return *this; }
  void emit(std::string_view event, Json data) override {
    link->send("event", 0, {{"name", std::string(event)}, {"data", std::move(data)}});
  }
  void fault(std::string code, std::string message) override {
    link->send("fault", 0, {{"code", std::move(code)}, {"message", std::move(message)}});
  }
  std::filesystem::path resolve_path(std::string_view path) const override {
    return resolve_named_file(cell_dir, path);
  }
  std::optional<Json> frame(std::string_view n) const override {
    auto it = frames.find(std::string(n));
    if (it == frames.end()) return std::nullopt;
    return *it;
  }
  void log(LogLevel level, std::string_view message) override {
    static constexpr spdlog::level::level_enum map[] = {spdlog::level::trace, spdlog::level::debug,
                                                        spdlog::level::info, spdlog::level::warn,
                                                        spdlog::level::err};
    spdlog::log(map[static_cast<int>(level)], "[{}] {}", device_name, message);
  }

  // --- the record ----------------------------------------------------------------------------
  void open_log() {
    if (options.log.empty()) return;
    {
      std::ifstream in(options.log);
      std::string line;
      std::size_t n = 0;
      while (std::getline(in, line)) {
        ++n;
        if (line.empty()) continue;
        try {
          const Json j = Json::parse(line);
          const auto id = j.at("id").get<InstructionId>();
          Record& r = records[id];
          r.this_run = false;
          r.name = j.value("instruction", r.name);
          if (j.value("event", "") == "end") {
            r.finished = true;
            r.outcome = j.at("outcome").get<Outcome>();
          }
        } catch (const std::exception& e) {
          // A line cut short by a crash mid-write; the rest still counts.
          spdlog::warn("devhost {}: log {} line {} is not a record ({}); skipped", options.name,
                       options.log.string(), n, e.what());
        }
      }
    }
    log_fd = ::open(options.log.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
    if (log_fd < 0)
      throw std::runtime_error("cannot open the log " + options.log.string() + ": " +
                               std::strerror(errno));
  }
  void append(const Json& j) {
    if (log_fd < 0) return;
    const std::string line = j.dump(-1, ' ', false, Json::error_handler_t::replace) + "\n";
    if (::write(log_fd, line.data(), line.size()) != static_cast<ssize_t>(line.size()))
      spdlog::error("devhost {}: cannot write the log {}: {}", options.name,
                    options.log.string(), std::strerror(errno));
  }

  // --- requests ------------------------------------------------------------------------------
  void reply(std::uint64_t seq, Json body) { link->send("reply", seq, body); }
  void refuse(std::uint64_t seq, const std::string& why) { reply(seq, {{"error", why}}); }

  // Runs on Fast DDS's thread: everything goes to the device's thread.
  void on_message(Message m) {
    if (m.kind == "emergency_stop") {
      // Always accepted: ahead of nothing, but never refused.
      thread->post("emergency_stop()", [this] { guarded_call("emergency_stop()", [&] {
                                           if (device) device->emergency_stop();
                                         }); });
      return;
    }
    const char* what = call_name(m.kind);
    thread->post(what, [this, m = std::move(m)]() mutable { handle(m); });
  }
  static const char* call_name(const std::string& kind) {
    static const std::map<std::string, const char*> names = {
        {"attach", "attach"},           {"configure", "configure()"},
        {"describe", "describe()"},     {"check", "check()"},
        {"activate", "activate()"},     {"deactivate", "deactivate()"},
        {"execute", "execute()"},       {"cancel", "cancel()"},
        {"reset_fault", "reset_fault()"}, {"status", "status()"},
        {"query_outcome", "query_outcome()"}};
    auto it = names.find(kind);
    return it == names.end() ? "an unknown request" : it->second;
  }
  template <class F>
  bool guarded_call(const char* what, F&& f) {
    try {
      f();
      return true;
    } catch (const std::exception& e) {
      fault("exception", std::string(what) + " threw: " + e.what());
    } catch (...) {
      fault("exception", std::string(what) + " threw a non-standard exception");
    }
    return false;
  }

  void handle(Message& m) {
    const std::uint64_t seq = m.seq;
    const Json& b = m.body;
    try {
      if (m.kind == "attach") {
        Json r = {{"configured", configured}, {"host", options.name}};
        if (configured) r["type"] = type;
        reply(seq, r);
      } else if (m.kind == "configure") {
        configure(seq, b);
      } else if (m.kind == "execute") {
        execute(b.at("instruction").get<Instruction>());
      } else if (!configured) {
        if (m.kind == "cancel") return;
        refuse(seq, std::string("the host has no device configured yet (") + call_name(m.kind) +
                        " before configure())");
      } else if (m.kind == "describe") {
        reply(seq, {{"description", device->describe()}});
      } else if (m.kind == "check") {
        auto problem = device->check(b.at("instruction").get<Instruction>());
        reply(seq, {{"problem", problem ? Json(*problem) : Json(nullptr)}});
      } else if (m.kind == "activate") {
        device->activate();
        reply(seq, Json::object());
      } else if (m.kind == "deactivate") {
        device->deactivate();
        reply(seq, Json::object());
      } else if (m.kind == "cancel") {
        device->cancel(b.at("id").get<InstructionId>());
      } else if (m.kind == "reset_fault") {
        reply(seq, {{"cleared", device->reset_fault()}});
      } else if (m.kind == "status") {
        reply(seq, {{"status", device->status()}});
      } else if (m.kind == "query_outcome") {
        query_outcome(seq, b.at("instruction").get<Instruction>());
      } else {
        refuse(seq, "unknown request \"" + m.kind + "\"");
      }
    } catch (const ConfigError& e) {
      reply(seq, {{"error", e.what()}, {"pointer", e.pointer()}});
    } catch (const std::exception& e) {
      if (m.kind == "execute" || m.kind == "cancel")
        fault("exception", std::string(call_name(m.kind)) + " threw: " + e.what());
      else
        refuse(seq, std::string(call_name(m.kind)) + " threw: " + e.what());
    } catch (...) {
      refuse(seq, std::string(call_name(m.kind)) + " threw a non-standard exception");
    }
  }

  void configure(std::uint64_t seq, const Json& b) {
    const std::string t = b.at("type").get<std::string>();
    const Json c = b.at("config");
    if (configured) {
      // The same proxy again (it lost sight of this host for a while): nothing changes.
      if (t == type && c == config) {
        reply(seq, {{"description", description}});
        return;
      }
      refuse(seq, "the host already serves device \"" + device_name + "\" of type " + type +
                      "; start another host for another device");
      return;
    }
    if (!plugins.has_type(t)) {
      std::string known;
      for (const auto& k : plugins.types()) known += (known.empty() ? "" : ", ") + k;
      reply(seq, {{"error", "no plugin of this host provides device type \"" + t +
                                "\" (loaded types: " + (known.empty() ? "none" : known) + ")"},
                  {"pointer", "/type"}});
      return;
    }
    device_name = b.value("device", std::string("device"));
    cell_dir = b.value("cell_dir", std::string("."));
    frames = b.value("frames", Json::object());
    DeviceSpec spec;
    spec.name = device_name;
    spec.type = t;
    spec.config = c;
    CheckedSettings checked = check_device_settings("", spec, plugins.settings_schema(t));
    if (!checked.diagnostics.empty()) {
      Json list = Json::array();
      const std::string base = "/devices/" + pointer_token(device_name);
      for (const auto& d : checked.diagnostics) {
        std::string p = d.pointer;
        if (p.rfind(base, 0) == 0) p = p.substr(base.size());
        list.push_back({{"pointer", p}, {"message", d.message}});
      }
      reply(seq, {{"error", checked.diagnostics.front().message},
                  {"pointer", list.front()["pointer"]},
                  {"diagnostics", list}});
      return;
    }
    device = plugins.create(t);
    device->configure(checked.config, *this);
    description = device->describe();
    type = t;
    config = c;
    configured = true;
    spdlog::info("devhost {}: device \"{}\" of type {} configured", options.name, device_name, t);
    reply(seq, {{"description", description}});
  }

  void send_done(InstructionId id, const Outcome& o) {
    link->send("done", 0, {{"id", id}, {"outcome", o}});
  }

  void execute(Instruction ins) {
    if (auto it = records.find(ins.id); it != records.end()) {
      Record& r = it->second;
      spdlog::info("devhost {}: instruction {} ({}) again: {}", options.name, ins.id, ins.name,
                   r.finished ? "answered with its outcome" : "it is still running");
      link->send("accepted", 0, {{"id", ins.id}});
      if (r.finished) {
        send_done(ins.id, r.outcome);
      } else if (!r.this_run) {
        // A previous run of the host started it and did not finish it: it stopped midway.
        r.finished = true;
        r.outcome = Outcome::failure(
            "interrupted", ins.name + " was running when a previous run of device host " +
                               options.name + " ended");
        append({{"event", "end"}, {"id", ins.id}, {"outcome", r.outcome}});
        send_done(ins.id, r.outcome);
      }
      return;
    }
    if (!configured) {
      link->send("accepted", 0, {{"id", ins.id}});
      send_done(ins.id, Outcome::failure("device_unavailable",
                                         "the host has no device configured yet"));
      return;
    }
    // Recorded before it is acknowledged or started: a host killed right after either finds
    // it in its log when it comes back, and never runs it again.
    records[ins.id] = Record{ins.name, false, true, {}};
    append({{"event", "start"}, {"id", ins.id}, {"instruction", ins.name}, {"args", ins.args}});
    link->send("accepted", 0, {{"id", ins.id}});
    const InstructionId id = ins.id;
    auto once = std::make_shared<bool>(false);
    Completion done = [this, id, once](Outcome o) {
      if (*once) return;
      *once = true;
      Record& r = records[id];
      r.finished = true;
      r.outcome = o;
      append({{"event", "end"}, {"id", id}, {"outcome", o}});
      send_done(id, o);
    };
    try {
      device->execute(std::move(ins), done);
    } catch (const std::exception& e) {
      done(Outcome::failure("exception", std::string("execute() threw: ") + e.what()));
      fault("exception", std::string("execute() threw: ") + e.what());
    } catch (...) {
      done(Outcome::failure("exception", "execute() threw a non-standard exception"));
      fault("exception", "execute() threw a non-standard exception");
    }
  }

  void query_outcome(std::uint64_t seq, const Instruction& ins) {
    if (auto it = records.find(ins.id); it != records.end()) {
      QueriedOutcome q;
      const Record& r = it->second;
      if (!r.finished) {
        q.kind = r.this_run ? QueriedOutcome::Kind::unknown : QueriedOutcome::Kind::failed;
        q.code = "interrupted";
        q.message = "it was running when a previous run of device host " + options.name + " ended";
      } else if (r.outcome.ok) {
        q.kind = QueriedOutcome::Kind::done;
        q.result = r.outcome.result;
      } else {
        q.kind = QueriedOutcome::Kind::failed;
        q.code = r.outcome.code;
        q.message = r.outcome.message;
      }
      reply(seq, {{"outcome", q}});
      return;
    }
    device->query_outcome(ins, [this, seq](QueriedOutcome q) { reply(seq, {{"outcome", q}}); });
  }

  // The proxy vanished: stop what runs, so nothing moves without a supervisor.
  void on_peer(bool alive) {
    if (alive) {
      // Not from inside Fast DDS's callback: written from the device's thread.
      thread->post("hello", [this] { link->send("hello", 0, {{"host", options.name}}); });
      return;
    }
    thread->post("emergency_stop()", [this] {
      bool running = false;
      for (const auto& [id, r] : records) running |= r.this_run && !r.finished;
      if (!device || !running) return;
      spdlog::warn("devhost {}: the supervisor is gone; stopping device \"{}\"", options.name,
                   device_name);
      guarded_call("emergency_stop()", [&] { device->emergency_stop(); });
    });
  }

  // A call that did not return: say so and leave, the stuck thread cannot be taken back.
  [[noreturn]] void overran(const std::string& call, Watchdog::SteadyDuration elapsed) {
    const double s = std::chrono::duration<double>(elapsed).count();
    const std::string message =
        call + " did not return within " +
        fmt::format("{:.3g} s", std::chrono::duration<double>(options.watchdog).count()) + " (" +
        fmt::format("{:.3g} s", s) + " so far) in device host " + options.name +
        "; the host exits to be restarted";
    spdlog::error("devhost {}: [{}] watchdog: {}", options.name, device_name, message);
    link->send("fault", 0, {{"code", "watchdog"}, {"message", message}});
    link->flush(std::chrono::milliseconds(500));
    std::fflush(nullptr);
    ::_exit(3);
  }
};

Host::Host(HostOptions options, const PluginRegistry& plugins)
    : impl_(std::make_unique<Impl>(std::move(options), plugins)) {
  auto& im = *impl_;
  im.open_log();
  im.thread = std::make_unique<DeviceThread>(im.options.name);
  im.watchdog = std::make_unique<Watchdog>(im.options.watchdog);
  im.watchdog->watch(im.thread->monitor(), im.thread.get(),
                     [p = &im](const std::string& call, Watchdog::SteadyDuration elapsed) {
                       p->overran(call, elapsed);
                     });
  im.link = std::make_unique<Link>(
      End::host,
      LinkOptions{im.options.domain, im.options.name, im.options.lease, im.options.partition},
      [p = &im](Message m) { p->on_message(std::move(m)); },
      [p = &im](bool alive) { p->on_peer(alive); });
}

Host::~Host() {
  auto& im = *impl_;
  if (im.thread) {
    // Deactivated and destroyed on its own thread, as every call into it ran, while the link
    // still carries what it reports; requests that come meanwhile find no device.
    auto gone = std::make_shared<std::promise<void>>();
    auto done = gone->get_future();
    boost::asio::post(im.thread->executor(), [&im, gone] {
      if (im.device && im.configured) {
        try {
          im.device->deactivate();
        } catch (...) {
        }
      }
      im.configured = false;
      im.device.reset();
      gone->set_value();
    });
    if (done.wait_for(im.options.watchdog) != std::future_status::ready ||
        !im.thread->stop(im.options.watchdog)) {
      keep_until_exit(std::shared_ptr<void>(std::move(im.device)));
      DeviceThread::bury(std::move(im.thread));
    }
  }
  im.link.reset();
  im.watchdog.reset();
  if (im.log_fd >= 0) ::close(im.log_fd);
}

void Host::run() {
  auto work = boost::asio::make_work_guard(impl_->main_io);
  spdlog::info("devhost {}: serving on DDS domain {} (topics {} and {})", impl_->options.name,
               impl_->options.domain, request_topic(impl_->options.name),
               reply_topic(impl_->options.name));
  impl_->main_io.run();
}

void Host::stop() {
  boost::asio::post(impl_->main_io, [this] { impl_->main_io.stop(); });
}

}  // namespace cellvisor::server::devhost
