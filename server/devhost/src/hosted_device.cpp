#include <signal.h>
#include <spawn.h>
#include <spdlog/spdlog.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <boost/asio/post.hpp>
#include <cellvisor/clock.hpp>
#include <cellvisor/device_json.hpp>
#include <cellvisor/server/devhost/hosted_device.hpp>
#include <cellvisor/server/devhost/link.hpp>
#include <condition_variable>
#include <cstring>
#include <map>
#include <mutex>
#include <thread>

extern char** environ;

namespace cellvisor::server::devhost {

namespace {

std::string seconds(std::chrono::milliseconds d) {
  return fmt::format("{:.3g} s", std::chrono::duration<double>(d).count());
}

// The kind of the message a waiter gets when the host is lost while it waits.
constexpr const char* kLost = "lost";

}  // namespace

std::string describe_host(const HostSpec& h) {
  return h.kind == HostSpec::Kind::process ? "process host " + h.name : "host dds:" + h.name;
}

struct HostedDevice::Impl : std::enable_shared_from_this<Impl> {
  HostSpec spec;
  std::string type;
  Json frames;
  std::filesystem::path cell_dir;

  std::atomic<DeviceContext*> ctx{nullptr};
  Json config;
  bool configured = false;  // configure() succeeded once: a restarted host gets it again
  DeviceDescription description;

  mutable std::mutex mutex;
  std::uint64_t next_seq = 1;
  std::map<std::uint64_t, std::function<void(Message)>> waiters;  // by request seq
  std::uint64_t host_instance = 0;
  bool attached = false;
  bool lost = false;
  std::string lost_why;
  pid_t child = 0;

  // On the device's executor only.
  struct Pending {
    Instruction instruction;
    Completion done;
    bool accepted = false;  // the host said it has it
  };
  std::map<InstructionId, Pending> pending;

  std::unique_ptr<Link> link;  // last: its callbacks use the members above

  ~Impl() {
    link.reset();
    stop_child(true);
  }

  std::string device_name() const { return spec.device; }
  std::string who() const { return "device " + device_name() + ": " + describe_host(spec); }

  template <class F>
  void on_executor(F f) {
    DeviceContext* c = ctx.load();
    if (!c) return;
    boost::asio::post(c->executor(), [weak = weak_from_this(), f = std::move(f)]() mutable {
      if (auto self = weak.lock()) f(*self);
    });
  }

  // --- from Fast DDS's threads ---------------------------------------------------------------
  void on_message(Message m) {
    if (m.kind == "reply") {
      std::function<void(Message)> w;
      {
        std::lock_guard lock(mutex);
        auto it = waiters.find(m.seq);
        if (it == waiters.end()) return;
        w = std::move(it->second);
        waiters.erase(it);
      }
      w(std::move(m));
      return;
    }
    {
      std::lock_guard lock(mutex);
      if (!attached || lost) return;
      if (m.sender != host_instance) {
        if (m.kind != "hello") return;
      }
    }
    if (m.kind == "hello") {
      if (m.sender != current_instance())
        mark_lost("another run of the host answers: it was restarted");
      return;
    }
    if (m.kind == "accepted") {
      const auto id = m.body.value("id", InstructionId{0});
      on_executor([id](Impl& self) {
        if (auto it = self.pending.find(id); it != self.pending.end()) {
          it->second.accepted = true;
        }
      });
    } else if (m.kind == "done") {
      InstructionId id = 0;
      Outcome o;
      try {
        id = m.body.at("id").get<InstructionId>();
        o = m.body.at("outcome").get<Outcome>();
      } catch (const std::exception& e) {
        spdlog::warn("[{}] a completion from {} that does not read ({}); dropped",
                     device_name(), describe_host(spec), e.what());
        return;
      }
      on_executor([id, o = std::move(o)](Impl& self) mutable {
        auto node = self.pending.extract(id);
        if (!node.empty()) node.mapped().done(std::move(o));
      });
    } else if (m.kind == "event") {
      std::string name = m.body.value("name", "");
      Json data = m.body.value("data", Json::object());
      on_executor([name = std::move(name), data = std::move(data)](Impl& self) mutable {
        if (DeviceContext* c = self.ctx.load()) c->emit(name, std::move(data));
      });
    } else if (m.kind == "fault") {
      std::string code = m.body.value("code", "fault");
      std::string message = m.body.value("message", "");
      on_executor([code = std::move(code), message = std::move(message)](Impl& self) {
        if (DeviceContext* c = self.ctx.load())
          c->fault(code, message + " (" + describe_host(self.spec) + ")");
      });
    }
  }

