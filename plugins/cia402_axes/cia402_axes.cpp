#include "cia402_axes.hpp"

#include <cellvisor/canopen/sequence.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace cellvisor::axes {

using canopen::DoneHandler;
using canopen::Status;
using canopen::Step;
namespace cia402 = canopen::cia402;

Json number_setting(Json exclusive_min, Json max, Json fallback, const char* what) {
  return Json{{"type", "number"},
              {"exclusiveMinimum", std::move(exclusive_min)},
              {"maximum", std::move(max)},
              {"default", std::move(fallback)},
              {"description", what}};
}

Json bus_settings_properties() {
  const auto ms = [](int lo, int hi, const char* what) {
    return Json{{"type", "integer"}, {"minimum", lo}, {"maximum", hi}, {"description", what}};
  };
  return {
      {"bus",
       {{"type", "string"},
        {"description",
         "the CAN bus: virtual:<name>, socketcan:<ifname> or socketcand:<host>:<port>/<bus>; "
         "a virtual: bus in virtual time"}}},
      {"node",
       {{"type", "integer"},
        {"minimum", 1},
        {"maximum", 127},
        {"default", 1},
        {"description", "CANopen node id"}}},
      {"simulate",
       {{"type", "boolean"},
        {"default", false},
        {"description", "simulated CiA 402 drives on the same bus"}}},
      {"simulation_tick_ms",
       {{"type", "number"},
        {"minimum", 0.1},
        {"maximum", 100},
        {"description", "control period of a simulated drive"}}},
      {"eds",
       {{"type", "string"}, {"description", "the drives' EDS file, relative to the cell file"}}},
      {"sdo_timeout_ms",
       {{"type", "integer"},
        {"minimum", 10},
        {"maximum", 60000},
        {"description", "how long the master waits for each SDO answer (500 unless set)"}}},
      {"heartbeat_ms",
       {{"type", "integer"},
        {"minimum", 0},
        {"maximum", 10000},
        {"default", 100},
        {"description", "the drives' heartbeat period; 0 turns it off"}}},
      {"heartbeat_timeout_ms", ms(0, 60000,
                                  "the master's heartbeat consumer time, above heartbeat_ms (500 "
                                  "in virtual time, 1500 in real time)")},
      {"master_heartbeat_timeout_ms",
       ms(150, 60000,
          "the drives' consumer time of the master's 100 ms heartbeat (2000 in real time)")},
  };
}

std::string read_bus_uri(const Json& config, const Clock& clock) {
  const std::string uri = config.at("bus").get<std::string>();
  const bool is_virtual = uri.rfind("virtual:", 0) == 0 && uri.size() > 8;
  const bool known = is_virtual || uri.rfind("socketcan:", 0) == 0 || uri.rfind("socketcand:", 0) == 0;
  if (!known)
    throw ConfigError("/bus", "\"" + uri + "\" is not a CAN bus URI (virtual:<name>, socketcan:<ifname>, "
                                           "socketcand:<host>:<port>/<bus>)");
  if (clock.is_virtual() && !is_virtual)
    throw ConfigError("/bus", "bus \"" + uri + "\" is real hardware, which only runs in real time; in virtual time "
                                               "use a virtual: bus with \"simulate\": true");
  return uri;
}

