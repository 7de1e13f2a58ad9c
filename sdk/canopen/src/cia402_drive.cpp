#include <cellvisor/canopen/cia402_drive.hpp>

#include "sequence.hpp"

#include <algorithm>
#include <cstdio>
#include <map>

namespace cellvisor::canopen {

using cia402::Mode;
using cia402::State;
namespace obj = cia402::obj;
namespace cw = cia402::cw;
namespace swb = cia402::sw;

namespace {
std::string hex4(std::uint32_t v) {
  char buf[12];
  std::snprintf(buf, sizeof buf, "0x%04X", v);
  return buf;
}
std::string ms_text(Duration d) {
  return std::to_string(std::chrono::duration_cast<std::chrono::milliseconds>(d).count()) + " ms";
}
const char* command_name(std::uint16_t c) {
  switch (c) {
    case cw::shutdown: return "shutdown";
    case cw::switch_on: return "switch on";
    case cw::enable_operation: return "enable operation";
    case cw::disable_voltage: return "disable voltage";
    case cw::quick_stop: return "quick stop";
    case cw::fault_reset: return "fault reset";
    case cw::enable_operation | cw::new_setpoint: return "new set-point";
    default: return "controlword";
  }
}
}  // namespace

namespace {

struct Signal {
  PdoEntry entry;
  const char* name;
};
const Signal kStatusword{{obj::statusword, 0, 16}, "statusword"};
const Signal kPosition{{obj::position_actual, 0, 32}, "position actual"};
const Signal kVelocity{{obj::velocity_actual, 0, 32}, "velocity actual"};
const Signal kFollowingError{{obj::following_error_actual, 0, 32}, "following error actual"};
const Signal kModeDisplay{{obj::modes_display, 0, 8}, "mode display"};

std::string signal_text(const Signal& s) { return std::string(s.name) + " " + hex4(s.entry.index); }

std::string signals_text(const std::vector<Signal>& v) {
  std::string out;
  for (const auto& s : v) out += (out.empty() ? "" : ", ") + signal_text(s);
  return out;
}

// What the drive offers, found out before its PDOs are written.
struct Offer {
  std::vector<int> tpdos, rpdos;  // numbers 1..4 the drive has, less those it refused to map
  std::size_t refused_tpdos = 0;
  std::vector<std::string> refusals;  // "TPDO1 (SDO download 0x1A00:00 aborted ... (0x06010002))"
  const Eds* eds = nullptr;
  bool present(std::uint16_t index) const { return !eds || eds->find(index, 0); }
  bool mappable(std::uint16_t index) const {
    if (!eds) return true;
    const auto* e = eds->find(index, 0);
    return e && e->pdo_mapping;
  }
};

}  // namespace

struct Cia402Drive::Impl : std::enable_shared_from_this<Cia402Drive::Impl> {
  using Check = std::function<std::optional<Status>()>;
  struct Waiter {
    Check check;
    std::unique_ptr<Timer> timer;
    DoneHandler done;
  };

  Impl(Master& m, NodeId n, Cia402Options o)
      : master(m), node(n), opt(std::move(o)), poll_timer(m.clock(), m.executor()) {
    label = opt.name.empty() ? "drive " + std::to_string(node) : "drive " + opt.name;
    label += " (node " + std::to_string(node) + ")";
    display_name = opt.name.empty() ? "drive " + std::to_string(node) : opt.name;
  }

  Master& master;
  NodeId node;
  Cia402Options opt;
  std::string label;
  std::string display_name;

  std::optional<std::uint16_t> sw;
  std::int32_t position = 0, velocity = 0, following_error = 0;
  Mode mode_display = Mode::none;
  std::optional<Emergency> emcy;
  bool hb_lost = false;
  bool status_seen = false;  // a statusword arrived (PDO or poll) since the last NMT start

  // The feedback plan of the last configure().
  struct Tpdo {
    std::uint32_t cob;
    PdoMapping mapping;
  };
  std::vector<Tpdo> tpdos;
  std::vector<PdoEntry> polled;
  std::optional<int> rpdo;      // the RPDO carrying the CSP set-point
  std::string csp_refusal;      // why CSP cannot run, when there is no such RPDO
  std::string plan_text;
  std::string fallback;  // what the drive refused to map, in words; empty when nothing
  std::vector<PdoConfig> pdo_configs;
  bool has_mode_display = true;
  Timer poll_timer;
  unsigned poll_round = 0;
  bool csp = false;
  std::int32_t csp_target = 0;

  std::vector<SubscriptionId> pdo_subs;
  SubscriptionId event_sub = 0, sync_sub = 0;
  std::vector<std::function<void(const Status&)>> fault_handlers;
  std::vector<std::function<void()>> update_handlers;
  std::map<std::uint64_t, Waiter> waiters;
  std::uint64_t next_waiter = 0;

