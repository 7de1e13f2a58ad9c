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

struct DeviceSpec {
  std::string name;
  std::string type;
  Json config;  // the device's whole object from the cell file, parameters substituted
  FaultRule on_fault = FaultRule::hold;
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

struct Cell {
  std::filesystem::path file;
  std::string name;
  std::string description;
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
  // The properties the cell states ("properties", then the exclusive "zones" as
  // "zone <name>"), in declaration order; each one's JSON pointer beside it.
  std::vector<petri::NamedFormula> properties;
  std::vector<std::string> property_pointers;

  const EventMeaning* find_event(std::string_view device, std::string_view event) const;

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
  std::vector<Diagnostic> device_errors;                // devices that did not
  // Device::check of a configured device: why an instruction (its args valid) can never be
  // carried out, or nothing. Unset: instructions are checked against their schemas only.
  std::function<std::optional<std::string>(const std::string& device, const Instruction&)> check_instruction;
};

// Checks the net's bindings against the devices: every `do` names a device and an instruction
// it declares, with args valid against the instruction's schema; every `when` an event the
// device declares. Devices missing from `described` are skipped (their error is elsewhere).
std::vector<Diagnostic> check_bindings(const Cell& cell, const DeviceCheckInput& devices);

// Pointer of a transition's member, for messages: /net/transitions/<name>/<member>.
std::string transition_pointer(const Cell& cell, petri::TransitionId t,
                               const std::string& member = "");

}  // namespace cellvisor::server
