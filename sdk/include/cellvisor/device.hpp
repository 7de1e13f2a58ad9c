// The device contract (SDK v1). A device plugin implements Device; the supervisor owns the
// lifecycle bookkeeping, calls every method on the device's executor (one call at a time, never
// concurrently), times every call with a watchdog, and catches anything a device throws,
// turning it into a device fault named after the device.
//
// Threads: in real time the executor is a thread of the device's own, so a device that spins
// or blocks holds only itself, never the supervisor, the API or the other devices. A call that
// has not returned within the watchdog limit (cellvisord --watchdog, 2 s by default) faults the
// device with code "watchdog" and the device is abandoned: it gets no further call, what it
// still reports is dropped, and its thread (which cannot be stopped) is left behind until the
// process ends. In virtual time the executor is a strand on the supervisor's thread, so that the
// discrete-event loop sees all the work there is; there a stuck call stalls the cell and the
// watchdog can only log it.
//
// Lifecycle, kept by the host:
//   unconfigured --configure()--> inactive --activate()--> active --deactivate()--> inactive
//   any --(exception, ctx.fault(), emergency_stop())--> fault --(reset by operator)--> inactive
//
// configure() gets the configuration already valid against the type's settings schema, with its
// defaults filled in (plugin.hpp, "Settings"), checks what a schema cannot say and prepares the
// device; it must not move anything or require hardware to be present (the supervisor calls it
// for `cellvisord --check`).
// activate() connects to the hardware and makes the device ready to accept instructions.
#pragma once

#include <boost/asio/any_io_executor.hpp>
#include <cellvisor/clock.hpp>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace cellvisor {

using Json = nlohmann::json;

enum class LifecycleState { unconfigured, inactive, active, fault };

inline const char* to_string(LifecycleState s) {
  switch (s) {
    case LifecycleState::unconfigured:
      return "unconfigured";
    case LifecycleState::inactive:
      return "inactive";
    case LifecycleState::active:
      return "active";
    case LifecycleState::fault:
      return "fault";
  }
  return "unknown";
}

// One instruction a device accepts; args_schema is a JSON Schema (draft 7) of its arguments.
struct InstructionSpec {
  std::string name;
  std::string description;
  Json args_schema = Json{{"type", "object"}};
};

// One event a device may emit through DeviceContext::emit().
struct EventSpec {
  std::string name;
  std::string description;
};

struct DeviceDescription {
  std::string type;
  std::vector<InstructionSpec> instructions;
  std::vector<EventSpec> events;
  // What a viewer needs to draw the device, or null: the API's device.model returns it as it is.
  // A modular robot gives its generated model (joint frames, axes, limits, the catalog's bodies,
  // its base pose in the cell; docs/api.md, "device.model"); the joint positions to apply come
  // from status().
  Json model = nullptr;  // (initialised here, so brace-initialised descriptions may leave it out)

  const InstructionSpec* find_instruction(std::string_view name) const {
    for (const auto& i : instructions)
      if (i.name == name) return &i;
    return nullptr;
  }
  bool declares_event(std::string_view name) const {
    for (const auto& e : events)
      if (e.name == name) return true;
    return false;
  }
};

using InstructionId = std::uint64_t;

// An instruction as the supervisor dispatches it; args already validated against the schema.
struct Instruction {
  InstructionId id = 0;
  std::string name;
  Json args = Json::object();
};

// What an instruction ended with. Failure codes are short snake_case words ("timeout",
// "following_error", "cancelled"), the message says what happened in words.
struct Outcome {
  bool ok = true;
  Json result = Json::object();
  std::string code;
  std::string message;

  static Outcome success(Json result = Json::object()) { return {true, std::move(result), {}, {}}; }
  static Outcome failure(std::string code, std::string message) {
    return {false, Json::object(), std::move(code), std::move(message)};
  }
};

// Called exactly once per execute(), on the device's executor.
using Completion = std::function<void(Outcome)>;

// What a device knows, after cellvisord was restarted, about an instruction the journal says
// was started and not finished (an interrupted step; docs/reliability.md).
struct QueriedOutcome {
  enum class Kind {
    unknown,      // the device cannot tell: the operator decides (journal.resolve)
    done,         // it finished: `result` as a completion would have carried it
    failed,       // it ended without finishing, or stopped midway (code, message say how)
    not_started,  // it never reached the device: safe to send again
  };
  Kind kind = Kind::unknown;
  Json result = Json::object();
  std::string code;
  std::string message;
};

