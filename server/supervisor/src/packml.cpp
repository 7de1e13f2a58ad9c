#include <algorithm>
#include <cctype>
#include <cellvisor/server/packml.hpp>

namespace cellvisor::server::packml {

namespace {

constexpr const char* kStateNames[kStateCount] = {
    "Stopped", "Starting", "Idle", "Suspending", "Suspended", "Unsuspending", "Execute", "Stopping",
    "Aborting", "Aborted", "Holding", "Held", "Unholding", "Completing", "Complete", "Resetting",
    "Clearing"};
constexpr const char* kCommandNames[kCommandCount] = {"Start", "Stop", "Hold", "Unhold", "Suspend",
                                                      "Unsuspend", "Abort", "Clear", "Reset"};

struct Row {
  State from;
  Command command;
  State to;
};

// ISA-TR88.00.02-2015, figure "PackML state model". Abort is valid everywhere except in
// Aborting and Aborted; Stop everywhere except in Stopping, Stopped, Aborting, Aborted, Clearing.
constexpr Row kTable[] = {
    {State::Idle, Command::Start, State::Starting},
    {State::Stopped, Command::Reset, State::Resetting},
    {State::Complete, Command::Reset, State::Resetting},
    {State::Execute, Command::Hold, State::Holding},
    {State::Suspended, Command::Hold, State::Holding},
    {State::Held, Command::Unhold, State::Unholding},
    {State::Execute, Command::Suspend, State::Suspending},
    {State::Suspended, Command::Unsuspend, State::Unsuspending},
    {State::Aborted, Command::Clear, State::Clearing},
};

constexpr bool stop_valid(State s) {
  return s != State::Stopping && s != State::Stopped && s != State::Aborting && s != State::Aborted &&
         s != State::Clearing;
}
constexpr bool abort_valid(State s) { return s != State::Aborting && s != State::Aborted; }

bool iequals(std::string_view a, std::string_view b) {
  return a.size() == b.size() && std::equal(a.begin(), a.end(), b.begin(), [](char x, char y) {
           return std::tolower(static_cast<unsigned char>(x)) == std::tolower(static_cast<unsigned char>(y));
         });
}

}  // namespace

const char* to_string(State s) { return kStateNames[static_cast<std::size_t>(s)]; }
const char* to_string(Command c) { return kCommandNames[static_cast<std::size_t>(c)]; }
const char* to_string(Mode m) { return m == Mode::Production ? "Production" : "Manual"; }

std::optional<State> parse_state(std::string_view s) {
  for (auto st : all_states())
    if (iequals(s, to_string(st))) return st;
  return std::nullopt;
}
std::optional<Command> parse_command(std::string_view s) {
  for (auto c : all_commands())
    if (iequals(s, to_string(c))) return c;
  return std::nullopt;
}
std::optional<Mode> parse_mode(std::string_view s) {
  if (iequals(s, "production")) return Mode::Production;
  if (iequals(s, "manual")) return Mode::Manual;
  return std::nullopt;
}

std::optional<State> on_command(State from, Command c) {
  if (c == Command::Abort) return abort_valid(from) ? std::optional(State::Aborting) : std::nullopt;
  if (c == Command::Stop) return stop_valid(from) ? std::optional(State::Stopping) : std::nullopt;
  for (const auto& r : kTable)
    if (r.from == from && r.command == c) return r.to;
  return std::nullopt;
}

std::optional<State> on_state_complete(State from) {
  switch (from) {
    case State::Starting: return State::Execute;
    case State::Execute: return State::Completing;
    case State::Completing: return State::Complete;
    case State::Resetting: return State::Idle;
    case State::Holding: return State::Held;
    case State::Unholding: return State::Execute;
    case State::Suspending: return State::Suspended;
    case State::Unsuspending: return State::Execute;
    case State::Stopping: return State::Stopped;
    case State::Aborting: return State::Aborted;
    case State::Clearing: return State::Stopped;
    default: return std::nullopt;
  }
}

bool is_acting(State s) { return s != State::Execute && on_state_complete(s).has_value(); }

std::vector<Command> available_commands(State s) {
  std::vector<Command> out;
  out.reserve(all_commands().size());
  for (auto c : all_commands())
    if (on_command(s, c)) out.push_back(c);
  return out;
}

bool mode_change_allowed(State s) {
  return s == State::Stopped || s == State::Idle || s == State::Held || s == State::Suspended ||
         s == State::Aborted || s == State::Complete;
}

}  // namespace cellvisor::server::packml
