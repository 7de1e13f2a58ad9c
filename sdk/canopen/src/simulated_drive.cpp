#include <cellvisor/canopen/pdo.hpp>
#include <cellvisor/canopen/simulated_drive.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <optional>

namespace cellvisor::canopen {

using cia402::Command;
using cia402::Mode;
using cia402::State;
namespace obj = cia402::obj;

namespace {
constexpr std::uint8_t reg_generic = 0x01;
constexpr std::uint8_t reg_current = 0x02;
constexpr std::uint8_t reg_communication = 0x10;
constexpr std::uint8_t reg_profile = 0x20;
}  // namespace

struct SimulatedDrive::Impl : std::enable_shared_from_this<SimulatedDrive::Impl> {
  Impl(can::Bus& b, Clock& c, boost::asio::any_io_executor e, SimulatedDriveOptions o)
      : bus(b), clock(c), ex(e), opt(std::move(o)), sdo(od), ticker(c, e), heartbeat_timer(c, e),
        consumer_timer(c, e),
        tpdo_timers{Timer(c, e), Timer(c, e), Timer(c, e), Timer(c, e)},
        inhibit_timers{Timer(c, e), Timer(c, e), Timer(c, e), Timer(c, e)} {
    actual = demand = opt.initial_position;
  }

  can::Bus& bus;
  Clock& clock;
  boost::asio::any_io_executor ex;
  SimulatedDriveOptions opt;
  ObjectDictionary od;
  SdoServer sdo;

  bool powered = false;
  NmtState nmt = NmtState::boot_up;

  State state = State::switch_on_disabled;
  Mode mode = Mode::none;
  std::uint16_t previous_cw = 0;
  bool setpoint_ack = false;
  bool target_reached = true;
  bool internal_limit = false;
  bool following_error_flag = false;
  bool warning = false;
  bool halted = false;
  bool moving = false;  // PP profile under way

  double demand = 0, actual = 0, profile_v = 0, actual_v = 0;
  double target = 0;
  double csp_target = 0;

  bool heartbeat_silent = false;
  bool refuse_enable = false;
  bool consumer_started = false;
  bool consumer_lost = false;

  std::array<std::optional<std::vector<std::uint8_t>>, 4> pending_rpdo;
  std::array<std::vector<std::uint8_t>, 4> last_tpdo;
  std::array<std::optional<TimePoint>, 4> last_tpdo_time;
  std::array<std::uint64_t, 4> tpdo_sync_counter{};

  std::uint64_t syncs = 0;
  std::uint64_t rpdos = 0;
  std::uint64_t missed = 0;
  std::vector<TimePoint> sync_times;

  Timer ticker;
  Timer heartbeat_timer;
  Timer consumer_timer;
  std::array<Timer, 4> tpdo_timers;
  std::array<Timer, 4> inhibit_timers;

  void put(std::uint16_t index, std::uint64_t raw) { od.set(index, 0, raw); }
  int tpdo_count() const { return std::clamp(opt.tpdo_count, 0, 4); }

  // ---------- object dictionary ----------
  void build_communication() {
    od.remove_range(0x1000, 0x1FFF);
    od.add(0x1000, 0, "device type", DataType::u32, Access::ro, 0x00020192);
    od.add(0x1001, 0, "error register", DataType::u8, Access::ro, 0);
    od.add(0x1005, 0, "COB-ID SYNC", DataType::u32, Access::rw, cob::sync);
    od.add(0x1006, 0, "communication cycle period", DataType::u32, Access::rw, 0);
    od.add_string(0x1008, 0, "manufacturer device name", Access::const_, opt.device_name);
    od.add_string(0x1009, 0, "manufacturer hardware version", Access::const_, "sim-1");
    od.add_string(0x100A, 0, "manufacturer software version", Access::const_, "cellvisor 0.1");
    od.add(0x1014, 0, "COB-ID EMCY", DataType::u32, Access::ro, cob::emcy(opt.node));
    od.add(0x1016, 0, "consumer heartbeat time", DataType::u8, Access::ro, 1);
    od.add(0x1016, 1, "consumer heartbeat time 1", DataType::u32, Access::rw, 0).changed = [this] {
      restart_consumer();
    };
    od.add(0x1017, 0, "producer heartbeat time", DataType::u16, Access::rw, opt.heartbeat_ms).changed = [this] {
      restart_producer();
    };
    od.add(0x1018, 0, "identity object", DataType::u8, Access::ro, 4);
    od.add(0x1018, 1, "vendor-ID", DataType::u32, Access::ro, opt.vendor_id);
    od.add(0x1018, 2, "product code", DataType::u32, Access::ro, opt.product_code);
    od.add(0x1018, 3, "revision number", DataType::u32, Access::ro, opt.revision);
    od.add(0x1018, 4, "serial number", DataType::u32, Access::ro, opt.serial ? opt.serial : opt.node);
    for (int n = 0; n < 4; ++n) {
      add_pdo(false, n, n == 0 ? PdoMapping{{{obj::controlword, 0, 16}}} : PdoMapping{});
      // A reduced drive has only the first tpdo_count TPDOs: the others' objects do not exist.
      if (n < tpdo_count()) add_pdo(true, n, n == 0 ? PdoMapping{{{obj::statusword, 0, 16}}} : PdoMapping{});
    }
  }

