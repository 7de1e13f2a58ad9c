// The wall-clock stamp of a sample on the bus (builtin_interfaces/Time, as ROS 2 stamps), for
// the cell bus and the line's handovers.
#pragma once

#include <CellBus.h>

#include <chrono>
#include <cstdint>

namespace cellvisor::server::bus {

inline builtin_interfaces::msg::Time wall_now() {
  const auto ns = std::chrono::duration_cast<std::chrono::nanoseconds>(
                      std::chrono::system_clock::now().time_since_epoch())
                      .count();
  builtin_interfaces::msg::Time t;
  t.sec(static_cast<std::int32_t>(ns / 1'000'000'000));
  t.nanosec(static_cast<std::uint32_t>(ns % 1'000'000'000));
  return t;
}

}  // namespace cellvisor::server::bus
