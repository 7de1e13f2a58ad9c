#include <cellvisor/canopen/master.hpp>

#include "sequence.hpp"

#include <boost/asio/post.hpp>
#include <array>
#include <cstdio>
#include <deque>
#include <map>

namespace cellvisor::canopen {

std::string object_name(std::uint16_t index, std::uint8_t sub) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "0x%04X:%02X", index, sub);
  return buf;
}

const char* to_string(NodeEvent::Kind k) {
  switch (k) {
    case NodeEvent::Kind::boot_up: return "boot-up";
    case NodeEvent::Kind::heartbeat_lost: return "heartbeat lost";
    case NodeEvent::Kind::heartbeat_resumed: return "heartbeat resumed";
    case NodeEvent::Kind::state_changed: return "state changed";
    case NodeEvent::Kind::emergency: return "emergency";
  }
  return "event";
}

namespace {
std::string ms_text(Duration d) {
  return std::to_string(std::chrono::duration_cast<std::chrono::milliseconds>(d).count()) + " ms";
}
std::string node_text(NodeId n) { return "node " + std::to_string(n); }
// Error-warning and error-passive controllers still send and receive.
bool carries_frames(can::BusState s) {
  return s == can::BusState::active || s == can::BusState::error_warning || s == can::BusState::error_passive;
}
}  // namespace

struct Master::Impl : std::enable_shared_from_this<Master::Impl> {
  struct SdoRequest {
    SdoClientTransfer transfer;
    ReadHandler done;
    unsigned attempt = 1;
  };
  struct SdoChannel {
    explicit SdoChannel(Clock& c, boost::asio::any_io_executor e) : timer(c, e) {}
    std::deque<SdoRequest> queue;  // front is under way when active
    bool active = false;
    Timer timer;
    std::optional<Duration> timeout;
    // An upload sent again after a timeout: the first answer may only have been late, and then
    // its twin arrives after the transfer ended. Answers of that object's upload are dropped
    // while `stale` says some may still come, unless the transfer under way takes them.
    std::optional<std::pair<std::uint16_t, std::uint8_t>> stale_object;
    unsigned stale = 0;
  };
  struct Heartbeat {
    explicit Heartbeat(Clock& c, boost::asio::any_io_executor e) : timer(c, e) {}
    Timer timer;
    Duration timeout{};
    bool monitoring = false;
    bool lost = false;
  };
  struct BootWaiter {
    NodeId node;
    std::unique_ptr<Timer> timer;
    DoneHandler done;
  };

  Impl(can::Bus& b, Clock& c, boost::asio::any_io_executor e, MasterOptions o)
      : bus(b), clock(c), ex(e), opt(o), heartbeat_timer(c, e), sync_timer(c, e) {}

  can::Bus& bus;
  Clock& clock;
  boost::asio::any_io_executor ex;
  MasterOptions opt;

  std::array<std::unique_ptr<SdoChannel>, 128> sdo{};
  std::array<std::unique_ptr<Heartbeat>, 128> hb{};
  std::array<std::optional<NmtState>, 128> states{};
  std::map<std::uint64_t, BootWaiter> boot_waiters;
  struct BusWaiter {
    std::unique_ptr<Timer> timer;
    DoneHandler done;
  };
  std::map<std::uint64_t, BusWaiter> bus_waiters;

  Timer heartbeat_timer;
  Duration heartbeat_period{};

  Timer sync_timer;
  Duration sync_period{};
  TimePoint next_sync{};
  std::uint64_t syncs = 0;
  std::uint64_t sync_overruns = 0;

  SubscriptionId next_id = 0;
  std::map<SubscriptionId, std::function<void(const NodeEvent&)>> event_handlers;
  std::map<SubscriptionId, std::pair<std::uint32_t, std::function<void(const can::Frame&)>>> pdo_handlers;
  std::map<SubscriptionId, std::function<void(std::uint64_t)>> sync_handlers;
  std::map<SubscriptionId, std::function<void(const can::Frame&)>> frame_handlers;

  SdoChannel& channel(NodeId n) {
    auto& c = sdo[n];
    if (!c) c = std::make_unique<SdoChannel>(clock, ex);
    return *c;
  }
  Heartbeat& heartbeat(NodeId n) {
    auto& h = hb[n];
    if (!h) h = std::make_unique<Heartbeat>(clock, ex);
    return *h;
  }