  State state() const { return sw ? cia402::decode_statusword(*sw) : State::not_ready_to_switch_on; }

  std::string where() const {
    std::string s = "state " + std::string(cia402::to_string(state()));
    if (sw) s += ", statusword " + hex4(*sw);
    return s;
  }

  std::string fault_detail() const {
    std::string s;
    if (emcy && emcy->code) s = "last EMCY " + hex4(emcy->code) + " " + emcy_text(emcy->code);
    if (emcy && !emcy->code) s = "the drive reported its errors reset";
    if (hb_lost) s += std::string(s.empty() ? "" : ", ") + "heartbeat lost";
    return s.empty() ? "no EMCY received" : s;
  }

  Status fail(std::string code, const std::string& what, const std::string& object) const {
    return Status::failure(std::move(code), label + ": " + what + " (" + where() + "; object " + object + ")");
  }

  void attach(const std::shared_ptr<Impl>& self) {
    std::weak_ptr<Impl> weak = self;
    event_sub = master.on_event([weak](const NodeEvent& e) {
      if (auto s = weak.lock()) s->on_event(e);
    });
    sync_sub = master.on_sync([weak](std::uint64_t) {
      if (auto s = weak.lock(); s && s->csp && s->rpdo) {
        const auto bytes = le_bytes(std::uint32_t(s->csp_target), 4);
        s->master.send_pdo(cob::rpdo(*s->rpdo, s->node), bytes);
      }
    });
  }

  // Subscribes to the TPDOs the plan configured, dropping those of an earlier configure().
  void subscribe_tpdos() {
    for (auto id : pdo_subs) master.remove_pdo_handler(id);
    pdo_subs.clear();
    std::weak_ptr<Impl> weak = shared_from_this();
    for (const auto& t : tpdos)
      pdo_subs.push_back(master.on_pdo(t.cob, [weak, mapping = t.mapping](const can::Frame& f) {
        if (auto s = weak.lock()) s->on_tpdo(mapping, std::span<const std::uint8_t>(f.data.data(), f.len));
      }));
  }

  // Stores one value of the feedback; true for the statusword (which on_statusword handles).
  void store(std::uint16_t index, std::uint64_t raw) {
    switch (index) {
      case obj::position_actual: position = std::int32_t(std::uint32_t(raw)); break;
      case obj::velocity_actual: velocity = std::int32_t(std::uint32_t(raw)); break;
      case obj::following_error_actual: following_error = std::int32_t(std::uint32_t(raw)); break;
      case obj::modes_display: mode_display = Mode(std::int8_t(std::uint8_t(raw))); break;
      default: break;
    }
  }

  void on_tpdo(const PdoMapping& mapping, std::span<const std::uint8_t> data) {
    if (data.size() < mapping.bytes()) return;
    const auto values = mapping.unpack(data);
    std::optional<std::uint16_t> status;
    for (std::size_t i = 0; i < values.size(); ++i) {
      if (mapping.entries[i].index == obj::statusword) status = std::uint16_t(values[i]);
      else store(mapping.entries[i].index, values[i]);
    }
    // The other values of the frame first, so a waiter woken by the statusword sees them.
    if (status) on_statusword(*status);
    else updated();
  }

  // One round of reading what no PDO carries, then the next after poll_ms.
  void poll(unsigned round) {
    if (round != poll_round || polled.empty()) return;
    std::vector<detail::Step> reads;
    std::weak_ptr<Impl> weak = shared_from_this();
    for (const auto& e : polled)
      reads.push_back([weak, e](DoneHandler d) {
        auto self = weak.lock();
        if (!self) return;
        self->master.sdo_read(self->node, e.index, e.sub, [weak, e, d](const Status& st, std::uint64_t v) {
          auto me = weak.lock();
          if (!me) return;
          // A failed read is not a fault of its own: a drive that is gone shows as a lost heartbeat.
          if (st) {
            if (e.index == obj::statusword) me->on_statusword(std::uint16_t(v));
            else {
              me->store(e.index, v);
              me->updated();
            }
          }
          d(Status::success());
        });
      });
    detail::run_steps(std::move(reads), [weak, round](const Status&) {
      auto self = weak.lock();
      if (!self || round != self->poll_round) return;
      self->poll_timer.start_after(std::chrono::milliseconds(std::max<std::uint16_t>(self->opt.poll_ms, 1)),
                                   [weak, round] {
                                     if (auto me = weak.lock()) me->poll(round);
                                   });
    });
  }

