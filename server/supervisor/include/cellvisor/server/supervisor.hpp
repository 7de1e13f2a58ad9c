// The supervisor: owns the cell's devices, its Petri net and its PackML state, dispatches task
// transitions to devices, applies their completions, and tells subscribers everything that
// happens. The supervisor's own work runs on one io_context thread. In real time each device
// runs on a thread of its own (DeviceThread): calls are posted there and timed by a watchdog,
// and completions, events and faults are posted back to the supervisor's thread, so no handler
// runs re-entrantly and a device that spins or blocks cannot hold the supervisor. In virtual
// time the devices run on the supervisor's thread (the discrete-event loop must see all the
// work to jump the clock deterministically); the watchdog then only detects and logs.
#pragma once

#include <boost/asio/io_context.hpp>
#include <cellvisor/clock.hpp>
#include <cellvisor/petri/net.hpp>
#include <cellvisor/server/cell.hpp>
#include <cellvisor/server/packml.hpp>
#include <cellvisor/server/plugin_registry.hpp>
#include <cellvisor/server/watchdog.hpp>
#include <chrono>
#include <deque>
#include <exception>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

namespace cellvisor {
class VirtualClock;
}

namespace cellvisor::server {

// Something that happened in the cell, numbered so a client can detect gaps.
struct Event {
  std::uint64_t seq = 0;
  TimePoint time{};
  std::string kind;  // state, mode, step.start, step.complete, step.fail, fire, device.event,
                     // device.fault, device.state, estop, cell.reloaded, handover.received,
                     // handover.acked
  Json data = Json::object();

  Json to_json() const;
};

// The outcome of an operator command.
struct CommandResult {
  bool ok = true;
  std::string error;  // why it was refused
  packml::State state{};
};

struct DeviceStatistics {
  std::string device;
  std::uint64_t steps = 0;
  Duration busy{};
};

struct RunStatistics {
  std::uint64_t workpieces_done = 0;  // workpieces whose last step ended in a final place
  Duration makespan{};                // from Starting to Complete (or now)
  Duration mean_cycle{};              // mean of first-step-start to last-step-end per workpiece
  std::vector<DeviceStatistics> devices;
  std::uint64_t steps_completed = 0;
  std::uint64_t steps_failed = 0;

  Json to_json() const;
};

// The outcome of replacing the cell (Supervisor::reload, cell.reload).
struct ReloadResult {
  bool ok = false;
  bool busy = false;                    // another reload is still being checked
  std::string error;                    // why it was refused (the cell's state, a running step)
  std::vector<Diagnostic> diagnostics;  // why the new cell is invalid, every problem found
  std::vector<std::string> warnings;  // reloaded, but: refused plugins, what the analysis left open
  packml::State state{};              // the cell's state afterwards
  std::uint64_t generation = 0;       // the cell's generation afterwards
};

struct SupervisorOptions {
  // How long one call into a device may take before the device is faulted (`watchdog`) and
  // abandoned (cellvisord --watchdog).
  std::chrono::nanoseconds watchdog = std::chrono::seconds(2);
  // A thread per device; default and only possible choice in real time: yes; in virtual time:
  // no. False in real time runs devices on the supervisor's thread as in virtual time (for
  // measuring what the threads cost; a stuck device then stalls the supervisor).
  std::optional<bool> device_threads;
  // With a recorder, the supervisor's state goes with every state change, every new run and
  // every this many events (docs/journal.md, snapshots).
  std::uint64_t snapshot_every = 50;
  // How long resume() waits for the devices' answers about their interrupted steps
  // (Device::query_outcome); a step without an answer by then is unknown.
  std::chrono::nanoseconds outcome_timeout = std::chrono::seconds(30);
  // Devices in device hosts (a device's "host", docs/distributed.md).
  struct Hosting {
    // Every device without a "host" of its own runs in a process host (--isolate-plugins).
    bool isolate_all = false;
    int domain = 0;                         // the DDS domain of every host (--dds-domain)
    std::filesystem::path program;          // cellvisor-devhost, for process hosts
    std::filesystem::path log_dir;          // where process hosts keep their logs ("": none)
    std::chrono::milliseconds lease{1000};  // a host silent this long is lost
    // How long starting or finding a host may take (at load, and at the reset after a loss).
    std::chrono::milliseconds attach_timeout{10000};
    // False: hosted devices are left unconfigured and no host is started or asked (the probe
    // that lists every problem of a cell already refused for others).
    bool contact = true;
  } hosting;
};

// What Supervisor::resume() rebuilt and decided.
struct ResumeSummary {
  std::uint64_t workpieces_done = 0;
  std::size_t steps_running = 0;        // started and not finished when the journal ended
  std::vector<std::string> unresolved;  // interrupted steps whose outcome no device knows
  packml::State was{}, state{};         // as recorded last, and now
};

// The journal's events cannot be applied to the cell (another cell, a damaged journal).
class ResumeError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// A workpiece handed over to another cell of a line (the cell's outgoing handovers): sent until
// that cell acknowledges it. `id` is the same on every send: "<cell>/<run>/<workpiece>".
struct OutgoingHandover {
  std::string name;  // the handover ("line/inspection/in")
  std::string id;
  std::string cell;
  std::int64_t run = 0;
  int workpiece = 0;  // its identity in this cell
  Json data;          // what goes with it: {"cycle_s": ...}
};

// A workpiece another cell hands over to this one.
struct IncomingHandover {
  std::string name;  // the handover it was sent to
  std::string id;    // the sender's id, the same on every send
  std::string cell;  // the sending cell
  std::int64_t run = 0;
  int workpiece = 0;  // its identity in the sending cell
  Json data = Json::object();
};

// What Supervisor::hand_in did with it. accepted and duplicate are acknowledged to the sender
// (the workpiece is in this cell and in its journal); refused is not (the sender sends it again).
struct HandInResult {
  enum class Kind { accepted, duplicate, refused } kind = Kind::refused;
  std::string reason;  // refused: why
  int workpiece = 0;   // accepted or duplicate: its identity in this cell
};

class Supervisor {
 public:
  using Subscriber = std::function<void(const Event&)>;