  void emit(const NodeEvent& e) {
    auto handlers = event_handlers;  // a handler may add or remove handlers
    for (auto& [id, h] : handlers)
      if (event_handlers.contains(id)) h(e);
  }

  void post_failure(DoneHandler done, Status s) {
    boost::asio::post(ex, [done = std::move(done), s = std::move(s)] { done(s); });
  }

  void on_bus_state(can::BusState s) {
    if (!carries_frames(s)) return;
    auto waiters = std::move(bus_waiters);
    bus_waiters.clear();
    for (auto& [id, w] : waiters) {
      w.timer->cancel();
      w.done(Status::success());
    }
  }

  // ---- receive ----
  void receive(const can::Frame& f) {
    const auto c = classify(f);
    switch (c.kind) {
      case FrameKind::sdo_response: on_sdo_response(c.node, f); break;
      case FrameKind::heartbeat: on_heartbeat(c.node, f); break;
      case FrameKind::emcy: on_emcy(c.node, f); break;
      default: break;
    }
    if (!f.extended && !f.error) {
      auto handlers = pdo_handlers;
      for (auto& [id, h] : handlers)
        if (h.first == f.id && pdo_handlers.contains(id)) h.second(f);
    }
    if (!frame_handlers.empty()) {
      auto handlers = frame_handlers;
      for (auto& [id, h] : handlers)
        if (frame_handlers.contains(id)) h(f);
    }
  }

  void on_heartbeat(NodeId node, const can::Frame& f) {
    const auto s = decode_heartbeat(f);
    if (!s) return;
    const auto previous = states[node];
    states[node] = *s;
    auto& h = heartbeat(node);
    if (*s == NmtState::boot_up) {
      emit({NodeEvent::Kind::boot_up, node, *s, {}, node_text(node) + ": boot-up"});
      std::vector<DoneHandler> done;
      for (auto it = boot_waiters.begin(); it != boot_waiters.end();) {
        if (it->second.node == node) {
          done.push_back(std::move(it->second.done));
          it = boot_waiters.erase(it);
        } else {
          ++it;
        }
      }
      for (auto& d : done) d(Status::success());
    } else if (previous && *previous != *s) {
      emit({NodeEvent::Kind::state_changed, node, *s, {},
            node_text(node) + ": NMT state " + to_string(*previous) + " -> " + to_string(*s)});
    }
    if (h.monitoring) {
      if (h.lost) {
        h.lost = false;
        emit({NodeEvent::Kind::heartbeat_resumed, node, *s, {}, node_text(node) + ": heartbeat resumed"});
      }
      arm_heartbeat(node);
    }
  }

  void arm_heartbeat(NodeId node) {
    auto& h = heartbeat(node);
    h.timer.start_after(h.timeout, [this, node] {
      auto& hh = heartbeat(node);
      if (!hh.monitoring || hh.lost) return;
      hh.lost = true;
      emit({NodeEvent::Kind::heartbeat_lost, node, states[node].value_or(NmtState::boot_up), {},
            node_text(node) + ": heartbeat lost (none within " + ms_text(hh.timeout) + ")"});
    });
  }

  void on_emcy(NodeId node, const can::Frame& f) {
    const auto e = decode_emcy(f);
    if (!e) return;
    char reg[8];
    std::snprintf(reg, sizeof reg, "0x%02X", e->error_register);
    char code[8];
    std::snprintf(code, sizeof code, "0x%04X", e->code);
    emit({NodeEvent::Kind::emergency, node, states[node].value_or(NmtState::boot_up), *e,
          node_text(node) + ": EMCY " + code + " " + emcy_text(e->code) + " (error register " + reg + ")"});
  }

  // ---- SDO ----
  std::string describe(NodeId node, const SdoClientTransfer& t) const {
    return node_text(node) + ": SDO " + (t.kind() == SdoClientTransfer::Kind::upload ? "upload " : "download ") +
           object_name(t.index(), t.sub());
  }

  void enqueue(NodeId node, SdoClientTransfer t, ReadHandler done) {
    auto& ch = channel(node);
    ch.queue.push_back(SdoRequest{std::move(t), std::move(done)});
    if (!ch.active) pump(node);
  }

  void pump(NodeId node) {
    auto& ch = channel(node);
    if (ch.active || ch.queue.empty()) return;
    ch.active = true;
    auto& req = ch.queue.front();
    bus.send(sdo_frame(cob::sdo_rx(node), req.transfer.start()));
    arm_sdo(node);
  }