  void add_pdo(bool transmit, int n, const PdoMapping& mapping) {
    const std::uint16_t comm = std::uint16_t((transmit ? 0x1800 : 0x1400) + n);
    const std::uint16_t map = std::uint16_t((transmit ? 0x1A00 : 0x1600) + n);
    const std::uint32_t id = transmit ? cob::tpdo(n + 1, opt.node) : cob::rpdo(n + 1, opt.node);
    od.add(comm, 0, "highest sub-index", DataType::u8, Access::ro, transmit ? 5 : 2);
    auto& cob_id = od.add(comm, 1, "COB-ID", DataType::u32, Access::rw, n == 0 ? id : (id | pdo_disabled));
    cob_id.validate = [this, comm](std::span<const std::uint8_t> d) -> std::uint32_t {
      const auto next = std::uint32_t(from_le(d));
      const auto now = std::uint32_t(od.get(comm, 1));
      // A valid PDO keeps its identifier: change it only while disabled, as CiA 301 asks.
      if (!(now & pdo_disabled) && !(next & pdo_disabled) && (next & 0x7FF) != (now & 0x7FF))
        return abort_code::invalid_value;
      if (next & 0x20000000u) return abort_code::invalid_value;  // 29-bit ids not supported
      return 0;
    };
    cob_id.changed = [this, transmit, n] {
      if (transmit) restart_event_timer(n);
    };
    auto& type = od.add(comm, 2, "transmission type", DataType::u8, Access::rw, transmission::event_profile);
    type.validate = [](std::span<const std::uint8_t> d) -> std::uint32_t {
      return (d[0] > 240 && d[0] < 254) ? abort_code::invalid_value : 0;
    };
    if (transmit) {
      od.add(comm, 3, "inhibit time", DataType::u16, Access::rw, 0);
      od.add(comm, 5, "event timer", DataType::u16, Access::rw, 0).changed = [this, n] { restart_event_timer(n); };
    }
    auto& count = od.add(map, 0, "number of mapped objects", DataType::u8, Access::rw, mapping.entries.size());
    count.validate = [this, comm, map, transmit](std::span<const std::uint8_t> d) -> std::uint32_t {
      if (!(od.get(comm, 1) & pdo_disabled)) return abort_code::unsupported_access;
      if (d[0] > 8) return abort_code::invalid_value;
      unsigned bits = 0;
      for (std::uint8_t i = 1; i <= d[0]; ++i) {
        const auto e = PdoEntry::decode(std::uint32_t(od.get(map, i)));
        if (auto code = check_mappable(e, transmit)) return code;
        bits += e.bits;
      }
      return bits > 64 ? abort_code::pdo_too_long : 0;
    };
    for (std::uint8_t i = 1; i <= 8; ++i) {
      const std::uint64_t v = i <= mapping.entries.size() ? mapping.entries[i - 1].encode() : 0;
      auto& entry = od.add(map, i, "mapped object " + std::to_string(i), DataType::u32, Access::rw, v);
      entry.validate = [this, comm, map, transmit](std::span<const std::uint8_t> d) -> std::uint32_t {
        if (!(od.get(comm, 1) & pdo_disabled) || od.get(map, 0) != 0) return abort_code::unsupported_access;
        return check_mappable(PdoEntry::decode(std::uint32_t(from_le(d))), transmit);
      };
    }
  }