  std::uint64_t current_instance() const {
    std::lock_guard lock(mutex);
    return host_instance;
  }

  void on_peer(bool alive) {
    if (!alive)
      mark_lost("no sign of life within its lease of " + seconds(spec.lease));
  }

  void mark_lost(const std::string& why) {
    std::map<std::uint64_t, std::function<void(Message)>> woken;
    {
      std::lock_guard lock(mutex);
      if (!attached || lost) return;
      lost = true;
      lost_why = why;
      woken = std::move(waiters);
      waiters.clear();
    }
    const std::string message = who() + " lost: " + why;
    spdlog::error("[{}] {}", device_name(), message);
    for (auto& [seq, w] : woken) w(Message{0, seq, kLost, {{"error", message}}});
    on_executor([message](Impl& self) {
      if (DeviceContext* c = self.ctx.load()) c->fault("host_lost", message);
      auto running = std::move(self.pending);
      self.pending.clear();
      for (auto& [id, p] : running) p.done(Outcome::failure("host_lost", message));
    });
  }

  // --- requests ------------------------------------------------------------------------------
  std::uint64_t register_waiter(std::function<void(Message)> w) {
    std::lock_guard lock(mutex);
    const std::uint64_t seq = next_seq++;
    waiters.emplace(seq, std::move(w));
    return seq;
  }
  void drop_waiter(std::uint64_t seq) {
    std::lock_guard lock(mutex);
    waiters.erase(seq);
  }
  void require_present() const {
    std::lock_guard lock(mutex);
    if (lost) throw std::runtime_error(who() + " is lost (" + lost_why + ")");
  }

  // Sends a request and waits for its reply; throws for no answer, a lost host and an error
  // the host reports (a ConfigError where it names a pointer).
  Message call(const std::string& kind, const Json& body, std::chrono::milliseconds timeout) {
    struct Wait {
      std::mutex m;
      std::condition_variable cv;
      std::optional<Message> reply;
    };
    auto w = std::make_shared<Wait>();
    const std::uint64_t seq = register_waiter([w](Message m) {
      std::lock_guard lock(w->m);
      w->reply = std::move(m);
      w->cv.notify_all();
    });
    if (!link->send(kind, seq, body)) {
      drop_waiter(seq);
      throw std::runtime_error(who() + ": the " + kind + " request could not be sent");
    }
    std::unique_lock lock(w->m);
    if (!w->cv.wait_for(lock, timeout, [&] { return w->reply.has_value(); })) {
      lock.unlock();
      drop_waiter(seq);
      throw std::runtime_error(who() + " did not answer " + kind + " within " + seconds(timeout));
    }
    Message m = std::move(*w->reply);
    if (m.body.contains("error")) {
      const std::string error = m.body["error"].is_string() ? m.body["error"].get<std::string>()
                                                             : m.body["error"].dump();
      if (m.body.contains("pointer") && m.body["pointer"].is_string())
        throw ConfigError(m.body["pointer"].get<std::string>(), error);
      throw std::runtime_error(m.kind == kLost ? error : describe_host(spec) + ": " + error);
    }
    return m;
  }

  void configure_host() {
    DeviceContext* c = ctx.load();
    Message r = call("configure",
                     {{"device", c->name()},
                      {"type", type},
                      {"config", config},
                      {"cell_dir", cell_dir.string()},
                      {"frames", frames}},
                     spec.reply_timeout);
    description = r.body.at("description").get<DeviceDescription>();
  }