  // Lays the feedback out over the PDOs the drive has (see the header), and says so in words.
  void plan(const Offer& offer) {
    enum class Kind { on_change, cyclic, timed };
    struct Group {
      Kind kind;
      std::vector<Signal> signals;
    };
    std::vector<Group> groups;
    std::vector<Signal> to_poll;
    const std::size_t k = std::min<std::size_t>(offer.tpdos.size(), 3);
    if (k >= 3) {
      groups = {{Kind::on_change, {kStatusword}}, {Kind::cyclic, {kPosition, kVelocity}},
                {Kind::timed, {kFollowingError, kModeDisplay}}};
    } else if (k == 2) {
      groups = {{Kind::on_change, {kStatusword, kModeDisplay}}, {Kind::cyclic, {kPosition, kVelocity}}};
      to_poll = {kFollowingError};
    } else if (k == 1) {
      groups = {{Kind::cyclic, {kStatusword, kPosition, kModeDisplay}}};
      to_poll = {kVelocity, kFollowingError};
    } else {
      to_poll = {kStatusword, kPosition, kVelocity, kFollowingError, kModeDisplay};
    }
    std::vector<Signal> missing, unmappable;
    auto keep = [&](const Signal& sig, bool for_pdo) {
      if (!offer.present(sig.entry.index)) {
        missing.push_back(sig);
        return false;
      }
      if (for_pdo && !offer.mappable(sig.entry.index)) {
        unmappable.push_back(sig);
        return false;
      }
      return true;
    };
    std::vector<Signal> polled_signals;
    for (const auto& sig : to_poll)
      if (keep(sig, false)) polled_signals.push_back(sig);
    pdo_configs.clear();
    tpdos.clear();
    std::string text;
    const auto fb = opt.feedback_ms;
    for (std::size_t g = 0; g < groups.size(); ++g) {
      std::vector<Signal> mapped;
      for (const auto& sig : groups[g].signals)
        if (keep(sig, true)) mapped.push_back(sig);
      if (mapped.empty()) continue;
      PdoConfig c;
      c.transmit = true;
      c.number = offer.tpdos[g];
      for (const auto& sig : mapped) c.mapping.entries.push_back(sig.entry);
      std::string when;
      switch (groups[g].kind) {
        case Kind::on_change:
          c.transmission_type = transmission::event_profile;
          c.event_timer_ms = std::uint16_t(fb * 10);
          when = "on change";
          break;
        case Kind::cyclic:
          if (opt.sync_tpdo) {
            c.transmission_type = transmission::every_sync;
            when = "every SYNC";
          } else {
            c.transmission_type = transmission::event_profile;
            c.inhibit_100us = std::uint16_t(fb * 10);
            c.event_timer_ms = fb;
            when = "every " + std::to_string(fb) + " ms";
          }
          break;
        case Kind::timed:
          c.transmission_type = transmission::event_profile;
          c.inhibit_100us = std::uint16_t(fb * 10);
          c.event_timer_ms = std::uint16_t(fb * 5);
          when = "every " + std::to_string(fb * 5) + " ms";
          break;
      }
      text += (text.empty() ? "" : "; ") + std::string("TPDO") + std::to_string(c.number) + " " + signals_text(mapped) +
              " " + when;
      tpdos.push_back({cob::tpdo(c.number, node), c.mapping});
      pdo_configs.push_back(std::move(c));
    }
    for (const auto& sig : unmappable) polled_signals.push_back(sig);
    polled.clear();
    for (const auto& sig : polled_signals) polled.push_back(sig.entry);
    if (!polled_signals.empty())
      text += (text.empty() ? "" : "; ") + std::string("by SDO every ") + std::to_string(opt.poll_ms) +
              " ms: " + signals_text(polled_signals);
    const std::size_t has = offer.tpdos.size() + offer.refused_tpdos;
    std::string why = "the drive has " + std::to_string(has) + " TPDO" + (has == 1 ? "" : "s");
    fallback.clear();
    for (const auto& r : offer.refusals) fallback += (fallback.empty() ? "" : "; ") + r;
    if (!fallback.empty()) {
      fallback = "the drive refused the PDO mapping of " + fallback +
                 "; what those PDOs were to carry is polled by SDO";
      why += "; refused: " + std::to_string(offer.refusals.size()) + " PDO" +
             (offer.refusals.size() == 1 ? "" : "s");
    }
    if (!unmappable.empty()) why += "; not PDO-mappable in the EDS: " + signals_text(unmappable);
    if (!missing.empty()) why += "; not in the EDS, left out: " + signals_text(missing);
    text += " (" + why + ")";
    has_mode_display = offer.present(obj::modes_display);
    // The CSP set-point: the first RPDO the drive has.
    rpdo.reset();
    csp_refusal.clear();
    if (offer.rpdos.empty()) {
      csp_refusal = offer.refusals.size() > offer.refused_tpdos
                        ? "the drive refused the mapping of its RPDO"
                        : "the drive has no RPDO";
    } else if (!offer.present(obj::target_position) || !offer.mappable(obj::target_position)) {
      csp_refusal = "target position 0x607A is not PDO-mappable in the EDS";
    } else {
      rpdo = offer.rpdos.front();
      PdoConfig c;
      c.transmit = false;
      c.number = *rpdo;
      c.transmission_type = transmission::every_sync;
      c.mapping.entries.push_back({obj::target_position, 0, 32});
      pdo_configs.push_back(std::move(c));
      text += "; RPDO" + std::to_string(*rpdo) + " target position 0x607A at each SYNC";
    }
    if (!csp_refusal.empty()) text += "; no CSP: " + csp_refusal;
    plan_text = std::move(text);
  }