  std::uint32_t check_mappable(const PdoEntry& e, bool transmit) const {
    const auto* o = od.find(e.index, e.sub);
    if (!o) return od.has_index(e.index) ? abort_code::no_subindex : abort_code::no_object;
    if (!o->pdo_mappable || size_of(o->type) * 8 != e.bits) return abort_code::not_mappable;
    if (transmit && o->access == Access::wo) return abort_code::not_mappable;
    if (!transmit && (o->access == Access::ro || o->access == Access::const_)) return abort_code::not_mappable;
    return 0;
  }

  void build_device() {
    od.remove_range(0x6000, 0x6FFF);
    od.add(obj::error_code, 0, "error code", DataType::u16, Access::ro, 0);
    od.add(obj::controlword, 0, "controlword", DataType::u16, Access::rw, 0, true).changed = [this] {
      on_controlword();
    };
    od.add(obj::statusword, 0, "statusword", DataType::u16, Access::ro, 0, true);
    od.add(obj::quick_stop_option, 0, "quick stop option code", DataType::i16, Access::rw, 2);
    auto& m = od.add(obj::modes_of_operation, 0, "modes of operation", DataType::i8, Access::rw, 0, true);
    m.validate = [](std::span<const std::uint8_t> d) -> std::uint32_t {
      const auto v = std::int8_t(d[0]);
      return (v == 0 || v == 1 || v == 8) ? 0 : abort_code::invalid_value;
    };
    m.changed = [this] { on_mode(); };
    od.add(obj::modes_display, 0, "modes of operation display", DataType::i8, Access::ro, 0, true);
    od.add(obj::position_demand, 0, "position demand value", DataType::i32, Access::ro, 0, true);
    od.add(obj::position_actual, 0, "position actual value", DataType::i32, Access::ro, 0, true);
    od.add(obj::following_error_window, 0, "following error window", DataType::u32, Access::rw,
           opt.following_error_window);
    od.add(obj::position_window, 0, "position window", DataType::u32, Access::rw, 10);
    od.add(obj::velocity_actual, 0, "velocity actual value", DataType::i32, Access::ro, 0, true);
    od.add(obj::target_position, 0, "target position", DataType::i32, Access::rw, 0, true);
    od.add(obj::software_position_limit, 0, "software position limit", DataType::u8, Access::ro, 2);
    od.add(obj::software_position_limit, 1, "min position limit", DataType::i32, Access::rw,
           std::uint32_t(opt.min_position));
    od.add(obj::software_position_limit, 2, "max position limit", DataType::i32, Access::rw,
           std::uint32_t(opt.max_position));
    od.add(obj::max_profile_velocity, 0, "max profile velocity", DataType::u32, Access::rw, opt.max_velocity);
    auto& pv = od.add(obj::profile_velocity, 0, "profile velocity", DataType::u32, Access::rw,
                      opt.max_velocity / 2, true);
    pv.validate = [this](std::span<const std::uint8_t> d) -> std::uint32_t {
      return from_le(d) > od.get(obj::max_profile_velocity, 0) ? abort_code::value_too_high : 0;
    };
    for (auto [index, name] : {std::pair{obj::profile_acceleration, "profile acceleration"},
                               std::pair{obj::profile_deceleration, "profile deceleration"},
                               std::pair{obj::quick_stop_deceleration, "quick stop deceleration"}}) {
      od.add(index, 0, name, DataType::u32, Access::rw, index == obj::quick_stop_deceleration ? opt.acceleration * 2
                                                                                               : opt.acceleration)
          .min = 1;
    }
    od.add(obj::following_error_actual, 0, "following error actual value", DataType::i32, Access::ro, 0, true);
    od.add(obj::supported_modes, 0, "supported drive modes", DataType::u32, Access::ro, 0x81);
    for (auto index : {obj::statusword, obj::position_actual, obj::velocity_actual, obj::following_error_actual,
                       obj::position_demand, obj::modes_display})
      od.find(index, 0)->refresh = [this] { mirror(); };
  }