  // --- the host's process --------------------------------------------------------------------
  void spawn_child() {
    std::vector<std::string> args = {spec.program.string(),
                                     "--name",
                                     spec.name,
                                     "--domain",
                                     std::to_string(spec.domain),
                                     "--plugin",
                                     spec.plugin.string(),
                                     "--lease",
                                     fmt::format("{}", spec.lease.count() / 1000.0),
                                     "--watchdog",
                                     fmt::format("{}", spec.watchdog.count() / 1000.0),
                                     "--exit-with-parent"};
    if (!spec.log.empty()) args.insert(args.end(), {"--log", spec.log.string()});
    if (!spec.partition.empty()) args.insert(args.end(), {"--partition", spec.partition});
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    pid_t pid = 0;
    // Only stdin, stdout and stderr go to the host: not cellvisord's sockets, journal or logs.
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addclosefrom_np(&fa, 3);
    const int rc = ::posix_spawn(&pid, argv[0], &fa, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&fa);
    if (rc != 0)
      throw std::runtime_error(who() + ": cannot start " + spec.program.string() + ": " +
                               std::strerror(rc));
    std::lock_guard lock(mutex);
    child = pid;
  }
  // Ends the host's process: politely at the end (it deactivates its device), at once before a
  // restart (it may be hung).
  void stop_child(bool politely) {
    pid_t pid;
    {
      std::lock_guard lock(mutex);
      pid = child;
      child = 0;
    }
    if (pid <= 0) return;
    int status = 0;
    if (::waitpid(pid, &status, WNOHANG) == pid) return;
    if (politely) {
      ::kill(pid, SIGTERM);
      const auto until = std::chrono::steady_clock::now() + spec.watchdog + std::chrono::seconds(1);
      while (std::chrono::steady_clock::now() < until) {
        if (::waitpid(pid, &status, WNOHANG) == pid) return;
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
      }
    }
    ::kill(pid, SIGKILL);
    ::waitpid(pid, &status, 0);
  }
  // How the host's process ended, if it did ("" while it runs).
  std::string child_exit() {
    pid_t pid;
    {
      std::lock_guard lock(mutex);
      pid = child;
    }
    if (pid <= 0) return {};
    int status = 0;
    if (::waitpid(pid, &status, WNOHANG) != pid) return {};
    {
      std::lock_guard lock(mutex);
      child = 0;
    }
    if (WIFEXITED(status)) return "it exited with " + std::to_string(WEXITSTATUS(status));
    return std::string("it was killed by signal ") + std::to_string(WTERMSIG(status));
  }
};

HostedDevice::HostedDevice(HostSpec spec, std::string type, Json frames,
                           std::filesystem::path cell_dir)
    : impl_(std::make_shared<Impl>()) {
  impl_->spec = std::move(spec);
  impl_->type = std::move(type);
  impl_->frames = std::move(frames);
  impl_->cell_dir = std::move(cell_dir);
  Impl* p = impl_.get();
  impl_->link = std::make_unique<Link>(
      End::proxy,
      LinkOptions{impl_->spec.domain, impl_->spec.name, impl_->spec.lease, impl_->spec.partition},
      [p](Message m) { p->on_message(std::move(m)); }, [p](bool alive) { p->on_peer(alive); });
}

HostedDevice::~HostedDevice() = default;

void HostedDevice::attach() {
  auto& im = *impl_;
  {
    std::lock_guard lock(im.mutex);
    im.attached = false;
  }
  if (im.spec.kind == HostSpec::Kind::process) {
    im.stop_child(false);
    im.spawn_child();
  }
  if (!im.link->wait_for_peer(im.spec.attach_timeout)) {
    std::string why = im.child_exit();
    throw std::runtime_error(im.who() + " did not appear on DDS domain " +
                             std::to_string(im.spec.domain) + " within " +
                             seconds(im.spec.attach_timeout) + (why.empty() ? "" : " (" + why + ")"));
  }
  // Asked again until it answers: right after a host appears, its reader may not be matched to
  // our writer yet, and a request sent before that never reaches it.
  const auto until = std::chrono::steady_clock::now() + im.spec.attach_timeout;
  Message r;
  for (;;) {
    try {
      r = im.call("attach", Json::object(), std::chrono::milliseconds(200));
      break;
    } catch (const ConfigError&) {
      throw;
    } catch (const std::exception& e) {
      if (std::chrono::steady_clock::now() >= until) {
        std::string why = im.child_exit();
        throw std::runtime_error(e.what() + (why.empty() ? std::string() : " (" + why + ")"));
      }
    }
  }
  {
    std::lock_guard lock(im.mutex);
    im.host_instance = r.sender;
    im.lost = false;
    im.lost_why.clear();
    im.attached = true;
  }
  const bool host_configured = r.body.value("configured", false);
  if (host_configured && r.body.value("type", "") != im.type)
    throw std::runtime_error(im.who() + " already serves a device of type " +
                             r.body.value("type", "") + ", not " + im.type);
  if (im.configured && !host_configured) {
    im.configure_host();
    spdlog::info("[{}] {} re-attached and configured again", im.device_name(),
                 describe_host(im.spec));
  } else if (im.configured) {
    spdlog::info("[{}] {} re-attached", im.device_name(), describe_host(im.spec));
  }
}

bool HostedDevice::lost() const {
  std::lock_guard lock(impl_->mutex);
  return impl_->lost;
}

const HostSpec& HostedDevice::host() const { return impl_->spec; }

pid_t HostedDevice::host_pid() const {
  std::lock_guard lock(impl_->mutex);
  return impl_->child;
}

void HostedDevice::configure(const Json& config, DeviceContext& ctx) {
  impl_->ctx = &ctx;
  impl_->config = config;
  impl_->require_present();
  impl_->configure_host();
  impl_->configured = true;
}

void HostedDevice::activate() {
  impl_->require_present();
  impl_->call("activate", Json::object(), impl_->spec.reply_timeout);
}

void HostedDevice::deactivate() {
  if (lost()) return;  // nothing to deactivate: the host stopped its device when it lost us
  impl_->call("deactivate", Json::object(), impl_->spec.reply_timeout);
}

DeviceDescription HostedDevice::describe() const { return impl_->description; }

void HostedDevice::execute(Instruction instruction, Completion done) {
  auto& im = *impl_;
  if (lost()) {
    std::string why;
    {
      std::lock_guard lock(im.mutex);
      why = im.lost_why;
    }
    done(Outcome::failure("host_lost", im.who() + " is lost (" + why + ")"));
    return;
  }
  const InstructionId id = instruction.id;
  const Json body = {{"instruction", instruction}};
  auto [it, fresh] = im.pending.try_emplace(id);
  if (!fresh) return;  // the same id twice: the host answers it once
  it->second.instruction = std::move(instruction);
  it->second.done = std::move(done);
  if (!im.link->send("execute", 0, body)) {
    auto node = im.pending.extract(id);
    node.mapped().done(
        Outcome::failure("host_lost", im.who() + ": the execute request could not be sent"));
  }
}

void HostedDevice::cancel(InstructionId id) {
  if (!lost()) impl_->link->send("cancel", 0, {{"id", id}});
}

void HostedDevice::emergency_stop() {
  // Sent whatever the proxy believes: the host may be back already.
  impl_->link->send("emergency_stop", 0, Json::object());
}

std::optional<std::string> HostedDevice::check(const Instruction& instruction) {
  impl_->require_present();
  Message r = impl_->call("check", {{"instruction", instruction}}, impl_->spec.reply_timeout);
  const Json& p = r.body["problem"];
  if (p.is_string()) return p.get<std::string>();
  return std::nullopt;
}

bool HostedDevice::reset_fault() {
  if (lost()) return false;  // attach() first
  Message r = impl_->call("reset_fault", Json::object(), impl_->spec.reply_timeout);
  return r.body.value("cleared", false);
}

Json HostedDevice::status() const {
  auto& im = *impl_;
  Json host = {{"name", im.spec.name},
               {"kind", im.spec.kind == HostSpec::Kind::process ? "process" : "dds"}};
  {
    std::lock_guard lock(im.mutex);
    if (im.child > 0) host["pid"] = im.child;
    if (im.lost) {
      host["state"] = "lost";
      host["why"] = im.lost_why;
      return {{"host", host}};
    }
  }
  host["state"] = "attached";
  try {
    Message r = im.call("status", Json::object(), im.spec.reply_timeout);
    Json s = r.body.value("status", Json::object());
    if (!s.is_object()) s = {{"status", s}};
    s["host"] = host;
    return s;
  } catch (const std::exception& e) {
    host["error"] = e.what();
    return {{"host", host}};
  }
}

void HostedDevice::query_outcome(const Instruction& instruction, OutcomeAnswer answer) {
  auto& im = *impl_;
  if (lost()) {
    answer({});
    return;
  }
  auto shared_answer = std::make_shared<OutcomeAnswer>(std::move(answer));
  const std::uint64_t seq = im.register_waiter([weak = impl_->weak_from_this(), shared_answer](Message m) {
    auto self = weak.lock();
    if (!self) return;
    QueriedOutcome q;
    if (m.kind != kLost) {
      try {
        q = m.body.at("outcome").get<QueriedOutcome>();
      } catch (const std::exception&) {
        q = {};
      }
    }
    self->on_executor([shared_answer, q = std::move(q)](Impl&) { (*shared_answer)(q); });
  });
  if (!im.link->send("query_outcome", seq, {{"instruction", instruction}})) {
    im.drop_waiter(seq);
    (*shared_answer)({});
  }
}

}  // namespace cellvisor::server::devhost