  void configure_pdos(const std::shared_ptr<Offer>& offer, DoneHandler done) {
    plan(*offer);
    std::vector<detail::Step> pdos;
    std::weak_ptr<Impl> weak = shared_from_this();
    for (const auto& p : pdo_configs)
      pdos.push_back([weak, p, offer](DoneHandler d) {
        auto self = weak.lock();
        if (!self) return;
        self->master.configure_pdo(self->node, p, [p, offer, d](const Status& s) {
          if (s || s.code != "sdo_abort") return d(s);
          auto& list = p.transmit ? offer->tpdos : offer->rpdos;
          list.erase(std::remove(list.begin(), list.end(), p.number), list.end());
          if (p.transmit) ++offer->refused_tpdos;
          // "SDO download 0x1A00:00 aborted by the node: ...", without the node named twice before
          // it.
          const auto sdo = s.message.find("SDO ");
          offer->refusals.push_back(std::string(p.transmit ? "TPDO" : "RPDO") +
                                    std::to_string(p.number) + " (" +
                                    s.message.substr(sdo == std::string::npos ? 0 : sdo) + ")");
          // Not a success: the steps stop here, and the PDOs are laid out again below.
          d(Status::failure("replan", ""));
        });
      });
    detail::run_steps(std::move(pdos), [weak, offer, done = std::move(done)](const Status& s) {
      auto self = weak.lock();
      if (!self) return;
      if (s.code == "replan") return self->configure_pdos(offer, done);
      done(s);
    });
  }

  void detach() {
    ++poll_round;
    poll_timer.cancel();
    for (auto id : pdo_subs) master.remove_pdo_handler(id);
    master.remove_event_handler(event_sub);
    master.remove_sync_handler(sync_sub);
  }

  void report_fault(const Status& s) {
    auto handlers = fault_handlers;
    for (auto& h : handlers) h(s);
  }

  void on_statusword(std::uint16_t value) {
    const State before = state();
    const bool had = sw.has_value();
    sw = value;
    status_seen = true;
    const State now = state();
    if (had && now != before && (now == State::fault || now == State::fault_reaction_active) &&
        before != State::fault && before != State::fault_reaction_active)
      report_fault(Status::failure("fault", label + ": " + cia402::to_string(now) + " (" + fault_detail() +
                                                "; statusword " + hex4(value) + ")"));
    updated();
  }

  void on_event(const NodeEvent& e) {
    if (e.node != node) return;
    switch (e.kind) {
      case NodeEvent::Kind::emergency:
        emcy = e.emergency;
        if (e.emergency.code != 0)
          report_fault(Status::failure("emergency", label + ": EMCY " + hex4(e.emergency.code) + " " +
                                                        emcy_text(e.emergency.code)));
        break;
      case NodeEvent::Kind::heartbeat_lost:
        hb_lost = true;
        report_fault(Status::failure("heartbeat_lost", label + ": heartbeat lost (none within " +
                                                           std::to_string(opt.heartbeat_timeout_ms) + " ms)"));
        break;
      case NodeEvent::Kind::heartbeat_resumed: hb_lost = false; break;
      default: break;
    }
    updated();
  }

  void updated() {
    auto handlers = update_handlers;
    for (auto& h : handlers) h();
    check_waiters();
  }

  void check_waiters() {
    std::vector<std::pair<DoneHandler, Status>> finished;
    for (auto it = waiters.begin(); it != waiters.end();) {
      if (auto r = it->second.check()) {
        finished.emplace_back(std::move(it->second.done), std::move(*r));
        it = waiters.erase(it);
      } else {
        ++it;
      }
    }
    for (auto& [d, s] : finished) d(s);
  }

  // Completes when check() gives a Status; timeout_status() after timeout.
  void wait(Check check, Duration timeout, std::function<Status()> timeout_status, DoneHandler done) {
    if (auto r = check()) return done(*r);
    const auto id = ++next_waiter;
    auto timer = std::make_unique<Timer>(master.clock(), master.executor());
    std::weak_ptr<Impl> weak = shared_from_this();
    timer->start_after(timeout, [weak, id, timeout_status] {
      auto s = weak.lock();
      if (!s) return;
      auto it = s->waiters.find(id);
      if (it == s->waiters.end()) return;
      auto d = std::move(it->second.done);
      s->waiters.erase(it);
      d(timeout_status());
    });
    waiters.emplace(id, Waiter{std::move(check), std::move(timer), std::move(done)});
  }