  // ---------- lifecycle ----------
  void boot(bool device_part) {
    sdo.reset();
    if (device_part) {
      build_device();
      state = State::switch_on_disabled;
      mode = Mode::none;
      previous_cw = 0;
      setpoint_ack = following_error_flag = internal_limit = halted = moving = false;
      target_reached = true;
      demand = target = csp_target = actual;
      profile_v = actual_v = 0;
      ticker.cancel();
    }
    build_communication();
    for (const auto& r : opt.refused_writes)
      if (auto* o = od.find(r.index, r.sub))
        o->validate = [code = r.abort_code](std::span<const std::uint8_t>) -> std::uint32_t { return code; };
    consumer_timer.cancel();
    consumer_started = consumer_lost = false;
    for (auto& t : tpdo_timers) t.cancel();
    for (auto& t : inhibit_timers) t.cancel();
    for (auto& p : pending_rpdo) p.reset();
    for (auto& l : last_tpdo) l.clear();
    for (auto& l : last_tpdo_time) l.reset();
    nmt = NmtState::preoperational;
    mirror();
    bus.send(heartbeat_frame(opt.node, NmtState::boot_up));
    restart_producer();
  }

  void power_on() {
    if (powered) return;
    powered = true;
    boot(true);
  }

  void power_off() {
    powered = false;
    ticker.cancel();
    heartbeat_timer.cancel();
    consumer_timer.cancel();
    for (auto& t : tpdo_timers) t.cancel();
    for (auto& t : inhibit_timers) t.cancel();
  }

  // ---------- receive ----------
  void receive(const can::Frame& f) {
    if (!powered || f.extended || f.error || f.rtr) return;
    if (f.id == cob::nmt) {
      if (auto m = decode_nmt(f); m && (m->node == 0 || m->node == opt.node)) on_nmt(m->command);
      return;
    }
    if (nmt == NmtState::stopped) {
      observe_heartbeat(f);
      return;
    }
    if (f.id == (od.get(0x1005, 0) & 0x7FF)) {
      if (nmt == NmtState::operational) on_sync();
      return;
    }
    if (f.id == cob::sdo_rx(opt.node)) {
      if (auto r = sdo.handle(std::span<const std::uint8_t>(f.data.data(), f.len)))
        bus.send(sdo_frame(cob::sdo_tx(opt.node), *r));
      after_change();
      return;
    }
    if (observe_heartbeat(f)) return;
    if (nmt != NmtState::operational) return;
    for (int n = 0; n < 4; ++n) {
      const auto id = std::uint32_t(od.get(std::uint16_t(0x1400 + n), 1));
      if ((id & pdo_disabled) || (id & 0x7FF) != f.id) continue;
      ++rpdos;
      std::vector<std::uint8_t> data(f.data.begin(), f.data.begin() + f.len);
      if (od.get(std::uint16_t(0x1400 + n), 2) <= 240) pending_rpdo[std::size_t(n)] = std::move(data);
      else apply_rpdo(n, data);
      after_change();
      return;
    }
  }

  bool observe_heartbeat(const can::Frame& f) {
    if (classify(f).kind != FrameKind::heartbeat) return false;
    const auto entry = std::uint32_t(od.get(0x1016, 1));
    const NodeId watched = NodeId((entry >> 16) & 0x7F);
    const auto ms = std::uint16_t(entry & 0xFFFF);
    if (watched == 0 || ms == 0 || f.id != cob::heartbeat(watched)) return true;
    consumer_started = true;
    consumer_lost = false;
    consumer_timer.start_after(std::chrono::milliseconds(ms), [this] { on_master_lost(); });
    return true;
  }

  void on_nmt(NmtCommand c) {
    switch (c) {
      case NmtCommand::start:
        nmt = NmtState::operational;
        for (int n = 0; n < 4; ++n) restart_event_timer(n);
        check_event_tpdos();
        break;
      case NmtCommand::stop:
        nmt = NmtState::stopped;
        sdo.reset();
        break;
      case NmtCommand::enter_preoperational: nmt = NmtState::preoperational; break;
      case NmtCommand::reset_node: boot(true); break;
      case NmtCommand::reset_communication: boot(false); break;
    }
  }

  void apply_rpdo(int n, const std::vector<std::uint8_t>& data) {
    PdoMapping m = mapping(false, n);
    if (data.size() < m.bytes()) {
      emergency(0x8210, reg_communication);
      return;
    }
    const auto values = m.unpack(data);
    for (std::size_t i = 0; i < values.size(); ++i) {
      const auto& e = m.entries[i];
      // Through the dictionary, so a mapped controlword acts as one written by SDO.
      od.write(e.index, e.sub, le_bytes(values[i], e.bits / 8u));
    }
  }

