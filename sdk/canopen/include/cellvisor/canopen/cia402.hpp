// CiA 402 drive profile on the wire: the power state machine as seen in the statusword, the
// controlword commands, modes of operation and the object indices.
#pragma once

#include <cstdint>

namespace cellvisor::canopen::cia402 {

enum class State {
  not_ready_to_switch_on,
  switch_on_disabled,
  ready_to_switch_on,
  switched_on,
  operation_enabled,
  quick_stop_active,
  fault_reaction_active,
  fault,
};
const char* to_string(State s);

// Decodes bits 0-3, 5 and 6 of 0x6041 with the masks of CiA 402.
State decode_statusword(std::uint16_t sw);
// The state bits a drive in state s reports (bit 4 "voltage enabled" and bit 5 as a drive sets them).
std::uint16_t statusword_bits(State s);

namespace sw {
inline constexpr std::uint16_t voltage_enabled = 1u << 4;
inline constexpr std::uint16_t warning = 1u << 7;
inline constexpr std::uint16_t remote = 1u << 9;
inline constexpr std::uint16_t target_reached = 1u << 10;
inline constexpr std::uint16_t internal_limit = 1u << 11;
inline constexpr std::uint16_t setpoint_acknowledge = 1u << 12;  // PP; "follows command" in CSP
inline constexpr std::uint16_t following_error = 1u << 13;
}  // namespace sw

namespace cw {
inline constexpr std::uint16_t shutdown = 0x06;
inline constexpr std::uint16_t switch_on = 0x07;
inline constexpr std::uint16_t enable_operation = 0x0F;
inline constexpr std::uint16_t disable_voltage = 0x00;
inline constexpr std::uint16_t quick_stop = 0x02;
inline constexpr std::uint16_t fault_reset = 0x80;
inline constexpr std::uint16_t new_setpoint = 1u << 4;
inline constexpr std::uint16_t change_immediately = 1u << 5;
inline constexpr std::uint16_t relative = 1u << 6;
inline constexpr std::uint16_t halt = 1u << 8;
}  // namespace cw

// The command a controlword carries, decoded as a drive does (CiA 402 table of device control).
enum class Command { disable_voltage, quick_stop, shutdown, switch_on, enable_operation, fault_reset, none };
Command decode_controlword(std::uint16_t cw, std::uint16_t previous);

enum class Mode : std::int8_t {
  none = 0,
  profile_position = 1,
  profile_velocity = 3,
  homing = 6,
  cyclic_sync_position = 8,
  cyclic_sync_velocity = 9,
  cyclic_sync_torque = 10,
};
const char* to_string(Mode m);

namespace obj {
inline constexpr std::uint16_t error_code = 0x603F;
inline constexpr std::uint16_t controlword = 0x6040;
inline constexpr std::uint16_t statusword = 0x6041;
inline constexpr std::uint16_t quick_stop_option = 0x605A;
inline constexpr std::uint16_t modes_of_operation = 0x6060;
inline constexpr std::uint16_t modes_display = 0x6061;
inline constexpr std::uint16_t position_demand = 0x6062;
inline constexpr std::uint16_t position_actual = 0x6064;
inline constexpr std::uint16_t following_error_window = 0x6065;
inline constexpr std::uint16_t position_window = 0x6067;
inline constexpr std::uint16_t velocity_actual = 0x606C;
inline constexpr std::uint16_t target_position = 0x607A;
inline constexpr std::uint16_t software_position_limit = 0x607D;  // sub 1 min, sub 2 max
inline constexpr std::uint16_t max_profile_velocity = 0x607F;
inline constexpr std::uint16_t profile_velocity = 0x6081;
inline constexpr std::uint16_t profile_acceleration = 0x6083;
inline constexpr std::uint16_t profile_deceleration = 0x6084;
inline constexpr std::uint16_t quick_stop_deceleration = 0x6085;
inline constexpr std::uint16_t following_error_actual = 0x60F4;
inline constexpr std::uint16_t supported_modes = 0x6502;
}  // namespace obj

}  // namespace cellvisor::canopen::cia402