void read_bus_timing(const Json& config, canopen::Cia402Options& options, const Clock& clock) {
  if (config.contains("sdo_timeout_ms"))
    options.sdo_timeout = std::chrono::milliseconds(config["sdo_timeout_ms"].get<std::int64_t>());
  if (!clock.is_virtual()) {
    options.heartbeat_timeout_ms = kRealTimeHeartbeatTimeoutMs;
    options.master_heartbeat_timeout_ms = kRealTimeMasterHeartbeatTimeoutMs;
  }
  options.heartbeat_ms = config.value("heartbeat_ms", options.heartbeat_ms);
  options.heartbeat_timeout_ms = config.value("heartbeat_timeout_ms", options.heartbeat_timeout_ms);
  options.master_heartbeat_timeout_ms =
      config.value("master_heartbeat_timeout_ms", options.master_heartbeat_timeout_ms);
  if (options.heartbeat_timeout_ms <= options.heartbeat_ms)
    throw ConfigError(config.contains("heartbeat_timeout_ms") ? "/heartbeat_timeout_ms" : "/heartbeat_ms",
                      "heartbeat_timeout_ms (" + std::to_string(options.heartbeat_timeout_ms) +
                          ") must be longer than heartbeat_ms (" + std::to_string(options.heartbeat_ms) + ")");
  if (clock.is_virtual()) return;
  // In real time on a machine that is not a real-time one, a heartbeat can be late by what the
  // scheduler does to three processes (drive, hub, cellvisord): a timeout that does not cover it
  // would stop the cell for nothing, so it is refused here rather than found out mid-run.
  auto refuse = [](const std::string& key, unsigned value, unsigned period, const char* whose) {
    throw ConfigError("/" + key, key + " " + std::to_string(value) + " is too short in real time: " + whose +
                                     " heartbeat every " + std::to_string(period) + " ms can arrive up to " +
                                     std::to_string(kRealTimeLatenessMs) +
                                     " ms late on a loaded machine (docs/canopen.md, \"Real time\"); set " + key +
                                     " to at least " + std::to_string(period + kRealTimeLatenessMs) +
                                     ", or run the cell in virtual time");
  };
  if (options.heartbeat_ms && options.heartbeat_timeout_ms < options.heartbeat_ms + kRealTimeLatenessMs)
    refuse("heartbeat_timeout_ms", options.heartbeat_timeout_ms, options.heartbeat_ms, "the drives'");
  const unsigned master_period = unsigned(kMasterHeartbeatMs);
  if (options.master_heartbeat_timeout_ms < master_period + kRealTimeLatenessMs)
    refuse("master_heartbeat_timeout_ms", options.master_heartbeat_timeout_ms, master_period, "the master's");
}

void read_eds(const Json& config, DeviceContext& ctx, canopen::Cia402Options& options) {
  if (!config.contains("eds")) return;
  const auto path = ctx.resolve_path(config["eds"].get<std::string>());
  try {
    options.eds = std::make_shared<const canopen::Eds>(canopen::read_eds(path));
  } catch (const std::exception& e) {
    throw ConfigError("/eds", e.what());
  }
}

AxisGroup::AxisGroup(DeviceContext& ctx, BusSettings bus, std::vector<AxisSettings> axes)
    : ctx_(ctx), settings_(std::move(bus)), axes_(std::move(axes)) {}

AxisGroup::~AxisGroup() {
  // Drives unsubscribe from the master before it goes; simulated drives before their buses.
  // The bus goes while the group is whole: closing it tells the state handler, which must not
  // report that as a fault, nor find the fault handler already gone.
  reporting_ = false;
  drives_.clear();
  master_.reset();
  sims_.clear();
  sim_buses_.clear();
  bus_.reset();
}

void AxisGroup::open_bus() {
  if (master_) return;
  bus_ = can::open_bus(settings_.uri, ctx_.executor(), ctx_.clock(), settings_.bus_options);
  canopen::MasterOptions mo;
  mo.boot_timeout = settings_.boot_timeout;
  master_ = std::make_unique<canopen::Master>(*bus_, ctx_.clock(), ctx_.executor(), mo);
  // A link that drops loses frames (set-points, heartbeats, SDO answers): the drives may have
  // reacted on their own, so it is a fault; the operator's reset brings the axes up again.
  bus_->on_state([this](can::BusState s, const std::string& detail) {
    const bool down = s == can::BusState::disconnected || s == can::BusState::bus_off;
    if (down && reporting_ && fault_handler_)
      fault_handler_(Status::failure("bus", "bus " + settings_.uri + " " + can::to_string(s) +
                                                (detail.empty() ? "" : ": " + detail)));
  });
  // Registered before the drives' own handlers, so set-points chosen here go out this cycle.
  master_->on_sync([this](std::uint64_t) {
    if (sync_handler_) sync_handler_();
  });
  for (const auto& a : axes_) {
    auto o = settings_.drive;
    o.name = a.name;
    drives_.push_back(std::make_unique<canopen::Cia402Drive>(*master_, a.node, o));
    drives_.back()->on_fault([this](const Status& s) {
      if (reporting_ && fault_handler_) fault_handler_(s);
    });
    if (settings_.simulate) {
      sim_buses_.push_back(can::open_bus(settings_.uri, ctx_.executor(), ctx_.clock(), settings_.bus_options));
      canopen::SimulatedDriveOptions so;
      so.node = a.node;
      so.device_name = "cellvisor drive-sim " + a.name;
      so.max_velocity = a.max_velocity;
      so.acceleration = a.acceleration;
      so.following_error_window = a.following_error_window;
      so.min_position = a.min_position;
      so.max_position = a.max_position;
      so.initial_position = a.initial_position;
      so.tick = settings_.simulation_tick;
      sims_.push_back(std::make_unique<canopen::SimulatedDrive>(*sim_buses_.back(), ctx_.clock(), ctx_.executor(), so));
    }
  }
}