  // Guards a handler so it is dropped if the drive object is gone.
  DoneHandler guard(std::function<void(Impl&, const Status&)> fn) {
    std::weak_ptr<Impl> weak = shared_from_this();
    return [weak, fn = std::move(fn)](const Status& s) {
      if (auto self = weak.lock()) fn(*self, s);
    };
  }

  void write_controlword(std::uint16_t value, DoneHandler done) {
    master.sdo_write(node, obj::controlword, 0, value, 2, guard([value, done](Impl& self, const Status& s) {
      if (s) return done(s);
      done(Status::failure(s.code, self.label + ": controlword " + hex4(value) + " (" + command_name(value) +
                                       ") refused in " + self.where() + ": " + s.message,
                           s.abort_code));
    }));
  }

  // Sends a controlword and waits for the power state it leads to.
  void command(std::uint16_t value, State expected, DoneHandler done, bool fail_on_fault = true) {
    write_controlword(value, guard([value, expected, done, fail_on_fault](Impl& self, const Status& s) {
      if (!s) return done(s);
      self.wait(
          [&self, expected, value, fail_on_fault]() -> std::optional<Status> {
            const State now = self.state();
            if (now == expected) return Status::success();
            if (self.hb_lost)
              return self.fail("heartbeat_lost", std::string("heartbeat lost while waiting for '") +
                                                     cia402::to_string(expected) + "'", "0x1017");
            if (fail_on_fault && (now == State::fault || now == State::fault_reaction_active))
              return self.fail("fault", std::string("faulted while waiting for '") + cia402::to_string(expected) +
                                            "' after controlword " + hex4(value) + " (" + self.fault_detail() + ")",
                               "0x6041");
            return std::nullopt;
          },
          self.opt.state_timeout,
          [&self, expected, value] {
            return self.fail("timeout", std::string("no '") + cia402::to_string(expected) + "' within " +
                                            ms_text(self.opt.state_timeout) + " after controlword " +
                                            hex4(value) + " (" + command_name(value) + ")",
                             "0x6040/0x6041");
          },
          done);
    }));
  }

  void enable_step(int budget, DoneHandler done) {
    if (budget == 0) return done(fail("refused", "could not reach 'operation enabled'", "0x6041"));
    auto next = guard([budget, done](Impl& self, const Status& s) {
      if (!s) return done(s);
      self.enable_step(budget - 1, done);
    });
    switch (state()) {
      case State::operation_enabled: return done(Status::success());
      case State::fault:
      case State::fault_reaction_active:
        return done(fail("fault", "is in fault (" + fault_detail() + "); reset the fault first", "0x6041"));
      case State::not_ready_to_switch_on:
      case State::switch_on_disabled: return command(cw::shutdown, State::ready_to_switch_on, next);
      case State::ready_to_switch_on: return command(cw::switch_on, State::switched_on, next);
      case State::switched_on:
        csp_target = position;  // a CSP stream restarts from where the axis stands
        return command(cw::enable_operation, State::operation_enabled, next);
      case State::quick_stop_active: return command(cw::disable_voltage, State::switch_on_disabled, next);
    }
  }

  void set_mode(Mode m, DoneHandler done) {
    const std::string what = std::string("mode ") + std::to_string(int(m)) + " (" + cia402::to_string(m) + ")";
    master.sdo_write(node, obj::modes_of_operation, 0, std::uint8_t(std::int8_t(m)), 1,
                     guard([m, what, done](Impl& self, const Status& s) {
                       if (!s)
                         return done(Status::failure(s.code, self.label + ": " + what + " refused in " +
                                                                 self.where() + ": " + s.message,
                                                     s.abort_code));
                       self.confirm_mode(m, what, 10, done);
                     }));
  }

  void confirm_mode(Mode m, std::string what, int tries, DoneHandler done) {
    std::weak_ptr<Impl> weak = shared_from_this();
    master.sdo_read(node, obj::modes_display, 0, [weak, m, what, tries, done](const Status& s, std::uint64_t v) {
      auto self = weak.lock();
      if (!self) return;
      if (!s) return done(Status::failure(s.code, self->label + ": reading the mode display: " + s.message, s.abort_code));
      self->mode_display = Mode(std::int8_t(v));
      if (self->mode_display == m) return done(Status::success());
      if (tries <= 1)
        return done(self->fail("refused", what + " not confirmed: the drive shows mode " +
                                              std::to_string(int(self->mode_display)),
                               "0x6060/0x6061"));
      auto timer = std::make_shared<Timer>(self->master.clock(), self->master.executor());
      timer->start_after(self->opt.state_timeout / 10, [weak, m, what, tries, done, timer] {
        if (auto s2 = weak.lock()) s2->confirm_mode(m, what, tries - 1, done);
      });
    });
  }