// Called exactly once per query_outcome(), on the device's executor, later or before
// query_outcome returns.
using OutcomeAnswer = std::function<void(QueriedOutcome)>;

enum class LogLevel { trace, debug, info, warn, error };

class Logger {
 public:
  virtual ~Logger() = default;
  virtual void log(LogLevel level, std::string_view message) = 0;
  void debug(std::string_view m) { log(LogLevel::debug, m); }
  void info(std::string_view m) { log(LogLevel::info, m); }
  void warn(std::string_view m) { log(LogLevel::warn, m); }
  void error(std::string_view m) { log(LogLevel::error, m); }
};

// Thrown by configure() for a configuration the device cannot use; pointer is a JSON pointer
// into the device's configuration ("/stroke_mm"), so the loader can locate the error.
class ConfigError : public std::runtime_error {
 public:
  ConfigError(std::string pointer, const std::string& what)
      : std::runtime_error(what), pointer_(std::move(pointer)) {}
  const std::string& pointer() const { return pointer_; }

 private:
  std::string pointer_;
};

// What the supervisor gives a device. Valid from configure() until the device is destroyed.
class DeviceContext {
 public:
  virtual ~DeviceContext() = default;
  // The device's name in the cell ("robotA").
  virtual const std::string& name() const = 0;
  // The device's executor: every call into the device, and every completion, runs here, never
  // concurrently. Timers, socket I/O and handlers of the device's own belong here too: in real
  // time it is the device's own thread, in virtual time a strand on the supervisor's.
  virtual boost::asio::any_io_executor executor() = 0;
  virtual Clock& clock() = 0;
  virtual Logger& logger() = 0;
  // Publishes a device event (a sensor saw a part); event transitions of the net wait on these.
  virtual void emit(std::string_view event, Json data = Json::object()) = 0;
  // Reports a fault the device cannot recover from by itself; the supervisor moves the device
  // to fault and the cell to Held or Aborted by its rules.
  virtual void fault(std::string code, std::string message) = 0;
  // A path from the cell file, resolved against the cell file's folder. Throws (naming the file)
  // for a path through a symlink that leaves that folder. Read the file with
  // read_input_file() (<cellvisor/files.hpp>): regular files only, up to a size limit.
  virtual std::filesystem::path resolve_path(std::string_view path) const = 0;
  // A named frame of the cell ({"xyz": [..], "rpy": [..]}), if the cell defines it.
  virtual std::optional<Json> frame(std::string_view name) const = 0;
};

class Device {
 public:
  virtual ~Device() = default;

  virtual void configure(const Json& config, DeviceContext& ctx) = 0;
  virtual void activate() {}
  virtual void deactivate() {}

  // Valid after configure(): what this device accepts and emits.
  virtual DeviceDescription describe() const = 0;

  // Starts an instruction; done is called exactly once, later or before execute returns.
  virtual void execute(Instruction instruction, Completion done) = 0;
  // Asks a running instruction to stop; its completion then reports failure "cancelled".
  // Unknown ids are ignored.
  virtual void cancel(InstructionId id) = 0;
  // Stops all motion now, by the fastest safe means. Always accepted, in every state; every
  // running instruction completes with failure "emergency_stop".
  virtual void emergency_stop() = 0;
  // Checks an instruction the cell's net will send, before anything runs (when the cell is
  // loaded, and by `cellvisord --check`). Its arguments already match the instruction's schema;
  // this is for what a schema cannot say: a frame out of reach, a station outside the stroke.
  // Called after configure() and before activate(); must not move anything or need hardware.
  // Returns why the instruction could never be carried out, or nothing.
  virtual std::optional<std::string> check(const Instruction&) { return std::nullopt; }
  // Clears a latched fault after an operator reset; returns false if the fault persists.
  virtual bool reset_fault() { return true; }

  virtual Json status() const { return Json::object(); }

  // After a restart of cellvisord, after configure() and before the device is activated: what
  // became of `instruction` (its id, name and args as the run being resumed sent it to this
  // device, or to the device of the same name in the same cell). A device that keeps its own
  // record (a log) answers from it at once; one that must ask its hardware (a drive's measured
  // position) may do I/O on its executor first, without moving anything, and answers when it
  // knows (the supervisor waits a bounded time, then takes unknown). The default is unknown,
  // which leaves the step to the operator.
  virtual void query_outcome(const Instruction& instruction, OutcomeAnswer answer) {
    (void)instruction;
    answer({});
  }
};

}  // namespace cellvisor