void AxisGroup::start_cyclic() {
  if (cyclic_) return;
  cyclic_ = true;
  master_->produce_heartbeat(settings_.master_heartbeat);
  if (settings_.sync_period > Duration::zero()) master_->start_sync(settings_.sync_period);
}

void AxisGroup::read_standing(std::function<void(const Status&, std::vector<AxisReading>)> done,
                              Duration standstill_limit, Duration standstill_poll) {
  try {
    open_bus();
  } catch (const std::exception& e) {
    return done(Status::failure("bus", e.what()), {});
  }
  auto out = std::make_shared<std::vector<AxisReading>>(axes_.size());
  standstill_timers_.clear();
  for (std::size_t i = 0; i < axes_.size(); ++i)
    standstill_timers_.push_back(std::make_unique<Timer>(ctx_.clock(), ctx_.executor()));
  const TimePoint until = ctx_.clock().now() + standstill_limit;
  std::vector<Step> all;
  for (std::size_t i = 0; i < axes_.size(); ++i)
    all.push_back([this, i, out, until, standstill_poll](DoneHandler d) {
      read_axis(i, out, until, standstill_poll, std::move(d));
    });
  master_->when_bus_open(
      [all = std::move(all), out, done = std::move(done)](const Status& s) mutable {
        if (!s) return done(s, {});
        canopen::run_parallel(std::move(all), [out, done](const Status& st) {
          done(st, st ? *out : std::vector<AxisReading>{});
        });
      },
      settings_.boot_timeout);
}

void AxisGroup::read_axis(std::size_t i, std::shared_ptr<std::vector<AxisReading>> out,
                          TimePoint until, Duration poll, DoneHandler done) {
  const auto node = axes_[i].node;
  const std::string drive = "drive " + axes_[i].name + " (node " + std::to_string(node) + ")";
  auto named = [drive, done](const Status& st) {
    if (st || st.message.rfind("drive ", 0) == 0) return done(st);
    done(Status::failure(st.code, drive + ": " + st.message, st.abort_code));
  };
  auto read = [this, node, out, i](std::uint16_t index, void (*put)(AxisReading&, std::uint64_t)) {
    return Step([this, node, out, i, index, put](DoneHandler d) {
      master_->sdo_read(node, index, 0, [out, i, put, d](const Status& st, std::uint64_t v) {
        if (st) put((*out)[i], v);
        d(st);
      });
    });
  };
  std::vector<Step> steps;
  steps.push_back(read(cia402::obj::position_actual, [](AxisReading& r, std::uint64_t v) {
    r.position = std::int32_t(std::uint32_t(v));
  }));
  steps.push_back([this, i, out, until, poll, drive](DoneHandler d) {
    wait_standstill(i, out, until, poll, drive, std::move(d));
  });
  steps.push_back(read(cia402::obj::statusword,
                       [](AxisReading& r, std::uint64_t v) { r.statusword = std::uint16_t(v); }));
  steps.push_back(read(cia402::obj::target_position, [](AxisReading& r, std::uint64_t v) {
    r.target = std::int32_t(std::uint32_t(v));
  }));
  // The position window is optional in CiA 402: without it the plugin's own tolerance holds.
  steps.push_back([this, node, out, i](DoneHandler d) {
    master_->sdo_read(node, cia402::obj::position_window, 0,
                      [out, i, d](const Status& st, std::uint64_t v) {
                        if (st) (*out)[i].window = std::uint32_t(v);
                        d(Status::success());
                      });
  });
  canopen::run_steps(std::move(steps), std::move(named));
}