  void arm_sdo(NodeId node) {
    auto& ch = channel(node);
    const Duration timeout = ch.timeout.value_or(opt.sdo_timeout);
    ch.timer.start_after(timeout, [this, node, timeout] {
      auto& c = channel(node);
      if (!c.active) return;
      auto& req = c.queue.front();
      bus.send(sdo_frame(cob::sdo_rx(node), req.transfer.timeout_abort()));
      // An upload only reads, so it is asked again: a lost answer (a frame dropped by a busy
      // socket or gateway) costs one timeout instead of failing the caller. A download is never
      // repeated: its answer may be what was lost, after the drive acted on it.
      if (req.transfer.kind() == SdoClientTransfer::Kind::upload &&
          req.attempt <= opt.sdo_upload_retries) {
        ++req.attempt;
        c.stale_object.emplace(req.transfer.index(), req.transfer.sub());
        ++c.stale;
        req.transfer = SdoClientTransfer::upload(req.transfer.index(), req.transfer.sub());
        bus.send(sdo_frame(cob::sdo_rx(node), req.transfer.start()));
        arm_sdo(node);
        return;
      }
      const std::string tries =
          req.attempt > 1 ? ", " + std::to_string(req.attempt) + " attempts" : "";
      finish(node, Status::failure("timeout",
                                   describe(node, req.transfer) + " timed out after " +
                                       ms_text(timeout) + " (no response" + tries + ")",
                                   abort_code::timeout));
    });
  }

  void finish(NodeId node, Status s) {
    auto& ch = channel(node);
    ch.timer.cancel();
    auto req = std::move(ch.queue.front());
    ch.queue.pop_front();
    ch.active = false;
    auto data = s ? req.transfer.data() : std::vector<std::uint8_t>{};
    req.done(s, std::move(data));
    pump(node);
  }

  void on_sdo_response(NodeId node, const can::Frame& f) {
    auto* chp = sdo[node].get();
    if (!chp || !chp->active) return;  // a late answer to a transfer that already timed out
    auto& req = chp->queue.front();
    if (chp->stale && f.len >= 4 && (f.data[0] >> 5) == 2) {
      const std::pair<std::uint16_t, std::uint8_t> named{std::uint16_t(f.data[1] | f.data[2] << 8),
                                                         f.data[3]};
      const bool wanted = req.transfer.kind() == SdoClientTransfer::Kind::upload &&
                          std::pair{req.transfer.index(), req.transfer.sub()} == named;
      if (named == chp->stale_object && !wanted) {
        --chp->stale;  // the twin of an upload answered already
        return;
      }
    }
    auto a = req.transfer.on_response(std::span<const std::uint8_t>(f.data.data(), f.len));
    switch (a.step) {
      case SdoClientTransfer::Step::send:
        bus.send(sdo_frame(cob::sdo_rx(node), a.frame));
        arm_sdo(node);
        break;
      case SdoClientTransfer::Step::done: finish(node, Status::success()); break;
      case SdoClientTransfer::Step::failed:
        if (a.send_abort) {
          bus.send(sdo_frame(cob::sdo_rx(node), a.frame));
          finish(node, Status::failure("sdo_protocol", describe(node, req.transfer) + " failed: " + a.reason +
                                                           " (" + abort_text(a.abort) + ")",
                                       a.abort));
        } else {
          finish(node, Status::failure("sdo_abort", describe(node, req.transfer) + " aborted by the node: " +
                                                        a.reason,
                                       a.abort));
        }
        break;
    }
  }

  // ---- periodic ----
  void send_heartbeat() {
    bus.send(heartbeat_frame(opt.node_id, NmtState::operational));
    heartbeat_timer.start_after(heartbeat_period, [this] { send_heartbeat(); });
  }

  void send_sync() {
    ++syncs;
    // SYNC first: it wins arbitration over PDOs anyway, and set-points sent after it are
    // latched at the next SYNC, one cycle later whatever the bus load does to their timing.
    bus.send(sync_frame());
    auto handlers = sync_handlers;
    for (auto& [id, h] : handlers)
      if (sync_handlers.contains(id)) h(syncs);
    // Deadlines on a fixed grid, so handler time does not accumulate into drift. A loop that
    // fell a whole period behind skips the slots it missed rather than sending a burst of
    // SYNCs, which a drive in CSP would see as periods of almost nothing.
    next_sync += sync_period;
    const TimePoint now = clock.now();
    if (now >= next_sync) {
      const auto behind = (now - next_sync) / sync_period + 1;
      next_sync += behind * sync_period;
      sync_overruns += std::uint64_t(behind);
    }
    sync_timer.start_at(next_sync, [this] { send_sync(); });
  }
};