  PdoMapping mapping(bool transmit, int n) const {
    const std::uint16_t map = std::uint16_t((transmit ? 0x1A00 : 0x1600) + n);
    PdoMapping m;
    const auto count = od.get(map, 0);
    for (std::uint8_t i = 1; i <= count; ++i) m.entries.push_back(PdoEntry::decode(std::uint32_t(od.get(map, i))));
    return m;
  }

  void on_sync() {
    ++syncs;
    if (opt.record_sync) sync_times.push_back(clock.now());
    if (state == State::operation_enabled && mode == Mode::cyclic_sync_position && !pending_rpdo[0] &&
        !(od.get(0x1400, 1) & pdo_disabled) && od.get(0x1400, 2) <= 240)
      ++missed;
    for (int n = 0; n < 4; ++n)
      if (pending_rpdo[std::size_t(n)]) {
        auto data = std::move(*pending_rpdo[std::size_t(n)]);
        pending_rpdo[std::size_t(n)].reset();
        apply_rpdo(n, data);
      }
    if (state == State::operation_enabled && mode == Mode::cyclic_sync_position) {
      csp_target = clamp_target(double(od.get_signed(obj::target_position, 0)));
      demand = csp_target;
    }
    mirror();
    for (int n = 0; n < tpdo_count(); ++n) {
      const auto id = std::uint32_t(od.get(std::uint16_t(0x1800 + n), 1));
      const auto type = od.get(std::uint16_t(0x1800 + n), 2);
      if ((id & pdo_disabled) || type > 240) continue;
      auto& counter = tpdo_sync_counter[std::size_t(n)];
      ++counter;
      if (type == 0) {
        auto bytes = pack_tpdo(n);
        if (bytes != last_tpdo[std::size_t(n)]) send_tpdo(n, std::move(bytes));
      } else if (counter >= type) {
        counter = 0;
        send_tpdo(n, pack_tpdo(n));
      }
    }
  }

  // ---------- CiA 402 ----------
  void on_controlword() {
    const auto cw = std::uint16_t(od.get(obj::controlword, 0));
    const Command cmd = cia402::decode_controlword(cw, previous_cw);
    const State before = state;
    switch (state) {
      case State::not_ready_to_switch_on: break;
      case State::switch_on_disabled:
        if (cmd == Command::shutdown) state = State::ready_to_switch_on;
        break;
      case State::ready_to_switch_on:
        if (cmd == Command::switch_on) state = State::switched_on;
        else if (cmd == Command::enable_operation) enable_from(State::ready_to_switch_on);
        else if (cmd == Command::disable_voltage || cmd == Command::quick_stop) state = State::switch_on_disabled;
        break;
      case State::switched_on:
        if (cmd == Command::enable_operation) enable_from(State::switched_on);
        else if (cmd == Command::shutdown) state = State::ready_to_switch_on;
        else if (cmd == Command::disable_voltage || cmd == Command::quick_stop) state = State::switch_on_disabled;
        break;
      case State::operation_enabled:
        if (cmd == Command::switch_on) stop_motion(State::switched_on);
        else if (cmd == Command::shutdown) stop_motion(State::ready_to_switch_on);
        else if (cmd == Command::disable_voltage) stop_motion(State::switch_on_disabled);
        else if (cmd == Command::quick_stop) begin_ramp(State::quick_stop_active);
        break;
      case State::quick_stop_active:
        if (cmd == Command::disable_voltage) stop_motion(State::switch_on_disabled);
        break;
      case State::fault_reaction_active: break;
      case State::fault:
        if (cmd == Command::fault_reset) clear_fault();
        break;
    }
    if (state == State::operation_enabled) {
      halted = cw & cia402::cw::halt;
      if (mode == Mode::profile_position) {
        const bool edge = (cw & cia402::cw::new_setpoint) && !(previous_cw & cia402::cw::new_setpoint);
        if (edge && before == State::operation_enabled) accept_setpoint(cw);
        if (!(cw & cia402::cw::new_setpoint)) setpoint_ack = false;
      }
    }
    previous_cw = cw;
    if (state == State::operation_enabled || state == State::quick_stop_active) start_ticker();
    mirror();
  }

  void enable_from(State from) {
    if (refuse_enable) {
      state = State::switched_on;
      warning = true;
      return;
    }
    (void)from;
    state = State::operation_enabled;
    warning = false;
    // Start from where the axis is: never jump to a set-point left from before.
    demand = target = csp_target = actual;
    put(obj::target_position, std::uint32_t(std::int32_t(std::lround(actual))));
    profile_v = 0;
    moving = false;
    target_reached = true;
  }

