// A cell as cellvisord runs it: loaded from its JSON file, validated against
// cells/cell.schema.json and checked for meaning; the net compiled into a petri::Net.
#pragma once

#include <cellvisor/device.hpp>
#include <cellvisor/petri/analysis.hpp>
#include <cellvisor/petri/formula.hpp>
#include <cellvisor/petri/net.hpp>
#include <cellvisor/server/diagnostic.hpp>
#include <filesystem>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace cellvisor::server {

enum class PlaceKind { buffer, workpiece, resource };
enum class FaultRule { hold, abort };
std::string_view to_string(FaultRule r);

// Fault codes that are a safety matter (an emergency stop, a drive's EMCY): never routed into
// the net, they hold or abort the cell. A device's on_fault object that lists none of them
// aborts on them.
bool is_safety_fault(std::string_view code);
// The supervisor's own instruction for any device: calls Device::reset_fault() and activates
// the device again, so a recovery sub-net can bring a faulted device back without an operator.
inline constexpr std::string_view reset_fault_instruction = "reset_fault";

// One member of a device's on_fault object: what a fault with `code` ("*": every code the
// object does not name) does. A route (`out` not empty) puts tokens into places of the net;
// otherwise the cell holds or aborts by `rule`.
struct FaultRoute {
  std::string code;
  FaultRule rule = FaultRule::hold;
  std::vector<petri::Arc> out;
};

// What one fault of a device does (DeviceSpec::fault_outcome).
struct FaultOutcome {
  const FaultRoute* route = nullptr;  // routed into the net; null: the cell holds or aborts
  FaultRule rule = FaultRule::hold;   // when not routed
};

struct DeviceSpec {
  std::string name;
  std::string type;
  Json config;  // the device's whole object from the cell file, parameters substituted
  // "hold" or "abort" for every fault; with an on_fault object, the rule of "*" (or hold).
  FaultRule on_fault = FaultRule::hold;
  std::vector<FaultRoute> fault_routes;  // the on_fault object's members, in file order
  // Where the device runs: "" in cellvisord's process, "process" in a cellvisor-devhost that
  // cellvisord starts, "dds:<name>" in the cellvisor-devhost of that name (docs/distributed.md).
  std::string host;

  // The member for the code, else (object form) abort for a safety code, else "*" (never a
  // route for `watchdog`: an abandoned device does not come back), else on_fault.
  FaultOutcome fault_outcome(std::string_view code) const;
};

// A task transition's instruction.
struct StepBinding {
  std::string device;
  std::string instruction;
  Json args = Json::object();
  std::optional<double> timeout_s;
};

// An event transition fires when this device event arrives while it is enabled.
struct EventBinding {
  std::string device;
  std::string event;
};

// What a device event means when it arrives (the cell file's "events"). buffer: kept as a token
// in its event place until an event transition consumes it (the default for an event the net
// names); drop: used if a transition waiting for it is enabled, else logged and journalled as
// dropped; fault: used if a transition waiting for it is enabled, else the device is faulted.
enum class EventRule { buffer, drop, fault };
std::string_view to_string(EventRule r);

struct EventMeaning {
  std::string device;
  std::string event;
  EventRule rule = EventRule::buffer;
  bool named = false;                   // an event transition of the net waits for it
  std::optional<petri::PlaceId> place;  // buffer: the event place ("events.<device>.<event>")
};

struct TransitionInfo {
  std::optional<StepBinding> step;
  std::optional<EventBinding> when;
  std::string description;
  std::optional<std::pair<double, double>> position;
};

struct PlaceInfo {
  PlaceKind kind = PlaceKind::buffer;
  std::string description;
  std::optional<std::pair<double, double>> position;
};

// The cell on DDS ("dds" in the cell file).
struct DdsSettings {
  std::optional<int> domain;  // of the hosts and the cell bus, unless --dds-domain says
  std::string partition;      // "": the default partition
};

// A workpiece place bound to a handover of a line of cells (the cell file's "handovers";
// docs/distributed.md). Outgoing ("to"): a workpiece that arrives in the place is sent to the
// cell that receives `name`, and kept there (the place has no output arcs) until that cell
// acknowledges it. Incoming ("from"): workpieces sent to `name` arrive in the place, each once.
struct HandoverSpec {
  petri::PlaceId place = 0;
  std::string name;          // "line/inspection/in"
  bool outgoing = false;
  petri::Tokens expect = 0;  // incoming: the workpieces a run receives (what the analysis feeds)
};