Master::Master(can::Bus& bus, Clock& clock, boost::asio::any_io_executor ex, MasterOptions options) {
  check_node(options.node_id, "master node id");
  impl_ = std::make_shared<Impl>(bus, clock, std::move(ex), options);
  std::weak_ptr<Impl> weak = impl_;
  bus.on_receive([weak](const can::Frame& f) {
    if (auto self = weak.lock()) self->receive(f);
  });
  bus.on_state([weak](can::BusState s, const std::string&) {
    if (auto self = weak.lock()) self->on_bus_state(s);
  });
}

Master::~Master() = default;

can::Bus& Master::bus() { return impl_->bus; }
Clock& Master::clock() { return impl_->clock; }
boost::asio::any_io_executor Master::executor() { return impl_->ex; }
const MasterOptions& Master::options() const { return impl_->opt; }

void Master::when_bus_open(DoneHandler done, Duration timeout) {
  if (carries_frames(impl_->bus.state())) return done(Status::success());
  const auto id = ++impl_->next_id;
  auto timer = std::make_unique<Timer>(impl_->clock, impl_->ex);
  timer->start_after(timeout, [impl = impl_.get(), id, timeout] {
    auto it = impl->bus_waiters.find(id);
    if (it == impl->bus_waiters.end()) return;
    auto d = std::move(it->second.done);
    impl->bus_waiters.erase(it);
    std::string why = impl->bus.state_detail();
    if (why.empty()) why = can::to_string(impl->bus.state());
    d(Status::failure("bus", "bus " + impl->bus.uri() + " not open within " + ms_text(timeout) + " (" + why + ")"));
  });
  impl_->bus_waiters.emplace(id, Impl::BusWaiter{std::move(timer), std::move(done)});
}

void Master::nmt(NmtCommand command, NodeId node) {
  if (node != 0) check_node(node);
  impl_->bus.send(nmt_frame(command, node));
}

void Master::wait_boot(NodeId node, DoneHandler done, Duration timeout) {
  check_node(node);
  if (timeout == Duration::zero()) timeout = impl_->opt.boot_timeout;
  const auto id = ++impl_->next_id;
  auto timer = std::make_unique<Timer>(impl_->clock, impl_->ex);
  timer->start_after(timeout, [impl = impl_.get(), id, node, timeout] {
    auto it = impl->boot_waiters.find(id);
    if (it == impl->boot_waiters.end()) return;
    auto d = std::move(it->second.done);
    impl->boot_waiters.erase(it);
    d(Status::failure("boot_timeout", node_text(node) + ": no boot-up within " + ms_text(timeout)));
  });
  impl_->boot_waiters.emplace(id, Impl::BootWaiter{node, std::move(timer), std::move(done)});
}

void Master::reset_node(NodeId node, DoneHandler done, Duration timeout) {
  wait_boot(node, std::move(done), timeout);
  nmt(NmtCommand::reset_node, node);
}

std::optional<NmtState> Master::node_state(NodeId node) const {
  if (node > 127) return std::nullopt;
  return impl_->states[node];
}

void Master::produce_heartbeat(Duration period) {
  impl_->heartbeat_timer.cancel();
  impl_->heartbeat_period = period;
  if (period > Duration::zero()) impl_->send_heartbeat();
}

void Master::monitor_heartbeat(NodeId node, Duration timeout) {
  check_node(node);
  auto& h = impl_->heartbeat(node);
  h.timeout = timeout;
  h.monitoring = true;
  h.lost = false;
  impl_->arm_heartbeat(node);
}

void Master::stop_monitoring(NodeId node) {
  check_node(node);
  auto& h = impl_->heartbeat(node);
  h.monitoring = false;
  h.lost = false;
  h.timer.cancel();
}

bool Master::heartbeat_lost(NodeId node) const {
  return node <= 127 && impl_->hb[node] && impl_->hb[node]->lost;
}