  // Brakes from the axis's own speed, whatever the mode was commanding.
  void begin_ramp(State next) {
    state = next;
    profile_v = actual_v;
    demand = actual;
    moving = false;
  }

  void stop_motion(State next) {
    state = next;
    demand = actual;
    profile_v = actual_v = 0;
    moving = false;
  }

  void accept_setpoint(std::uint16_t cw) {
    double t = double(od.get_signed(obj::target_position, 0));
    if (cw & cia402::cw::relative) t += demand;
    target = clamp_target(t);
    setpoint_ack = true;
    moving = true;
    target_reached = false;
  }

  double clamp_target(double t) {
    const double lo = double(od.get_signed(obj::software_position_limit, 1));
    const double hi = double(od.get_signed(obj::software_position_limit, 2));
    internal_limit = false;
    if (lo < hi) {
      if (t < lo) { t = lo; internal_limit = true; }
      if (t > hi) { t = hi; internal_limit = true; }
    }
    return t;
  }

  void on_mode() {
    mode = Mode(std::int8_t(od.get(obj::modes_of_operation, 0)));
    demand = target = csp_target = actual;
    put(obj::target_position, std::uint32_t(std::int32_t(std::lround(actual))));
    profile_v = 0;
    moving = false;
    setpoint_ack = false;
    mirror();
  }

  void clear_fault() {
    state = State::switch_on_disabled;
    following_error_flag = false;
    put(obj::error_code, 0);
    put(0x1001, 0);
    bus.send(emcy_frame(opt.node, Emergency{0x0000, 0, {}}));
  }

  void emergency(std::uint16_t code, std::uint8_t reg) {
    const auto r = std::uint8_t(od.get(0x1001, 0) | reg | reg_generic);
    put(0x1001, r);
    if (code != 0) put(obj::error_code, code);
    if (nmt != NmtState::stopped) bus.send(emcy_frame(opt.node, Emergency{code, r, {}}));
  }

  void fault(std::uint16_t code, std::uint8_t reg, bool ramp) {
    emergency(code, reg);
    if (state == State::fault || state == State::fault_reaction_active) return;
    const bool moving_state = state == State::operation_enabled || state == State::quick_stop_active;
    if (ramp && moving_state) {
      begin_ramp(State::fault_reaction_active);
      start_ticker();
    } else {
      stop_motion(State::fault);
    }
    after_change();
  }

  void on_master_lost() {
    if (consumer_lost) return;
    consumer_lost = true;
    // The master is gone: brake on the quick-stop ramp and hold in fault, never keep moving.
    fault(0x8130, reg_communication, true);
  }

  void start_ticker() {
    if (ticker.pending()) return;
    ticker.start_after(opt.tick, [this] { tick(); });
  }

  void tick() {
    const double dt = to_seconds(opt.tick);
    const double motor_limit = double(od.get(obj::max_profile_velocity, 0)) * 1.25 * dt;
    const double before = actual;
    // The motor follows the previous demand, so the following error is the motion of one period.
    actual += std::clamp(demand - actual, -motor_limit, motor_limit);
    actual_v = (actual - before) / dt;

    if (state == State::operation_enabled) {
      if (mode == Mode::profile_position) profile_step(dt);
    } else if (state == State::quick_stop_active || state == State::fault_reaction_active) {
      const double d = double(od.get(obj::quick_stop_deceleration, 0)) * dt;
      profile_v = profile_v > 0 ? std::max(0.0, profile_v - d) : std::min(0.0, profile_v + d);
      demand += profile_v * dt;
      if (profile_v == 0.0 && std::abs(demand - actual) < 1.0) {
        demand = actual;
        if (state == State::quick_stop_active) state = State::switch_on_disabled;
        else state = State::fault;
      }
    }
    if (state == State::operation_enabled) {
      const double window = double(od.get(obj::following_error_window, 0));
      following_error_flag = std::abs(demand - actual) > window;
      if (following_error_flag) {
        fault(0x8611, reg_profile, true);
      }
    }
    mirror();
    check_event_tpdos();
    const bool active = state == State::operation_enabled || state == State::quick_stop_active ||
                        state == State::fault_reaction_active || actual != demand || actual_v != 0.0;
    if (active && powered) ticker.start_after(opt.tick, [this] { tick(); });
  }