  Supervisor(boost::asio::io_context& io, Clock& clock, const PluginRegistry& plugins, Cell cell,
             SupervisorOptions options = {});
  ~Supervisor();
  Supervisor(const Supervisor&) = delete;
  Supervisor& operator=(const Supervisor&) = delete;

  // Creates and configures every device, then checks the net's bindings against what the
  // devices declare. Returns every problem found (empty: the cell is ready to run).
  std::vector<Diagnostic> prepare();
  // Activates the devices and resets the cell to Idle (Stopped -> Resetting -> Idle).
  void bring_up();
  // Instead of bring_up(), after a restart: rebuilds the run the journal recorded from its
  // newest snapshot (null: the initial marking) and the events after it, numbers new events on
  // from `last_seq`, asks each device what became of its interrupted steps
  // (Device::query_outcome, before activating it), activates the devices, applies what they know,
  // and puts the cell in the state it had, or Held if it was producing (docs/reliability.md).
  // Throws ResumeError.
  ResumeSummary resume(const Json* snapshot, const std::vector<Event>& tail,
                       std::uint64_t last_seq);
  // The supervisor's state as a snapshot records it.
  Json snapshot_json() const;
  // The operator's decision on an interrupted step whose outcome no device knew (resume):
  // done applies its completion, retry keeps it to be sent again (once, on the next Unhold or
  // Start), failed applies a failure (the cell's fail arcs, or kept to be sent again as any
  // unrouted failure). Recorded with `by`. Refused for a step that is not interrupted.
  enum class Resolution { done, retry, failed };
  CommandResult resolve(InstructionId step, Resolution outcome, const std::string& by);
  // Cancels running steps and deactivates the devices; the cell ends Stopped.
  void shut_down();

  // Why the cell cannot be replaced now, or nothing: only in Idle, Stopped, Complete or Aborted,
  // and not while a manual instruction runs.
  std::optional<std::string> reload_refusal() const;
  // Replaces the cell by `cell` (loaded and analysed by the caller; `analysis` is its report).
  // The new devices are created and configured next to the old ones (configure() touches no
  // hardware) and the bindings checked; any problem leaves the running cell untouched and is
  // returned. Otherwise the old devices are deactivated and destroyed, the new cell and net take
  // their place, a `cell.reloaded` event goes out and the cell resets (Resetting -> Idle).
  // Event numbers, subscribers and the mode carry over.
  ReloadResult reload(Cell cell, Json analysis = {});
  // 1 for the cell loaded at start, one more for every reload.
  std::uint64_t generation() const { return generation_; }