SubscriptionId Master::on_event(std::function<void(const NodeEvent&)> handler) {
  const auto id = ++impl_->next_id;
  impl_->event_handlers.emplace(id, std::move(handler));
  return id;
}
void Master::remove_event_handler(SubscriptionId id) { impl_->event_handlers.erase(id); }

void Master::set_sdo_timeout(NodeId node, Duration timeout) {
  check_node(node);
  impl_->channel(node).timeout = timeout;
}

Duration Master::sdo_timeout(NodeId node) const {
  if (node <= 127 && impl_->sdo[node] && impl_->sdo[node]->timeout) return *impl_->sdo[node]->timeout;
  return impl_->opt.sdo_timeout;
}

void Master::sdo_upload(NodeId node, std::uint16_t index, std::uint8_t sub, ReadHandler done) {
  check_node(node);
  impl_->enqueue(node, SdoClientTransfer::upload(index, sub), std::move(done));
}

void Master::sdo_download(NodeId node, std::uint16_t index, std::uint8_t sub, std::vector<std::uint8_t> data,
                          DoneHandler done) {
  check_node(node);
  impl_->enqueue(node, SdoClientTransfer::download(index, sub, std::move(data)),
                 [done = std::move(done)](const Status& s, std::vector<std::uint8_t>) { done(s); });
}

void Master::sdo_write(NodeId node, std::uint16_t index, std::uint8_t sub, std::uint64_t value, std::size_t size,
                       DoneHandler done) {
  sdo_download(node, index, sub, le_bytes(value, size), std::move(done));
}

void Master::sdo_read(NodeId node, std::uint16_t index, std::uint8_t sub,
                      std::function<void(const Status&, std::uint64_t)> done) {
  sdo_upload(node, index, sub, [node, index, sub, done = std::move(done)](const Status& s, std::vector<std::uint8_t> d) {
    if (!s) return done(s, 0);
    if (d.empty() || d.size() > 8)
      return done(Status::failure("sdo_protocol", node_text(node) + ": SDO upload " + object_name(index, sub) +
                                                      " returned " + std::to_string(d.size()) +
                                                      " bytes, not an integer"),
                  0);
    done(s, from_le(d));
  });
}

std::size_t Master::sdo_queue_length(NodeId node) const {
  return node <= 127 && impl_->sdo[node] ? impl_->sdo[node]->queue.size() : 0;
}

void Master::configure_pdo(NodeId node, const PdoConfig& config, DoneHandler done) {
  check_node(node);
  const std::string what = node_text(node) + ": configuring " + (config.transmit ? "TPDO" : "RPDO") +
                           std::to_string(config.number);
  if (config.number < 1 || config.number > 4)
    return impl_->post_failure(std::move(done), Status::failure("invalid", what + ": PDO number must be 1..4"));
  try {
    config.mapping.check();
  } catch (const std::exception& e) {
    return impl_->post_failure(std::move(done), Status::failure("invalid", what + ": " + e.what()));
  }
  const std::uint32_t cob = config.cob_id ? config.cob_id
                                          : (config.transmit ? cob::tpdo(config.number, node)
                                                             : cob::rpdo(config.number, node));
  const auto comm = config.communication_index();
  const auto map = config.mapping_index();
  std::vector<detail::Step> steps;
  auto write = [this, node](std::uint16_t i, std::uint8_t s, std::uint64_t v, std::size_t n) {
    return [this, node, i, s, v, n](DoneHandler d) { sdo_write(node, i, s, v, n, std::move(d)); };
  };
  steps.push_back(write(comm, 1, cob | pdo_disabled, 4));
  steps.push_back(write(map, 0, 0, 1));
  for (std::size_t i = 0; i < config.mapping.entries.size(); ++i)
    steps.push_back(write(map, std::uint8_t(i + 1), config.mapping.entries[i].encode(), 4));
  steps.push_back(write(map, 0, config.mapping.entries.size(), 1));
  steps.push_back(write(comm, 2, config.transmission_type, 1));
  if (config.transmit) {
    steps.push_back(write(comm, 3, config.inhibit_100us, 2));
    steps.push_back(write(comm, 5, config.event_timer_ms, 2));
  }
  if (config.enabled) steps.push_back(write(comm, 1, cob, 4));
  detail::run_steps(std::move(steps), [what, done = std::move(done)](const Status& s) {
    if (s) return done(s);
    done(Status::failure(s.code, what + ": " + s.message, s.abort_code));
  });
}