  void move_pp(std::int32_t target, std::uint32_t velocity_limit, DoneHandler done) {
    if (state() != State::operation_enabled)
      return done(fail("refused", "cannot move: not in 'operation enabled'", "0x6041"));
    std::vector<detail::Step> steps;
    std::weak_ptr<Impl> weak = shared_from_this();
    auto self_step = [weak](std::function<void(Impl&, DoneHandler)> fn) -> detail::Step {
      return [weak, fn](DoneHandler d) {
        if (auto s = weak.lock()) fn(*s, std::move(d));
      };
    };
    if (mode_display != Mode::profile_position)
      steps.push_back(self_step([](Impl& s, DoneHandler d) { s.set_mode(Mode::profile_position, d); }));
    if (velocity_limit)
      steps.push_back(self_step([velocity_limit](Impl& s, DoneHandler d) {
        s.master.sdo_write(s.node, obj::profile_velocity, 0, velocity_limit, 4, s.guard([d](Impl& me, const Status& st) {
          if (st) return d(st);
          d(Status::failure(st.code, me.label + ": profile velocity refused: " + st.message, st.abort_code));
        }));
      }));
    steps.push_back(self_step([target](Impl& s, DoneHandler d) {
      s.master.sdo_write(s.node, obj::target_position, 0, std::uint32_t(target), 4, s.guard([d](Impl& me, const Status& st) {
        if (st) return d(st);
        d(Status::failure(st.code, me.label + ": target position refused: " + st.message, st.abort_code));
      }));
    }));
    steps.push_back(self_step([](Impl& s, DoneHandler d) { s.write_controlword(cw::enable_operation, d); }));
    steps.push_back(self_step([](Impl& s, DoneHandler d) {
      s.write_controlword(cw::enable_operation | cw::new_setpoint, s.guard([d](Impl& me, const Status& st) {
        if (!st) return d(st);
        me.wait([&me] { return me.moving_check(swb::setpoint_acknowledge, false); }, me.opt.state_timeout,
                [&me] {
                  return me.fail("timeout", "set-point not acknowledged within " + ms_text(me.opt.state_timeout),
                                 "0x6040/0x6041 bit 12");
                },
                d);
      }));
    }));
    steps.push_back(self_step([](Impl& s, DoneHandler d) { s.write_controlword(cw::enable_operation, d); }));
    steps.push_back(self_step([target](Impl& s, DoneHandler d) {
      s.wait([&s] { return s.moving_check(swb::target_reached, true); }, s.opt.move_timeout,
             [&s, target] {
               return s.fail("timeout", "target " + std::to_string(target) + " not reached within " +
                                            ms_text(s.opt.move_timeout) + " (at " + std::to_string(s.position) + ")",
                             "0x607A/0x6041 bit 10");
             },
             d);
    }));
    // The statusword with "target reached" can overtake the last position PDO: the position
    // reported with the move is read from the drive, not taken from the feedback of before.
    steps.push_back(self_step([](Impl& s, DoneHandler d) {
      s.read_position([d](const Status& st, std::int32_t) { d(st); });
    }));
    detail::run_steps(std::move(steps), std::move(done));
  }

  void read_position(std::function<void(const Status&, std::int32_t)> done) {
    std::weak_ptr<Impl> weak = shared_from_this();
    master.sdo_read(node, obj::position_actual, 0, [weak, done](const Status& s, std::uint64_t v) {
      auto self = weak.lock();
      if (!self) return;
      if (!s)
        return done(Status::failure(s.code, self->label + ": reading the position actual value: " + s.message,
                                    s.abort_code),
                    self->position);
      self->position = std::int32_t(std::uint32_t(v));
      done(s, self->position);
    });
  }