  // Why a new run cannot begin now, or nothing: as reload_refusal() (Idle, Stopped, Complete or
  // Aborted, no manual instruction running), and not while the cell runs unrecorded.
  std::optional<std::string> new_run_refusal() const;
  // A fresh batch of the cell as it is: the net goes back to its initial marking (steps kept to
  // be sent again and the old marking are dropped), the run statistics are cleared, the run hook
  // (the journal) begins a new run, a `run` event goes out and the cell resets to Idle. `by`
  // says who asked (recorded in the event). Refused, with why, where new_run_refusal() says.
  CommandResult new_run(const std::string& by);
  // Called by new_run() before its `run` event: begins a new run where events are recorded and
  // returns its number. What it throws refuses the new run (nothing else changes).
  using RunHook = std::function<std::int64_t(const Cell&)>;
  void set_run_hook(RunHook h) { run_hook_ = std::move(h); }
  // The run the events belong to: 1 at start (or what the run hook said), one more per new_run.
  std::int64_t run() const { return run_; }
  void set_run(std::int64_t run) { run_ = run; }

  CommandResult command(packml::Command c);
  CommandResult set_mode(packml::Mode m);
  // Always accepted: every device gets emergency_stop() now and the cell aborts.
  CommandResult estop(const std::string& reason);
  // Manual mode only: fires (or, for a task, starts) one enabled transition by name.
  CommandResult fire(const std::string& transition);
  // Manual mode only, outside Execute: one instruction straight to a device.
  CommandResult execute_manual(const std::string& device, const std::string& instruction, Json args,
                               std::function<void(Outcome)> done);

  packml::State state() const { return state_; }
  packml::Mode mode() const { return mode_; }
  const Cell& cell() const { return cell_; }
  const petri::PetriNet& net() const { return *net_; }
  Clock& clock() { return clock_; }
  const std::string& state_reason() const { return reason_; }

  // The net analysis report (server/petri) shown in describe_json(), computed at load.
  void set_analysis(Json report) { analysis_ = std::move(report); }

  Json state_json() const;
  // The same as JSON text, as cell.state sends it.
  std::string state_text() const;
  Json marking_json() const;
  Json describe_json() const;
  Json devices_json() const;
  // What a viewer draws of the device (DeviceDescription::model, null when it gives none), as
  // configure() described it; throws std::out_of_range for an unknown name.
  Json device_model_json(const std::string& device) const;
  // Throws std::out_of_range for an unknown device. Waits for the device's status() (at most
  // the watchdog limit): device_status() is the one that never waits.
  Json device_status_json(const std::string& device);
  // The same, answered on the supervisor's thread once the device's status() returns (or at
  // once for a device that cannot answer). Throws std::out_of_range for an unknown device.
  void device_status(const std::string& device, std::function<void(Json)> done);
  // Whether devices run on threads of their own (real time), and the watchdog limit.
  bool device_threads() const { return threads_; }
  std::chrono::nanoseconds watchdog_limit() const { return options_.watchdog; }
  // Devices abandoned by the watchdog, with why ("spinner: execute() did not return ...").
  std::vector<std::string> abandoned_devices() const;
  RunStatistics statistics() const;

  std::uint64_t subscribe(Subscriber s);
  void unsubscribe(std::uint64_t id);
  std::uint64_t last_seq() const { return seq_; }

  // Handovers of a line (docs/distributed.md). The workpieces in outgoing handover places that
  // the receiving cell has not acknowledged yet, oldest first; a transport sends these (again
  // and again until acknowledged). Completing waits for them.
  std::vector<OutgoingHandover> pending_handovers() const;
  // The receiving cell has the workpiece of `id` (sent on handover `name`): journalled as
  // handover.acked, and no longer pending. An unknown or repeated id is ignored (false).
  bool handover_acknowledged(const std::string& name, const std::string& id,
                             const std::string& by);
  // A workpiece arrives from another cell: journalled as handover.received and put into the
  // incoming handover's place with an identity of this cell, once per id however often it is
  // sent (a repeat is a duplicate: acknowledged again, not added). Refused for an unknown
  // handover, or while the cell runs unrecorded.
  HandInResult hand_in(const IncomingHandover& h);