struct Cell {
  std::filesystem::path file;
  std::string name;
  std::string description;
  DdsSettings dds;
  std::map<std::string, long long> parameters;  // resolved values
  Json frames = Json::object();
  std::vector<DeviceSpec> devices;  // declaration order
  petri::Net net;
  std::vector<PlaceInfo> places;              // by PlaceId
  std::vector<TransitionInfo> transitions;    // by TransitionId
  std::vector<petri::PartialMarking> finals;  // the markings in which the cell is Complete
  // Every event the net names or the cell gives a rule for; an event in neither is only
  // published (device.event) and journalled.
  std::vector<EventMeaning> events;
  std::vector<HandoverSpec> handovers;  // in file order
  // The properties the cell states ("properties", then the exclusive "zones" as
  // "zone <name>"), in declaration order; each one's JSON pointer beside it.
  std::vector<petri::NamedFormula> properties;
  std::vector<std::string> property_pointers;

  const EventMeaning* find_event(std::string_view device, std::string_view event) const;
  // The handover of a place, or null.
  const HandoverSpec* find_handover(petri::PlaceId place) const;

  const DeviceSpec* find_device(std::string_view name) const;
  bool is_final(const petri::Marking& m) const;
  std::filesystem::path directory() const { return file.parent_path(); }
  // A path the cell file names, resolved against its folder; see resolve_named_file.
  std::filesystem::path resolve(std::string_view path) const;
};

// A file a cell names ("net.pnml", "assemblies/serial7.json", an absolute path), resolved against
// the cell file's folder. A path written out to elsewhere is used as written, but a symlink on the
// way must lead inside the folder: one that leaves it throws InputFileError naming both ends.
std::filesystem::path resolve_named_file(const std::filesystem::path& folder,
                                         std::string_view path);

// The net the analysis explores: the cell's net and, for every fault a device routes into the
// net, the ways each task on that device can end with it. "t (fault of d: code)": the step fails
// with the fault's code into its task's route (only where it has one; otherwise the fault is not
// routed and holds) and the fault's tokens appear; "t (done, then fault of d: code)": the step
// completes and the device faults before its next step. For "*" the codes are those the task
// routes and the device names no rule for, and any other (the task's fail arcs). An incoming
// handover is fed by a place of its own ("handover <place>", holding `expect` tokens) through a
// transition "handover into <place>". Added after the net's own places and transitions, so their
// ids stay as they are.
petri::Net analysed_net(const Cell& cell);

using ParameterOverrides = std::map<std::string, long long>;
// Values set at JSON pointers before validation ("/devices/robotB/instructions/mill/fail_on"),
// for what-if runs without editing the cell file.
using CellPatches = std::vector<std::pair<std::string, Json>>;

// Reads, validates and compiles a cell file; throws CellError with every problem found. The file
// and the files it names are read with read_input_file (regular files up to a size limit).
Cell load_cell(const std::filesystem::path& file, const ParameterOverrides& overrides = {},
               const CellPatches& patches = {});
// The same from text already in memory (file is used in messages and to resolve paths).
Cell parse_cell(const std::string& text, const std::filesystem::path& file,
                const ParameterOverrides& overrides = {}, const CellPatches& patches = {});

// A cell file's every problem, with the cell as far as it could be built beside them: the parts
// with mistakes are left out (a device, a transition) or at their defaults, so the devices of a
// cell with mistakes elsewhere can still be created and checked in the same run. `checkable` is
// false when nothing could be built (the file is not a JSON object).
struct CellDraft {
  Cell cell;
  std::vector<Diagnostic> diagnostics;
  bool checkable = false;
};
CellDraft inspect_cell_file(const std::filesystem::path& file,
                            const ParameterOverrides& overrides = {},
                            const CellPatches& patches = {});
CellDraft inspect_cell(const std::string& text, const std::filesystem::path& file,
                       const ParameterOverrides& overrides = {}, const CellPatches& patches = {});

// What the devices of a cell turned out to be once created and configured.
struct DeviceCheckInput {
  std::map<std::string, DeviceDescription> described;  // devices that configured
  std::vector<Diagnostic> device_errors;               // devices that did not
  // Device::check of a configured device: why an instruction (its args valid) can never be
  // carried out, or nothing. Unset: instructions are checked against their schemas only.
  std::function<std::optional<std::string>(const std::string& device, const Instruction&)>
      check_instruction;
};

// Checks the net's bindings against the devices: every `do` names a device and an instruction
// it declares, with args valid against the instruction's schema; every `when` an event the
// device declares. Devices missing from `described` are skipped (their error is elsewhere).
std::vector<Diagnostic> check_bindings(const Cell& cell, const DeviceCheckInput& devices);

// Pointer of a transition's member, for messages: /net/transitions/<name>/<member>.
std::string transition_pointer(const Cell& cell, petri::TransitionId t,
                               const std::string& member = "");

}  // namespace cellvisor::server