void Master::read_pdo(NodeId node, bool transmit, int number, std::function<void(const Status&, PdoConfig)> done) {
  check_node(node);
  auto cfg = std::make_shared<PdoConfig>();
  cfg->transmit = transmit;
  cfg->number = number;
  const auto comm = cfg->communication_index();
  const auto map = cfg->mapping_index();
  std::vector<detail::Step> steps;
  steps.push_back([this, node, comm, cfg](DoneHandler d) {
    sdo_read(node, comm, 1, [cfg, d](const Status& s, std::uint64_t v) {
      cfg->cob_id = std::uint32_t(v) & 0x1FFFFFFF;
      cfg->enabled = !(v & pdo_disabled);
      d(s);
    });
  });
  steps.push_back([this, node, comm, cfg](DoneHandler d) {
    sdo_read(node, comm, 2, [cfg, d](const Status& s, std::uint64_t v) {
      cfg->transmission_type = std::uint8_t(v);
      d(s);
    });
  });
  if (transmit) {
    steps.push_back([this, node, comm, cfg](DoneHandler d) {
      sdo_read(node, comm, 3, [cfg, d](const Status& s, std::uint64_t v) {
        cfg->inhibit_100us = std::uint16_t(v);
        d(s);
      });
    });
    steps.push_back([this, node, comm, cfg](DoneHandler d) {
      sdo_read(node, comm, 5, [cfg, d](const Status& s, std::uint64_t v) {
        cfg->event_timer_ms = std::uint16_t(v);
        d(s);
      });
    });
  }
  steps.push_back([this, node, map, cfg](DoneHandler d) {
    sdo_read(node, map, 0, [this, node, map, cfg, d](const Status& s, std::uint64_t count) {
      if (!s) return d(s);
      std::vector<detail::Step> entries;
      for (std::uint8_t i = 1; i <= std::min<std::uint64_t>(count, 8); ++i)
        entries.push_back([this, node, map, cfg, i](DoneHandler dd) {
          sdo_read(node, map, i, [cfg, dd](const Status& st, std::uint64_t v) {
            if (st) cfg->mapping.entries.push_back(PdoEntry::decode(std::uint32_t(v)));
            dd(st);
          });
        });
      detail::run_steps(std::move(entries), d);
    });
  });
  detail::run_steps(std::move(steps), [cfg, done = std::move(done)](const Status& s) { done(s, *cfg); });
}

SubscriptionId Master::on_pdo(std::uint32_t cob_id, std::function<void(const can::Frame&)> handler) {
  const auto id = ++impl_->next_id;
  impl_->pdo_handlers.emplace(id, std::make_pair(cob_id, std::move(handler)));
  return id;
}
void Master::remove_pdo_handler(SubscriptionId id) { impl_->pdo_handlers.erase(id); }

void Master::send_pdo(std::uint32_t cob_id, std::span<const std::uint8_t> data) {
  can::Frame f;
  f.id = cob_id;
  f.len = std::uint8_t(std::min<std::size_t>(data.size(), 8));
  std::copy(data.begin(), data.begin() + f.len, f.data.begin());
  impl_->bus.send(f);
}

void Master::start_sync(Duration period) {
  impl_->sync_timer.cancel();
  impl_->sync_period = period;
  if (period <= Duration::zero()) return;
  impl_->next_sync = impl_->clock.now() + period;
  impl_->sync_timer.start_at(impl_->next_sync, [impl = impl_.get()] { impl->send_sync(); });
}
void Master::stop_sync() { start_sync(Duration::zero()); }
Duration Master::sync_period() const { return impl_->sync_period; }
std::uint64_t Master::sync_count() const { return impl_->syncs; }
std::uint64_t Master::sync_overruns() const { return impl_->sync_overruns; }

SubscriptionId Master::on_sync(std::function<void(std::uint64_t)> after_sync) {
  const auto id = ++impl_->next_id;
  impl_->sync_handlers.emplace(id, std::move(after_sync));
  return id;
}
void Master::remove_sync_handler(SubscriptionId id) { impl_->sync_handlers.erase(id); }

SubscriptionId Master::on_frame(std::function<void(const can::Frame&)> handler) {
  const auto id = ++impl_->next_id;
  impl_->frame_handlers.emplace(id, std::move(handler));
  return id;
}
void Master::remove_frame_handler(SubscriptionId id) { impl_->frame_handlers.erase(id); }

}  // namespace cellvisor::canopen
