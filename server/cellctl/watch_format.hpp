// One readable line per event notification, as `cellctl watch` prints them.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

namespace cellvisor::cellctl {

// The params of an `event` notification; empty for events not worth a line.
std::string event_line(const nlohmann::json& event);

}  // namespace cellvisor::cellctl