void AxisGroup::wait_standstill(std::size_t i, std::shared_ptr<std::vector<AxisReading>> out,
                                TimePoint until, Duration poll, std::string drive,
                                DoneHandler done) {
  const std::int32_t last = (*out)[i].position;
  standstill_timers_[i]->start_after(poll, [this, i, out, until, poll, drive, last, done] {
    master_->sdo_read(
        axes_[i].node, cia402::obj::position_actual, 0,
        [this, i, out, until, poll, drive, last, done](const Status& st, std::uint64_t v) {
          if (!st) return done(st);
          auto& r = (*out)[i];
          r.position = std::int32_t(std::uint32_t(v));
          if (r.position == last) return done(st);
          if (ctx_.clock().now() >= until)
            return done(Status::failure("moving", drive + " was still moving (position " +
                                                      std::to_string(r.position) + ")"));
          wait_standstill(i, out, until, poll, drive, done);
        });
  });
}

void AxisGroup::refresh_positions(DoneHandler done) {
  if (!master_)
    return done(Status::failure("refused", "the bus " + settings_.uri + " is not open"));
  std::vector<Step> all;
  for (std::size_t i = 0; i < drives_.size(); ++i)
    all.push_back([this, i](DoneHandler d) {
      drives_[i]->read_position([this, i, d](const Status& s, std::int32_t p) {
        if (s && drives_[i]->csp_active()) drives_[i]->set_target(p);
        d(s);
      });
    });
  canopen::run_parallel(std::move(all), std::move(done));
}

Step AxisGroup::boot_step(std::size_t i) {
  return [this, i](DoneHandler d) {
    const auto node = axes_[i].node;
    auto* sim = simulated(i);
    if (sim && !sim->powered()) {
      master_->wait_boot(node, std::move(d), settings_.boot_timeout);
      sim->power_on();
    } else {
      // A node that is already up is reset, so it starts from its defaults and out of any fault.
      master_->reset_node(node, std::move(d), settings_.boot_timeout);
    }
  };
}

Step AxisGroup::parameter_step(std::size_t i) {
  return [this, i](DoneHandler d) {
    const auto& a = axes_[i];
    struct Write {
      std::uint16_t index;
      std::uint8_t sub;
      std::uint64_t value;
      const char* what;
    };
    const Write writes[] = {
        {cia402::obj::software_position_limit, 1, std::uint32_t(a.min_position), "software position limit (min)"},
        {cia402::obj::software_position_limit, 2, std::uint32_t(a.max_position), "software position limit (max)"},
        {cia402::obj::max_profile_velocity, 0, a.max_velocity, "max profile velocity"},
        {cia402::obj::profile_acceleration, 0, a.acceleration, "profile acceleration"},
        {cia402::obj::profile_deceleration, 0, a.acceleration, "profile deceleration"},
        {cia402::obj::quick_stop_deceleration, 0, a.quick_stop_deceleration, "quick stop deceleration"},
        {cia402::obj::following_error_window, 0, a.following_error_window, "following error window"},
    };
    std::vector<Step> steps;
    for (const auto& w : writes)
      steps.push_back([this, w, name = a.name, node = a.node](DoneHandler done) {
        master_->sdo_write(node, w.index, w.sub, w.value, 4, [w, name, done](const Status& s) {
          if (s) return done(s);
          done(Status::failure(s.code, "drive " + name + ": setting the " + w.what + " to " +
                                           std::to_string(std::int64_t(std::int32_t(w.value))) + ": " + s.message,
                               s.abort_code));
        });
      });
    canopen::run_steps(std::move(steps), std::move(d));
  };
}

Step AxisGroup::mode_step(std::size_t i, cia402::Mode mode) {
  return [this, i, mode](DoneHandler d) {
    if (mode == cia402::Mode::cyclic_sync_position) drives_[i]->start_csp(std::move(d));
    else drives_[i]->set_mode(mode, std::move(d));
  };
}

