// What cellvisord prints for a person watching a run: one line per step and state change, and
// the summary at the end.
#pragma once

#include <cellvisor/server/supervisor.hpp>
#include <ostream>

namespace cellvisor::server {

// One readable line for an event, or "" for events not worth a line.
std::string progress_line(const Event& e);
void print_summary(std::ostream& out, const Supervisor& sup, packml::State ended);

}  // namespace cellvisor::server