  void profile_step(double dt) {
    if (halted) {
      const double d = double(od.get(obj::profile_deceleration, 0)) * dt;
      profile_v = profile_v > 0 ? std::max(0.0, profile_v - d) : std::min(0.0, profile_v + d);
      demand += profile_v * dt;
      return;
    }
    if (!moving) return;
    const double vmax = std::min<double>(double(od.get(obj::profile_velocity, 0)),
                                         double(od.get(obj::max_profile_velocity, 0)));
    const double acc = double(od.get(obj::profile_acceleration, 0));
    const double dec = double(od.get(obj::profile_deceleration, 0));
    const double dist = target - demand;
    const double dir = dist >= 0 ? 1.0 : -1.0;
    if (std::abs(dist) < 0.5) {
      demand = target;
      profile_v = 0;
      moving = false;
      return;
    }
    // Fastest speed from which the drive can still stop at the target on its deceleration.
    const double reachable = std::sqrt(2.0 * dec * std::abs(dist));
    const double wanted = dir * std::min(vmax, reachable);
    if (std::abs(wanted) > std::abs(profile_v) && wanted * profile_v >= 0)
      profile_v = dir * std::min(std::abs(wanted), std::abs(profile_v) + acc * dt);
    else
      profile_v = wanted;
    if (std::abs(profile_v) < 1.0) profile_v = dir * std::min(1.0 / dt, std::abs(dist) / dt);
    demand += profile_v * dt;
    if ((target - demand) * dir <= 0) {
      demand = target;
      profile_v = 0;
      moving = false;
    }
  }

  std::uint16_t compose_statusword() const {
    std::uint16_t sw = cia402::statusword_bits(state) | cia402::sw::remote;
    if (warning) sw |= cia402::sw::warning;
    if (internal_limit) sw |= cia402::sw::internal_limit;
    if (following_error_flag) sw |= cia402::sw::following_error;
    if (state == State::operation_enabled) {
      if (mode == Mode::profile_position) {
        const double window = double(od.get(obj::position_window, 0));
        const bool reached = halted ? profile_v == 0.0 : (!moving && std::abs(target - actual) <= window);
        if (reached) sw |= cia402::sw::target_reached;
        if (setpoint_ack) sw |= cia402::sw::setpoint_acknowledge;
      } else if (mode == Mode::cyclic_sync_position) {
        sw |= cia402::sw::setpoint_acknowledge;  // drive follows the command value
      }
    }
    return sw;
  }

  void mirror() {
    put(obj::statusword, compose_statusword());
    put(obj::modes_display, std::uint8_t(mode));
    put(obj::position_demand, std::uint32_t(std::int32_t(std::lround(demand))));
    put(obj::position_actual, std::uint32_t(std::int32_t(std::lround(actual))));
    put(obj::velocity_actual, std::uint32_t(std::int32_t(std::lround(actual_v))));
    put(obj::following_error_actual, std::uint32_t(std::int32_t(std::lround(demand - actual))));
  }

  void after_change() {
    mirror();
    check_event_tpdos();
  }

  // ---------- TPDOs ----------
  std::vector<std::uint8_t> pack_tpdo(int n) {
    const PdoMapping m = mapping(true, n);
    std::vector<std::uint64_t> values;
    for (const auto& e : m.entries) values.push_back(od.get(e.index, e.sub));
    return m.pack(values);
  }

  void send_tpdo(int n, std::vector<std::uint8_t> bytes) {
    const auto id = std::uint32_t(od.get(std::uint16_t(0x1800 + n), 1));
    can::Frame f;
    f.id = id & 0x7FF;
    f.len = std::uint8_t(bytes.size());
    std::copy(bytes.begin(), bytes.end(), f.data.begin());
    bus.send(f);
    last_tpdo[std::size_t(n)] = std::move(bytes);
    last_tpdo_time[std::size_t(n)] = clock.now();
  }

  bool event_tpdo(int n) const {
    if (n >= tpdo_count()) return false;
    const auto id = std::uint32_t(od.get(std::uint16_t(0x1800 + n), 1));
    return !(id & pdo_disabled) && od.get(std::uint16_t(0x1800 + n), 2) >= 254;
  }