  // While a PP move runs: done when the statusword bit is set (and, for target reached, the
  // acknowledge is gone, so an old "reached" is not taken for the new one); fails on a fault.
  std::optional<Status> moving_check(std::uint16_t bit, bool need_ack_clear) {
    const State now = state();
    if (hb_lost) return fail("heartbeat_lost", "heartbeat lost during the move", "0x1017");
    if (now != State::operation_enabled) {
      const bool fe = sw && (*sw & swb::following_error);
      return fail(fe ? "following_error" : "fault",
                  std::string("left 'operation enabled' during the move (") + fault_detail() + ")", "0x6041");
    }
    if (!sw) return std::nullopt;
    if ((*sw & bit) && (!need_ack_clear || !(*sw & swb::setpoint_acknowledge))) return Status::success();
    return std::nullopt;
  }
};

Cia402Drive::Cia402Drive(Master& master, NodeId node, Cia402Options options) {
  check_node(node, "CiA 402 drive node");
  impl_ = std::make_shared<Impl>(master, node, std::move(options));
  impl_->attach(impl_);
}

Cia402Drive::~Cia402Drive() { impl_->detach(); }

void Cia402Drive::configure(DoneHandler done) {
  auto& m = impl_->master;
  const NodeId n = impl_->node;
  const auto& o = impl_->opt;
  if (o.sdo_timeout) m.set_sdo_timeout(n, *o.sdo_timeout);
  std::weak_ptr<Impl> weak = impl_;
  auto write = [&m, n](std::uint16_t i, std::uint8_t s, std::uint64_t v, std::size_t size) -> detail::Step {
    return [&m, n, i, s, v, size](DoneHandler d) { m.sdo_write(n, i, s, v, size, std::move(d)); };
  };
  auto offer = std::make_shared<Offer>();
  offer->eds = o.eds.get();
  std::vector<detail::Step> steps;
  steps.push_back([&m, n](DoneHandler d) {
    m.nmt(NmtCommand::enter_preoperational, n);
    d(Status::success());
  });
  steps.push_back(write(0x1017, 0, o.heartbeat_ms, 2));
  // Written even when off, so a consumer time left by an earlier master does not linger.
  steps.push_back(write(0x1016, 1,
                        o.master_heartbeat_timeout_ms
                            ? heartbeat_consumer_entry(m.options().node_id, o.master_heartbeat_timeout_ms)
                            : 0,
                        4));
  // Which PDOs there are: from the EDS, or by reading each one's COB-ID (one RPDO is all the
  // plan uses, so that search stops at the first).
  if (o.eds) {
    for (int k = 1; k <= 4; ++k) {
      if (o.eds->object(std::uint16_t(0x1800 + k - 1)) && o.eds->object(std::uint16_t(0x1A00 + k - 1)))
        offer->tpdos.push_back(k);
      if (o.eds->object(std::uint16_t(0x1400 + k - 1)) && o.eds->object(std::uint16_t(0x1600 + k - 1)))
        offer->rpdos.push_back(k);
    }
  } else {
    for (int k = 1; k <= 4; ++k)
      for (const bool transmit : {true, false})
        steps.push_back([&m, n, k, transmit, offer](DoneHandler d) {
          auto& list = transmit ? offer->tpdos : offer->rpdos;
          if (!transmit && !list.empty()) return d(Status::success());
          const auto index = std::uint16_t((transmit ? 0x1800 : 0x1400) + k - 1);
          m.sdo_read(n, index, 1, [offer, transmit, k, d, index](const Status& s, std::uint64_t) {
            if (s) {
              (transmit ? offer->tpdos : offer->rpdos).push_back(k);
              return d(s);
            }
            if (s.code == "sdo_abort" && (s.abort_code == abort_code::no_object || s.abort_code == abort_code::no_subindex))
              return d(Status::success());
            d(Status::failure(s.code, "asking for " + std::string(index >= 0x1800 ? "TPDO" : "RPDO") +
                                          std::to_string(k) + " (" + object_name(index, 1) + "): " + s.message,
                              s.abort_code));
          });
        });
  }
  // The plan, then the PDOs it needs. A drive whose mapping is fixed answers the mapping writes
  // with an SDO abort: that PDO is dropped from the offer and the plan made again, so what it was
  // to carry is polled by SDO instead (feedback_fallback() says so).
  steps.push_back([weak, offer](DoneHandler d) {
    if (auto self = weak.lock()) self->configure_pdos(offer, std::move(d));
  });
  auto read = [weak, &m, n](std::uint16_t index, std::function<void(Impl&, std::uint64_t)> store) -> detail::Step {
    return [weak, &m, n, index, store](DoneHandler d) {
      m.sdo_read(n, index, 0, [weak, store, d](const Status& s, std::uint64_t v) {
        auto self = weak.lock();
        if (!self) return;
        if (s) store(*self, v);
        d(s);
      });
    };
  };
  steps.push_back(read(obj::position_actual, [](Impl& s, std::uint64_t v) {
    s.position = std::int32_t(std::uint32_t(v));
    s.csp_target = s.position;
  }));
  steps.push_back([weak, read](DoneHandler d) {
    auto self = weak.lock();
    if (!self) return;
    // A drive without a mode display (the EDS says so) shows the mode it was set to.
    if (!self->has_mode_display) return d(Status::success());
    read(obj::modes_display, [](Impl& s, std::uint64_t v) { s.mode_display = Mode(std::int8_t(v)); })(d);
  });
  steps.push_back(read(obj::statusword, [](Impl& s, std::uint64_t v) { s.sw = std::uint16_t(v); }));
  steps.push_back([&m, n, weak](DoneHandler d) {
    auto self = weak.lock();
    if (!self) return;
    self->subscribe_tpdos();
    self->status_seen = false;
    m.nmt(NmtCommand::start, n);
    if (self->opt.heartbeat_ms && self->opt.heartbeat_timeout_ms)
      m.monitor_heartbeat(n, std::chrono::milliseconds(self->opt.heartbeat_timeout_ms));
    self->hb_lost = false;
    self->poll_timer.cancel();
    self->poll(++self->poll_round);
    // The statusword (PDO, or the first poll) proves the node is operational and its feedback
    // reaches the master.
    self->wait([s = self.get()]() -> std::optional<Status> {
      if (s->status_seen) return Status::success();
      return std::nullopt;
    }, self->opt.state_timeout, [s = self.get()] {
      return s->fail("timeout", "no statusword within " + ms_text(s->opt.state_timeout) + " after NMT start (" +
                                    s->plan_text + ")",
                     "0x1800/0x6041");
    }, d);
  });
  detail::run_steps(std::move(steps), [weak, done = std::move(done)](const Status& s) {
    auto self = weak.lock();
    if (!self) return;
    if (s) return done(s);
    done(Status::failure(s.code, self->label + ": configuration failed: " + s.message, s.abort_code));
  });
}

void Cia402Drive::enable(DoneHandler done) { impl_->enable_step(6, std::move(done)); }

void Cia402Drive::disable(DoneHandler done) {
  const State s = impl_->state();
  if (s == State::ready_to_switch_on) return done(Status::success());
  if (s == State::fault || s == State::fault_reaction_active)
    return done(impl_->fail("fault", "is in fault (" + impl_->fault_detail() + ")", "0x6041"));
  impl_->csp = false;
  impl_->command(cw::shutdown, State::ready_to_switch_on, std::move(done));
}

void Cia402Drive::quick_stop(DoneHandler done) {
  impl_->csp = false;
  impl_->command(cw::quick_stop, State::switch_on_disabled, std::move(done));
}

void Cia402Drive::fault_reset(DoneHandler done) {
  const State s = impl_->state();
  if (s != State::fault && s != State::fault_reaction_active) return done(Status::success());
  impl_->csp = false;
  // Bit 7 acts on its rising edge: clear it first in case it was left set.
  impl_->write_controlword(cw::disable_voltage, impl_->guard([done](Impl& self, const Status& st) {
    if (!st) return done(st);
    self.command(cw::fault_reset, State::switch_on_disabled, self.guard([done](Impl& me, const Status& r) {
      if (r) {
        me.emcy.reset();
        return done(r);
      }
      done(Status::failure(r.code, r.message + "; the fault persists (" + me.fault_detail() + ")", r.abort_code));
    }), false);
  }));
}

void Cia402Drive::set_mode(cia402::Mode mode, DoneHandler done) { impl_->set_mode(mode, std::move(done)); }

void Cia402Drive::move_pp(std::int32_t target, std::uint32_t velocity, DoneHandler done) {
  impl_->csp = false;
  impl_->move_pp(target, velocity, std::move(done));
}

void Cia402Drive::read_position(std::function<void(const Status&, std::int32_t)> done) {
  impl_->read_position(std::move(done));
}

void Cia402Drive::start_csp(DoneHandler done) {
  if (!impl_->csp_refusal.empty())
    return done(impl_->fail("refused", "cannot stream CSP set-points: " + impl_->csp_refusal, "0x1400/0x607A"));
  impl_->csp_target = impl_->position;
  impl_->set_mode(Mode::cyclic_sync_position, impl_->guard([done](Impl& self, const Status& s) {
    if (s) {
      self.csp_target = self.position;
      self.csp = true;
    }
    done(s);
  }));
}

void Cia402Drive::set_target(std::int32_t position) { impl_->csp_target = position; }
void Cia402Drive::stop_csp() { impl_->csp = false; }
bool Cia402Drive::csp_active() const { return impl_->csp; }

const std::string& Cia402Drive::feedback_plan() const { return impl_->plan_text; }
const std::string& Cia402Drive::feedback_fallback() const {
  return impl_->fallback;
}
NodeId Cia402Drive::node() const { return impl_->node; }
const std::string& Cia402Drive::name() const { return impl_->display_name; }
cia402::State Cia402Drive::state() const { return impl_->state(); }
std::uint16_t Cia402Drive::statusword() const { return impl_->sw.value_or(0); }
cia402::Mode Cia402Drive::mode() const { return impl_->mode_display; }
std::int32_t Cia402Drive::position() const { return impl_->position; }
std::int32_t Cia402Drive::velocity() const { return impl_->velocity; }
std::int32_t Cia402Drive::following_error() const { return impl_->following_error; }
std::int32_t Cia402Drive::target() const { return impl_->csp_target; }
bool Cia402Drive::heartbeat_lost() const { return impl_->hb_lost; }
std::optional<Emergency> Cia402Drive::last_emergency() const { return impl_->emcy; }
void Cia402Drive::on_fault(std::function<void(const Status&)> handler) {
  impl_->fault_handlers.push_back(std::move(handler));
}
void Cia402Drive::on_update(std::function<void()> handler) { impl_->update_handlers.push_back(std::move(handler)); }

}  // namespace cellvisor::canopen
