#include <cellvisor/canopen/cia402.hpp>

namespace cellvisor::canopen::cia402 {

const char* to_string(State s) {
  switch (s) {
    case State::not_ready_to_switch_on: return "not ready to switch on";
    case State::switch_on_disabled: return "switch on disabled";
    case State::ready_to_switch_on: return "ready to switch on";
    case State::switched_on: return "switched on";
    case State::operation_enabled: return "operation enabled";
    case State::quick_stop_active: return "quick stop active";
    case State::fault_reaction_active: return "fault reaction active";
    case State::fault: return "fault";
  }
  return "unknown";
}

State decode_statusword(std::uint16_t sw) {
  if ((sw & 0x4F) == 0x00) return State::not_ready_to_switch_on;
  if ((sw & 0x4F) == 0x40) return State::switch_on_disabled;
  if ((sw & 0x6F) == 0x21) return State::ready_to_switch_on;
  if ((sw & 0x6F) == 0x23) return State::switched_on;
  if ((sw & 0x6F) == 0x27) return State::operation_enabled;
  if ((sw & 0x6F) == 0x07) return State::quick_stop_active;
  if ((sw & 0x4F) == 0x0F) return State::fault_reaction_active;
  if ((sw & 0x4F) == 0x08) return State::fault;
  // Combinations CiA 402 leaves undefined; a drive reporting one is treated as not ready.
  return State::not_ready_to_switch_on;
}

std::uint16_t statusword_bits(State s) {
  switch (s) {
    case State::not_ready_to_switch_on: return 0x00;
    case State::switch_on_disabled: return 0x40;
    case State::ready_to_switch_on: return 0x21 | sw::voltage_enabled;
    case State::switched_on: return 0x23 | sw::voltage_enabled;
    case State::operation_enabled: return 0x27 | sw::voltage_enabled;
    case State::quick_stop_active: return 0x07 | sw::voltage_enabled;
    case State::fault_reaction_active: return 0x0F | sw::voltage_enabled;
    case State::fault: return 0x08;
  }
  return 0;
}

Command decode_controlword(std::uint16_t cw, std::uint16_t previous) {
  if ((cw & 0x80) && !(previous & 0x80)) return Command::fault_reset;
  if (cw & 0x80) return Command::none;  // held high: no new edge
  if ((cw & 0x02) == 0) return Command::disable_voltage;
  if ((cw & 0x06) == 0x02) return Command::quick_stop;
  if ((cw & 0x0F) == 0x0F) return Command::enable_operation;
  if ((cw & 0x0F) == 0x07) return Command::switch_on;
  if ((cw & 0x07) == 0x06) return Command::shutdown;
  return Command::none;
}

const char* to_string(Mode m) {
  switch (m) {
    case Mode::none: return "no mode";
    case Mode::profile_position: return "profile position";
    case Mode::profile_velocity: return "profile velocity";
    case Mode::homing: return "homing";
    case Mode::cyclic_sync_position: return "cyclic synchronous position";
    case Mode::cyclic_sync_velocity: return "cyclic synchronous velocity";
    case Mode::cyclic_sync_torque: return "cyclic synchronous torque";
  }
  return "unknown mode";
}

}  // namespace cellvisor::canopen::cia402