  void check_event_tpdos() {
    if (nmt != NmtState::operational) return;
    for (int n = 0; n < 4; ++n) {
      if (!event_tpdo(n)) continue;
      auto bytes = pack_tpdo(n);
      if (bytes == last_tpdo[std::size_t(n)] || inhibit_timers[std::size_t(n)].pending()) continue;
      const Duration inhibit = std::chrono::microseconds(100 * od.get(std::uint16_t(0x1800 + n), 3));
      const auto& last = last_tpdo_time[std::size_t(n)];
      if (last && clock.now() < *last + inhibit) {
        inhibit_timers[std::size_t(n)].start_at(*last + inhibit, [this, n] {
          if (nmt == NmtState::operational && event_tpdo(n)) {
            mirror();
            send_tpdo(n, pack_tpdo(n));
            restart_event_timer(n);
          }
        });
        continue;
      }
      send_tpdo(n, std::move(bytes));
      restart_event_timer(n);
    }
  }

  void restart_event_timer(int n) {
    auto& t = tpdo_timers[std::size_t(n)];
    t.cancel();
    if (!powered || !event_tpdo(n)) return;
    const auto ms = od.get(std::uint16_t(0x1800 + n), 5);
    if (ms == 0) return;
    t.start_after(std::chrono::milliseconds(ms), [this, n] {
      if (nmt != NmtState::operational) return;
      mirror();
      send_tpdo(n, pack_tpdo(n));
      restart_event_timer(n);
    });
  }

  // ---------- heartbeat ----------
  void restart_producer() {
    heartbeat_timer.cancel();
    const auto ms = od.get(0x1017, 0);
    if (!powered || ms == 0) return;
    heartbeat_timer.start_after(std::chrono::milliseconds(ms), [this] {
      if (!heartbeat_silent) bus.send(heartbeat_frame(opt.node, nmt));
      restart_producer();
    });
  }

  void restart_consumer() {
    consumer_timer.cancel();
    consumer_started = consumer_lost = false;
  }
};

SimulatedDrive::SimulatedDrive(can::Bus& bus, Clock& clock, boost::asio::any_io_executor ex,
                               SimulatedDriveOptions options) {
  check_node(options.node, "simulated drive node");
  impl_ = std::make_shared<Impl>(bus, clock, std::move(ex), std::move(options));
  impl_->build_device();
  impl_->build_communication();
  impl_->mirror();
  std::weak_ptr<Impl> weak = impl_;
  bus.on_receive([weak](const can::Frame& f) {
    if (auto self = weak.lock()) self->receive(f);
  });
}

SimulatedDrive::~SimulatedDrive() {
  if (impl_) impl_->power_off();
}

void SimulatedDrive::power_on() { impl_->power_on(); }
void SimulatedDrive::power_off() { impl_->power_off(); }
void SimulatedDrive::inject_overcurrent() {
  if (impl_->powered) impl_->fault(0x2310, reg_current, false);
}
void SimulatedDrive::set_heartbeat_silent(bool silent) { impl_->heartbeat_silent = silent; }
void SimulatedDrive::set_refuse_enable(bool refuse) { impl_->refuse_enable = refuse; }
NodeId SimulatedDrive::node() const { return impl_->opt.node; }
bool SimulatedDrive::powered() const { return impl_->powered; }
NmtState SimulatedDrive::nmt_state() const { return impl_->nmt; }
cia402::State SimulatedDrive::state() const { return impl_->state; }
cia402::Mode SimulatedDrive::mode() const { return impl_->mode; }
std::uint16_t SimulatedDrive::statusword() const { return impl_->compose_statusword(); }
std::int32_t SimulatedDrive::position() const { return std::int32_t(std::lround(impl_->actual)); }
std::int32_t SimulatedDrive::demand() const { return std::int32_t(std::lround(impl_->demand)); }
std::int32_t SimulatedDrive::velocity() const { return std::int32_t(std::lround(impl_->actual_v)); }
std::int32_t SimulatedDrive::following_error() const {
  return std::int32_t(std::lround(impl_->demand - impl_->actual));
}
std::uint16_t SimulatedDrive::error_code() const { return std::uint16_t(impl_->od.get(obj::error_code, 0)); }
std::uint64_t SimulatedDrive::sync_count() const { return impl_->syncs; }
std::uint64_t SimulatedDrive::rpdo_count() const { return impl_->rpdos; }
std::uint64_t SimulatedDrive::missed_setpoints() const { return impl_->missed; }
const std::vector<TimePoint>& SimulatedDrive::sync_times() const { return impl_->sync_times; }
ObjectDictionary& SimulatedDrive::dictionary() { return impl_->od; }

}  // namespace cellvisor::canopen