void AxisGroup::bring_up(cia402::Mode mode, DoneHandler done) {
  try {
    open_bus();
  } catch (const std::exception& e) {
    return done(Status::failure("bus", e.what()));
  }
  // Nothing is sent before the bus is open: a socketcand session still connecting, or
  // reconnecting after a drop, would lose the NMT reset and the bring-up would wait in vain.
  reporting_ = false;
  master_->when_bus_open(
      [this, mode, done = std::move(done)](const Status& s) mutable {
        if (!s) return done(s);
        start_cyclic();
        bring_up_axes(mode, std::move(done));
      },
      settings_.boot_timeout);
}

void AxisGroup::bring_up_axes(cia402::Mode mode, DoneHandler done) {
  std::vector<Step> all;
  for (std::size_t i = 0; i < axes_.size(); ++i) {
    std::vector<Step> steps;
    steps.push_back(boot_step(i));
    steps.push_back([this, i](DoneHandler d) { drives_[i]->configure(std::move(d)); });
    steps.push_back(parameter_step(i));
    steps.push_back([this, i](DoneHandler d) { drives_[i]->fault_reset(std::move(d)); });
    steps.push_back([this, i](DoneHandler d) { drives_[i]->enable(std::move(d)); });
    steps.push_back(mode_step(i, mode));
    all.push_back([steps = std::move(steps)](DoneHandler d) mutable { canopen::run_steps(std::move(steps), std::move(d)); });
  }
  // Faults are reported from the end of a successful bring-up on (before it, a fault fails the
  // bring-up itself, and reports of the fault that the reset clears are stale). An axis that
  // failed after its own bring-up finished is caught here.
  reporting_ = false;
  canopen::run_parallel(std::move(all), [this, done = std::move(done)](const Status& s) {
    if (!s) return done(s);
    for (auto& d : drives_) {
      const auto st = d->state();
      if (st == cia402::State::fault || st == cia402::State::fault_reaction_active || d->heartbeat_lost())
        return done(Status::failure(d->heartbeat_lost() ? "heartbeat_lost" : "fault",
                                    "drive " + d->name() + " (node " + std::to_string(d->node()) +
                                        ") failed right after enabling: " + cia402::to_string(st)));
    }
    for (auto& d : drives_) {
      const std::string drive =
          "drive " + d->name() + " (node " + std::to_string(d->node()) + "): ";
      if (!d->feedback_fallback().empty()) ctx_.logger().warn(drive + d->feedback_fallback());
      ctx_.logger().info(drive + "feedback " + d->feedback_plan());
    }
    reporting_ = true;
    done(s);
  });
}

void AxisGroup::enable(cia402::Mode mode, DoneHandler done) {
  if (!master_) return done(Status::failure("refused", "the bus " + settings_.uri + " is not open"));
  std::vector<Step> all;
  for (std::size_t i = 0; i < axes_.size(); ++i) {
    std::vector<Step> steps;
    steps.push_back([this, i](DoneHandler d) { drives_[i]->enable(std::move(d)); });
    steps.push_back(mode_step(i, mode));
    all.push_back([steps = std::move(steps)](DoneHandler d) mutable { canopen::run_steps(std::move(steps), std::move(d)); });
  }
  canopen::run_parallel(std::move(all), std::move(done));
}

void AxisGroup::quick_stop(DoneHandler done) { stop_all(&canopen::Cia402Drive::quick_stop, std::move(done)); }

void AxisGroup::disable(DoneHandler done) { stop_all(&canopen::Cia402Drive::disable, std::move(done)); }

void AxisGroup::stop_all(void (canopen::Cia402Drive::*stop)(DoneHandler), DoneHandler done) {
  if (!master_) return done(Status::success());
  std::vector<Step> all;
  for (auto& d : drives_) {
    d->stop_csp();
    all.push_back([drive = d.get(), stop](DoneHandler h) { (drive->*stop)(std::move(h)); });
  }
  canopen::run_parallel(std::move(all), std::move(done));
}

}  // namespace cellvisor::axes
