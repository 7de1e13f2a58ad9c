// The PackML state model of ISA-TR88.00.02: states, commands, and the table of which command
// moves which state where. Acting states (…ing) end by state complete (SC).
#pragma once

#include <array>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace cellvisor::server::packml {

enum class State {
  Stopped, Starting, Idle, Suspending, Suspended, Unsuspending, Execute, Stopping, Aborting,
  Aborted, Holding, Held, Unholding, Completing, Complete, Resetting, Clearing
};
inline constexpr std::size_t kStateCount = 17;

enum class Command { Start, Stop, Hold, Unhold, Suspend, Unsuspend, Abort, Clear, Reset };
inline constexpr std::size_t kCommandCount = 9;

enum class Mode { Production, Manual };

const char* to_string(State s);
const char* to_string(Command c);
const char* to_string(Mode m);
std::optional<State> parse_state(std::string_view s);
// Case-insensitive: "start", "Start".
std::optional<Command> parse_command(std::string_view s);
std::optional<Mode> parse_mode(std::string_view s);

constexpr std::array<State, kStateCount> all_states() {
  return {State::Stopped, State::Starting, State::Idle, State::Suspending, State::Suspended,
          State::Unsuspending, State::Execute, State::Stopping, State::Aborting, State::Aborted,
          State::Holding, State::Held, State::Unholding, State::Completing, State::Complete,
          State::Resetting, State::Clearing};
}
constexpr std::array<Command, kCommandCount> all_commands() {
  return {Command::Start, Command::Stop, Command::Hold, Command::Unhold, Command::Suspend,
          Command::Unsuspend, Command::Abort, Command::Clear, Command::Reset};
}

// The state a command leads to from `from`, or nothing if the command is not valid there.
std::optional<State> on_command(State from, Command c);
// The state an acting state goes to when its work is done (SC); nothing for wait states.
// Execute's SC (the run finished) leads to Completing.
std::optional<State> on_state_complete(State from);
bool is_acting(State s);
// Commands valid in a state, in the order of all_commands().
std::vector<Command> available_commands(State s);
// Mode changes are accepted only in these states (the machine is not producing).
bool mode_change_allowed(State s);

}  // namespace cellvisor::server::packml