  // The recorder (the journal) gets every event before any subscriber; it throws to say the
  // event could not be recorded. From then on nothing more is recorded, the cell holds and
  // refuses to run again (start, unhold, unsuspend, net.fire, device.execute): a cell never
  // runs unrecorded. Subscribers still get every event.
  // `snapshot` is the state after the event when one is due (else null): recorded together.
  using Recorder = std::function<void(const Event&, const Json* snapshot)>;
  void set_recorder(Recorder r) { recorder_ = std::move(r); }
  // Why recording stopped; empty while it works.
  const std::string& recording_error() const { return recording_error_; }

 private:
  struct DeviceSlot;
  class Context;
  struct Step;
  struct Outbox;
  struct CallResult {
    bool returned = false;  // false: abandoned by the watchdog while waiting
    std::exception_ptr error;
  };

  std::vector<Diagnostic> create_devices(const Cell& cell,
                                         std::vector<std::unique_ptr<DeviceSlot>>& out);
  void create_hosted(const Cell& cell, DeviceSlot& slot, DeviceCheckInput& input);
  void destroy_devices(std::vector<std::unique_ptr<DeviceSlot>>& slots);
  void retire(DeviceSlot& slot);
  template <class F>
  CallResult run_call(DeviceSlot& slot, const char* what, F f);
  template <class F>
  void post_call(DeviceSlot& slot, const char* what, F f, std::function<void()> on_throw = {});
  void emergency_stop(DeviceSlot& slot);
  void start_attach(DeviceSlot& slot);
  void reset_fault_step(DeviceSlot& slot, InstructionId id);
  void abandon(DeviceSlot& slot, const std::string& call, std::chrono::nanoseconds elapsed);
  void answer_status_waiters(DeviceSlot& slot, const std::string& why);
  Json status_json(const DeviceSlot& d, Json status) const;
  void publish(std::string kind, Json data);
  void record(const Event& e, const Json* snapshot);
  std::string unrecorded_refusal(const std::string& what) const;
  void enter(packml::State s, std::string reason = {});
  void schedule_pump();
  void pump();
  void check_state_complete();
  // In Execute, in Production, nothing running, nothing to retry, not final, and no transition
  // the supervisor fires itself is enabled: only a device event could move the cell.
  bool stuck() const;
  // A transition the pump fires when it is enabled: every one but an event transition whose
  // event is not buffered (that one fires when its event arrives).
  bool fires_itself(petri::TransitionId t) const;
  // Not a task on a device recovering from a routed fault, unless it is that device's
  // reset_fault: the pump starts only what is startable.
  bool startable(petri::TransitionId t) const;
  // Event transitions that would fire if their device event came now.
  std::vector<petri::TransitionId> waiting_for_events() const;
  // Which places hold tokens and which enabled event transitions wait for which device events.
  std::string waiting_description() const;
  void dispatch(petri::TransitionId t, std::vector<int> workpieces, bool retry = false);
  struct Interrupted;
  void restore(const Json& snapshot);
  void replay(const Event& e);
  Json interrupted_json(const Interrupted& s) const;
  // Asks each interrupted task step's device what became of it and waits for the answers
  // (outcome_timeout at most); steps without an answer are left out.
  std::map<InstructionId, QueriedOutcome> ask_outcomes(
      const std::map<InstructionId, Interrupted>& steps);
  std::string unresolved_refusal(const std::string& what) const;
  void on_step_done(InstructionId id, Outcome outcome);
  void finish_step(Step& step, const Outcome& outcome);
  void on_device_event(DeviceSlot& slot, const std::string& name, Json data);
  void on_device_fault(DeviceSlot& slot, const std::string& code, const std::string& message);
  void set_device_state(DeviceSlot& slot, LifecycleState s, const std::string& detail = {});
  bool activate(DeviceSlot& slot);
  template <class F>
  bool guarded(DeviceSlot& slot, const char* what, F&& f);
  std::vector<int> take_workpieces(const petri::Transition& t);
  void put_workpieces(const petri::Transition& t, const std::vector<petri::Arc>& arcs,
                      const std::vector<int>& workpieces);
  // A failed step of task t: into the net by the route of its failure code (or the fail arcs),
  // or, when the net has none for it, kept to be sent again. Says which in ev["routed"].
  bool route_failure(petri::TransitionId t, const std::string& code,
                     const std::vector<int>& workpieces, Json& ev);
  void reset_net();
  // The cell's state invariants (AG of a state predicate) are checked after every change of
  // the marking; a violation holds the cell at once, naming the property, and is journalled
  // ("property.violated"). `after` says what changed it.
  void watch_invariants(const std::string& after);
  // The first watched invariant the marking breaks now: its index in the cell's properties,
  // and in words (empty if none).
  std::optional<std::size_t> first_broken_invariant() const;
  std::string broken_invariant() const;
  DeviceSlot* find_slot(const std::string& name);
  const DeviceSlot* find_slot(const std::string& name) const;
  Json step_json(const Step& s) const;

  boost::asio::io_context& io_;
  Clock& clock_;
  const PluginRegistry& plugins_;
  SupervisorOptions options_;
  bool threads_ = false;
  std::unique_ptr<Watchdog> watchdog_;
  Cell cell_;
  std::unique_ptr<petri::PetriNet> net_;
  std::vector<std::unique_ptr<DeviceSlot>> devices_;
  std::map<InstructionId, std::unique_ptr<Step>> steps_;  // dispatched, not yet finished
  struct Retry {
    petri::TransitionId transition;
    std::vector<int> workpieces;  // carried ids; a negative id only labels the step (read arc)
  };
  std::deque<Retry> retries_;  // started steps whose instruction must be sent again
  // Steps the journal says were running when cellvisord stopped (while resuming), and after
  // resume those whose outcome no device knew: in flight in the net until resolved.
  struct Interrupted {
    InstructionId id = 0;
    std::optional<petri::TransitionId> transition;  // none: a manual instruction
    std::string device, instruction;
    std::vector<int> workpieces;
    TimePoint started{};
    std::string why;  // after resume: why its device could not tell what became of it
  };
  std::map<InstructionId, Interrupted> interrupted_;
  std::uint64_t since_snapshot_ = 0;
  std::vector<std::deque<int>> place_workpieces_;
  int next_workpiece_ = 1;
  std::map<int, std::pair<TimePoint, TimePoint>> workpiece_times_;
  std::uint64_t steps_completed_ = 0, steps_failed_ = 0;
  std::map<std::pair<std::string, std::string>, std::uint64_t> dropped_events_;  // (device, event)
  // Handovers: by outgoing place, its workpieces the receiver has not acknowledged yet; the ids
  // received on incoming handovers, with the identity each was given here, and how many per
  // handover.
  std::map<petri::PlaceId, std::set<int>> unacknowledged_;
  std::map<std::string, std::pair<std::string, int>> received_;  // id -> (handover, workpiece)
  std::map<std::string, petri::Tokens> received_count_;
  // A workpiece received (hand_in, and its replay): its id kept, a token with identity `wp`
  // put into `place`.
  void receive(petri::PlaceId place, const std::string& handover, const std::string& id, int wp);
  // Incoming handovers whose run has not received all it expects: the cell waits for them.
  bool waiting_for_handovers() const;

  packml::State state_ = packml::State::Stopped;
  packml::Mode mode_ = packml::Mode::Production;
  std::string reason_;
  std::vector<std::size_t> watched_;  // indices into cell_.properties: the state invariants
  bool watch_running_ = false;        // some watched invariant reads running()
  std::string violated_;              // the invariant found violated last, until it holds again
  std::optional<TimePoint> run_started_, run_ended_;
  InstructionId next_instruction_ = 1;
  bool pump_scheduled_ = false;
  std::uint64_t seq_ = 0;
  std::map<std::uint64_t, Subscriber> subscribers_;
  std::uint64_t next_subscriber_ = 1;
  Recorder recorder_;
  std::string recording_error_;
  RunHook run_hook_;
  std::int64_t run_ = 1;
  std::shared_ptr<bool> alive_;
  Json analysis_;
  std::uint64_t generation_ = 1;
  VirtualClock* virtual_clock_ = nullptr;  // set in virtual time, for the idle hook
  std::uint64_t idle_hook_ = 0;
};

}  // namespace cellvisor::server
