#include <algorithm>
#include <cellvisor/files.hpp>
#include <cellvisor/petri/pnml.hpp>
#include <cellvisor/server/cell.hpp>
#include <cellvisor/server/json_schema.hpp>
#include <cmath>
#include <limits>
#include <regex>
#include <sstream>

namespace cellvisor::server {

extern const char* const kCellSchemaText;

namespace fs = std::filesystem;
using OJson = nlohmann::ordered_json;

namespace {

class Collector {
 public:
  explicit Collector(std::string file) : file_(std::move(file)) {}
  void add(std::string pointer, std::string message) {
    diags_.push_back({file_, std::move(pointer), std::move(message)});
  }
  std::vector<Diagnostic>& diags() { return diags_; }

 private:
  std::string file_;
  std::vector<Diagnostic> diags_;
};

std::string line_column(const std::string& text, std::size_t byte) {
  std::size_t line = 1, col = 1;
  for (std::size_t i = 0; i < byte && i < text.size(); ++i) {
    if (text[i] == '\n') {
      ++line;
      col = 1;
    } else {
      ++col;
    }
  }
  return "line " + std::to_string(line) + ", column " + std::to_string(col);
}

const JsonSchema& cell_schema() {
  static const JsonSchema schema(nlohmann::json::parse(kCellSchemaText));
  return schema;
}

// Replaces every string that is exactly "${name}" by the parameter's value.
void substitute(OJson& node, const std::string& pointer,
                const std::map<std::string, long long>& params, Collector& out) {
  static const std::regex whole(R"(^\$\{([A-Za-z_][A-Za-z0-9_]*)\}$)");
  if (node.is_string()) {
    const auto& s = node.get_ref<const std::string&>();
    if (s.find("${") == std::string::npos) return;
    std::smatch m;
    if (!std::regex_match(s, m, whole)) {
      out.add(
          pointer,
          "\"" + s + "\": a parameter reference must be the whole string, like \"${workpieces}\"");
      return;
    }
    auto it = params.find(m[1].str());
    if (it == params.end()) {
      out.add(pointer, "no parameter \"" + m[1].str() + "\"");
      return;
    }
    node = it->second;
  } else if (node.is_object()) {
    for (auto& [k, v] : node.items()) substitute(v, pointer + "/" + pointer_token(k), params, out);
  } else if (node.is_array()) {
    for (std::size_t i = 0; i < node.size(); ++i)
      substitute(node[i], pointer + "/" + std::to_string(i), params, out);
  }
}

// A net whose structure comes from a PNML file: its places and transitions, in file order, in
// the cell's own form, with what the cell file adds (kinds, descriptions, device bindings).
OJson net_from_pnml(const OJson& net, const fs::path& dir, Collector& out) {
  const std::string file = net["pnml"].get<std::string>();
  petri::Net pn;
  try {
    const fs::path path = resolve_named_file(dir, file);
    const std::string text = read_input_file(path);
    try {
      pn = petri::read_pnml(text);
    } catch (const std::exception& e) {
      throw InputFileError(path, e.what());
    }
  } catch (const std::exception& e) {
    out.add("/net/pnml", e.what());
    return {};
  }
  OJson result = net;
  result.erase("pnml");
  OJson places = OJson::object(), transitions = OJson::object();
  for (petri::PlaceId p = 0; p < pn.place_count(); ++p) {
    const auto& pl = pn.place(p);
    OJson j = {{"tokens", pl.initial}};
    if (pl.capacity) j["capacity"] = *pl.capacity;
    if (pl.resource) j["kind"] = "resource";
    places[pl.name] = std::move(j);
  }
  auto arcs = [&](const std::vector<petri::Arc>& a) {
    OJson o = OJson::object();
    for (const auto& x : a) o[pn.place(x.place).name] = x.weight;
    return o;
  };
  for (petri::TransitionId t = 0; t < pn.transition_count(); ++t) {
    const auto& tr = pn.transition(t);
    OJson j = OJson::object();
    if (!tr.in.empty()) j["in"] = arcs(tr.in);
    if (!tr.out.empty()) j["out"] = arcs(tr.out);
    if (!tr.inhibit.empty()) j["inhibit"] = arcs(tr.inhibit);
    if (!tr.fail_out.empty()) j["fail"] = arcs(tr.fail_out);
    for (const auto& r : tr.fail_routes) j["on_failure"][r.code] = arcs(r.out);
    if (tr.priority != 0) j["priority"] = tr.priority;
    transitions[tr.name] = std::move(j);
  }
  if (net.contains("places") && net["places"].is_object())
    for (auto& [name, extra] : net["places"].items()) {
      const std::string ptr = "/net/places/" + pointer_token(name);
      if (!extra.is_object()) continue;  // the schema says so
      if (!places.contains(name)) {
        out.add(ptr, "no place \"" + name + "\" in " + file);
        continue;
      }
      for (auto& [k, v] : extra.items()) {
        if (k == "tokens" || k == "capacity")
          out.add(ptr + "/" + k, "comes from " + file + "; change it there");
        else
          places[name][k] = v;
      }
    }
  if (net.contains("transitions") && net["transitions"].is_object())
    for (auto& [name, extra] : net["transitions"].items()) {
      const std::string ptr = "/net/transitions/" + pointer_token(name);
      if (!extra.is_object()) continue;
      if (!transitions.contains(name)) {
        out.add(ptr, "no transition \"" + name + "\" in " + file);
        continue;
      }
      for (auto& [k, v] : extra.items()) {
        if (k == "in" || k == "out" || k == "inhibit" || k == "fail" || k == "on_failure" ||
            k == "priority")
          out.add(ptr + "/" + k, "comes from " + file + "; change it there");
        else
          transitions[name][k] = v;
      }
    }
  for (petri::TransitionId t = 0; t < pn.transition_count(); ++t) {
    const auto& tr = pn.transition(t);
    if (tr.task && !transitions[tr.name].contains("do"))
      out.add("/net/transitions/" + pointer_token(tr.name),
              file + " marks it a task: give it a \"do\" (the device and instruction it runs)");
  }
  result["places"] = std::move(places);
  result["transitions"] = std::move(transitions);
  return result;
}

}  // namespace

const DeviceSpec* Cell::find_device(std::string_view name) const {
  for (const auto& d : devices)
    if (d.name == name) return &d;
  return nullptr;
}

const EventMeaning* Cell::find_event(std::string_view device, std::string_view event) const {
  for (const auto& e : events)
    if (e.device == device && e.event == event) return &e;
  return nullptr;
}

const HandoverSpec* Cell::find_handover(petri::PlaceId place) const {
  for (const auto& h : handovers)
    if (h.place == place) return &h;
  return nullptr;
}

std::string_view to_string(EventRule r) {
  switch (r) {
    case EventRule::buffer:
      return "buffer";
    case EventRule::drop:
      return "drop";
    case EventRule::fault:
      return "fault";
  }
  return "buffer";
}

std::string_view to_string(FaultRule r) {
  return r == FaultRule::abort ? "abort" : "hold";
}

bool is_safety_fault(std::string_view code) {
  return code == "emergency" || code == "emergency_stop";
}

FaultOutcome DeviceSpec::fault_outcome(std::string_view code) const {
  const FaultRoute* star = nullptr;
  for (const FaultRoute& r : fault_routes) {
    if (r.code == code) return {r.out.empty() ? nullptr : &r, r.rule};
    if (r.code == "*") star = &r;
  }
  if (fault_routes.empty()) return {nullptr, on_fault};
  if (is_safety_fault(code)) return {nullptr, FaultRule::abort};
  if (star && !star->out.empty() && code != "watchdog") return {star, FaultRule::hold};
  return {nullptr, on_fault};
}

petri::Net analysed_net(const Cell& cell) {
  const petri::TransitionId own = cell.net.transition_count();
  bool routes = false;
  for (const DeviceSpec& d : cell.devices)
    for (const FaultRoute& r : d.fault_routes) routes = routes || !r.out.empty();
  if (!routes && cell.handovers.empty()) return cell.net;
  auto plus = [](std::vector<petri::Arc> arcs, const std::vector<petri::Arc>& more) {
    for (const petri::Arc& a : more) {
      auto it = std::find_if(arcs.begin(), arcs.end(),
                             [&](const petri::Arc& b) { return b.place == a.place; });
      if (it == arcs.end())
        arcs.push_back(a);
      else
        it->weight += a.weight;
    }
    return arcs;
  };
  // Inhibitor arcs together: the lower threshold of a place wins.
  auto inhibited = [](std::vector<petri::Arc> arcs, const std::vector<petri::Arc>& more) {
    for (const petri::Arc& a : more) {
      auto it = std::find_if(arcs.begin(), arcs.end(),
                             [&](const petri::Arc& b) { return b.place == a.place; });
      if (it == arcs.end())
        arcs.push_back(a);
      else
        it->weight = std::min(it->weight, a.weight);
    }
    return arcs;
  };
  // A device counts as recovering while a token of one of its routes waits in the route's
  // places: it does not fault again then, and only its reset_fault starts on it.
  auto recovering = [&](const DeviceSpec& d) {
    std::vector<petri::Arc> inhibit;
    for (const FaultRoute& r : d.fault_routes)
      for (const petri::Arc& a : r.out)
        if (std::none_of(inhibit.begin(), inhibit.end(),
                         [&](const petri::Arc& b) { return b.place == a.place; }))
          inhibit.push_back({a.place, 1});
    return inhibit;
  };
  std::vector<petri::Transition> own_transitions;
  for (petri::TransitionId t = 0; t < own; ++t) {
    petri::Transition tr = cell.net.transition(t);
    const auto& step = cell.transitions[t].step;
    if (step && step->instruction != reset_fault_instruction)
      if (const DeviceSpec* d = cell.find_device(step->device))
        tr.inhibit = inhibited(tr.inhibit, recovering(*d));
    own_transitions.push_back(std::move(tr));
  }
  petri::Net net;
  for (petri::PlaceId p = 0; p < cell.net.place_count(); ++p) net.add_place(cell.net.place(p));
  for (auto& tr : own_transitions) net.add_transition(tr);
  // An incoming handover: the run's workpieces wait upstream and arrive one at a time.
  for (const HandoverSpec& h : cell.handovers) {
    if (h.outgoing) continue;
    const std::string& place = cell.net.place(h.place).name;
    // Names of their own: a prime more for each that the cell's net already uses.
    std::string source = "handover " + place, arrival = "handover into " + place;
    while (net.find_place(source)) source += "'";
    while (net.find_transition(arrival)) arrival += "'";
    const petri::PlaceId upstream =
        net.add_place(petri::Place{source, h.expect, std::nullopt, false});
    petri::Transition arrive;
    arrive.name = arrival;
    arrive.in = {{upstream, 1}};
    arrive.out = {{h.place, 1}};
    net.add_transition(std::move(arrive));
  }
  for (petri::TransitionId t = 0; t < own; ++t) {
    const auto& step = cell.transitions[t].step;
    if (!step) continue;
    const DeviceSpec* d = cell.find_device(step->device);
    if (!d) continue;
    const petri::Transition& tr = own_transitions[t];
    auto add = [&](const std::string& name, const std::vector<petri::Arc>& out) {
      petri::Transition x;
      x.name = name;
      x.in = tr.in;
      x.inhibit = tr.inhibit;
      x.out = out;
      x.priority = tr.priority;
      net.add_transition(std::move(x));
    };
    for (const FaultRoute& r : d->fault_routes) {
      if (r.out.empty()) continue;
      const std::string of = " of " + d->name + ": ";
      add(tr.name + " (done, then fault" + of + r.code + ")", plus(tr.out, r.out));
      if (r.code != "*") {
        if (!tr.failure_out(r.code).empty())
          add(tr.name + " (fault" + of + r.code + ")", plus(tr.failure_out(r.code), r.out));
        continue;
      }
      // "*": every code the device names no rule for, as the task routes it.
      for (const petri::FailureRoute& fr : tr.fail_routes) {
        const FaultOutcome o = d->fault_outcome(fr.code);
        if (o.route == &r) add(tr.name + " (fault" + of + fr.code + ")", plus(fr.out, r.out));
      }
      if (!tr.fail_out.empty()) add(tr.name + " (fault" + of + "*)", plus(tr.fail_out, r.out));
    }
  }
  return net;
}

bool Cell::is_final(const petri::Marking& m) const {
  for (const auto& f : finals)
    if (f.matches(m)) return true;
  return false;
}

std::string transition_pointer(const Cell& cell, petri::TransitionId t, const std::string& member) {
  std::string p = "/net/transitions/" + pointer_token(cell.net.transition(t).name);
  if (!member.empty()) p += "/" + member;
  return p;
}

namespace {

bool is_within(const fs::path& p, const fs::path& folder) {
  return std::mismatch(folder.begin(), folder.end(), p.begin(), p.end()).first == folder.end();
}

}  // namespace

fs::path resolve_named_file(const fs::path& folder, std::string_view path) {
  const fs::path named(path);
  const fs::path full = named.is_absolute() ? named : folder / named;
  std::error_code ec;
  const fs::path real_folder = fs::weakly_canonical(folder.empty() ? fs::path(".") : folder, ec);
  if (ec) return full;  // the folder itself is gone; opening the file says so
  // Walk the path as the kernel will, one component at a time, noting whether a symlink is on it.
  fs::path at = named.is_absolute() ? named.root_path() : real_folder;
  bool via_symlink = false;
  for (const auto& part : named.relative_path()) {
    if (part.empty() || part == ".") continue;
    if (part == "..") {
      at = at.parent_path();
      continue;
    }
    fs::path next = at / part;
    if (fs::is_symlink(fs::symlink_status(next, ec))) {
      via_symlink = true;
      next = fs::weakly_canonical(next, ec);
      if (ec) return full;
    }
    at = std::move(next);
  }
  if (via_symlink && !is_within(at, real_folder))
    throw InputFileError(full, "leads through a symlink to " + at.string() +
                                   ", outside the cell's folder " + real_folder.string() +
                                   " (a symlink a cell names must stay inside that folder)");
  return full;
}

fs::path Cell::resolve(std::string_view path) const {
  return resolve_named_file(directory(), path);
}

CellDraft inspect_cell_file(const fs::path& file, const ParameterOverrides& overrides,
                            const CellPatches& patches) {
  std::string text;
  try {
    text = read_input_file(file);
  } catch (const InputFileError& e) {
    CellDraft draft;
    draft.diagnostics.push_back({file.string(), "", "cannot read the cell file: " + e.reason()});
    return draft;
  }
  return inspect_cell(text, file, overrides, patches);
}

Cell load_cell(const fs::path& file, const ParameterOverrides& overrides,
               const CellPatches& patches) {
  CellDraft draft = inspect_cell_file(file, overrides, patches);
  if (!draft.diagnostics.empty()) throw CellError(std::move(draft.diagnostics));
  return std::move(draft.cell);
}

Cell parse_cell(const std::string& text, const fs::path& file, const ParameterOverrides& overrides,
                const CellPatches& patches) {
  CellDraft draft = inspect_cell(text, file, overrides, patches);
  if (!draft.diagnostics.empty()) throw CellError(std::move(draft.diagnostics));
  return std::move(draft.cell);
}

namespace {

// A failure code as devices and the supervisor name them: "timeout", "following_error".
bool valid_failure_code(std::string_view code) {
  if (code.empty() || code.size() > 64 || !(code[0] >= 'a' && code[0] <= 'z')) return false;
  return std::all_of(code.begin(), code.end(), [](char c) {
    return (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_';
  });
}

// True if a diagnostic among the first `count` is at `pointer` or inside it.
bool diagnosed(const std::vector<Diagnostic>& ds, std::size_t count, const std::string& pointer) {
  for (std::size_t i = 0; i < count && i < ds.size(); ++i) {
    const std::string& p = ds[i].pointer;
    if (p.rfind(pointer, 0) == 0 && (p.size() == pointer.size() || p[pointer.size()] == '/'))
      return true;
    // A problem with a whole object ("missing member") also covers what is inside it.
    if (pointer.rfind(p, 0) == 0 && (p.size() == pointer.size() || pointer[p.size()] == '/') &&
        !p.empty())
      return true;
  }
  return false;
}

constexpr auto kMaxTokens = std::numeric_limits<petri::Tokens>::max();

// A token count or arc weight: an integer (2.0 is one too, as JSON Schema says) that fits.
std::optional<petri::Tokens> tokens_of(const OJson& v) {
  if (v.is_number_unsigned()) {
    if (v.get<std::uint64_t>() > kMaxTokens) return std::nullopt;
    return static_cast<petri::Tokens>(v.get<std::uint64_t>());
  }
  if (v.is_number_integer()) {  // a substituted parameter is a signed integer
    const auto i = v.get<std::int64_t>();
    if (i < 0 || static_cast<std::uint64_t>(i) > kMaxTokens) return std::nullopt;
    return static_cast<petri::Tokens>(i);
  }
  if (v.is_number_float()) {
    const double d = v.get<double>();
    if (d >= 0 && d <= kMaxTokens && d == std::floor(d)) return static_cast<petri::Tokens>(d);
  }
  return std::nullopt;
}

// The schema only says "an integer >= 0" (negative or fractional counts are its to report); the
// net holds 32-bit counts.
void check_count(const OJson& v, const std::string& pointer, Collector& out) {
  if (!v.is_number() || tokens_of(v)) return;
  const double d = v.get<double>();
  if (d > kMaxTokens && d == std::floor(d))
    out.add(pointer, v.dump() + " is out of range (at most " + std::to_string(kMaxTokens) + ")");
}

std::optional<std::pair<double, double>> position_of(const OJson& j) {
  auto it = j.find("position");
  if (it == j.end() || !it->is_array() || it->size() != 2 || !(*it)[0].is_number() ||
      !(*it)[1].is_number())
    return std::nullopt;
  return std::make_pair((*it)[0].get<double>(), (*it)[1].get<double>());
}

std::string string_at(const OJson& j, const char* key, std::string fallback = "") {
  auto it = j.find(key);
  return it != j.end() && it->is_string() ? it->get<std::string>() : fallback;
}

std::string join(const std::vector<std::string>& items) {
  std::string s;
  for (const auto& i : items) s += (s.empty() ? "" : ", ") + i;
  return s;
}

std::vector<std::string> keys_of(const OJson& j) {
  std::vector<std::string> out;
  if (j.is_object())
    for (auto& [k, v] : j.items()) out.push_back(k);
  return out;
}

}  // namespace

// The checks go as far as the document allows: a mistake found by the schema leaves that part
// out (or at its default) and the rest is checked on, so one run reports every independent
// problem. Only a file that is not a JSON object stops at once.
namespace {

// The cell's "properties" (formulas, petri::parse_formula) and the exclusive "zones" (at most
// one token in the zone's places together, an invariant), each located by its JSON pointer.
// The cell file's "handovers" (the schema has checked their shape): each names a workpiece place
// of the net, at most one handover per place and per name, and an outgoing place has no output
// arcs (its workpieces wait there for their acknowledgement).
void read_handovers(const OJson& doc, Cell& cell, Collector& out) {
  auto it = doc.find("handovers");
  if (it == doc.end() || !it->is_array()) return;
  std::vector<std::string> place_names;
  for (petri::PlaceId p = 0; p < cell.net.place_count(); ++p)
    place_names.push_back(cell.net.place(p).name);
  for (std::size_t i = 0; i < it->size(); ++i) {
    const OJson& h = (*it)[i];
    const std::string ptr = "/handovers/" + std::to_string(i);
    if (!h.is_object() || !h.contains("place") || !h["place"].is_string()) continue;
    const bool outgoing = h.contains("to") && h["to"].is_string();
    if (!outgoing && !(h.contains("from") && h["from"].is_string())) continue;
    HandoverSpec spec;
    spec.outgoing = outgoing;
    spec.name = h[outgoing ? "to" : "from"].get<std::string>();
    if (!outgoing) {
      if (!h.contains("expect") || !h["expect"].is_number_integer()) continue;
      auto n = tokens_of(h["expect"]);
      if (!n || *n == 0) continue;
      spec.expect = *n;
    }
    const std::string place = h["place"].get<std::string>();
    auto id = cell.net.find_place(place);
    if (!id) {
      out.add(ptr + "/place", "no place \"" + place + "\"" + did_you_mean(place, place_names));
      continue;
    }
    spec.place = *id;
    if (cell.places[*id].kind != PlaceKind::workpiece) {
      out.add(ptr + "/place", "\"" + place +
                                  "\" is not a workpiece place: a handover carries workpieces "
                                  "(give the place \"kind\": \"workpiece\")");
      continue;
    }
    if (const HandoverSpec* other = cell.find_handover(*id)) {
      out.add(ptr + "/place", "place \"" + place + "\" already has a handover (\"" + other->name +
                                  "\"); one per place");
      continue;
    }
    if (std::any_of(cell.handovers.begin(), cell.handovers.end(),
                    [&](const HandoverSpec& o) { return o.name == spec.name; })) {
      out.add(ptr + "/" + (outgoing ? "to" : "from"),
              "\"" + spec.name + "\" is already a handover of this cell" +
                  " (a cell does not hand workpieces over to itself, and one name is one place)");
      continue;
    }
    if (outgoing) {
      std::vector<std::string> takers;
      for (petri::TransitionId t = 0; t < cell.net.transition_count(); ++t)
        for (const auto& a : cell.net.transition(t).in)
          if (a.place == *id) takers.push_back(cell.net.transition(t).name);
      if (!takers.empty()) {
        out.add(ptr + "/place", "\"" + place +
                                    "\" hands its workpieces over, so nothing in the cell may "
                                    "take them out; it is an input of " +
                                    quoted_list(takers));
        continue;
      }
    }
    cell.handovers.push_back(std::move(spec));
  }
}

void read_properties(const OJson& doc, Cell& cell, Collector& out) {
  if (doc.contains("properties") && doc["properties"].is_object()) {
    for (const auto& item : doc["properties"].items()) {
      const std::string ptr = "/properties/" + pointer_token(item.key());
      if (!item.value().is_object() && !item.value().is_boolean()) continue;  // the schema said
      try {
        cell.properties.push_back(
            {item.key(),
             petri::parse_formula(cell.net, nlohmann::json::parse(item.value().dump()), ptr)});
        cell.property_pointers.push_back(ptr);
      } catch (const petri::PropertyError& e) {
        out.add(e.pointer(), std::string(e.what()).substr(e.pointer().size() + 2));
      }
    }
  }
  if (doc.contains("zones") && doc["zones"].is_object()) {
    for (const auto& item : doc["zones"].items()) {
      const std::string ptr = "/zones/" + pointer_token(item.key());
      const OJson& z = item.value();
      if (!z.is_object() || !z.contains("places") || !z["places"].is_array())
        continue;  // the schema said
      petri::TokenSum inside;
      bool ok = true;
      for (std::size_t i = 0; i < z["places"].size(); ++i) {
        const OJson& p = z["places"][i];
        const auto id = p.is_string() ? cell.net.find_place(p.get<std::string>()) : std::nullopt;
        if (!id) {
          if (p.is_string())
            out.add(ptr + "/places/" + std::to_string(i),
                    "no place \"" + p.get<std::string>() + "\"");
          ok = false;
          continue;
        }
        inside.places.emplace_back(*id, 1);
      }
      if (!ok || !z.value("exclusive", false)) continue;
      petri::TokenSum one;
      one.constant = 1;
      cell.properties.push_back(
          {"zone " + item.key(),
           petri::Formula::unary(petri::Formula::Op::ag,
                                 petri::Formula::compare(inside, petri::Compare::le, one))});
      cell.property_pointers.push_back(ptr);
    }
  }
}

}  // namespace

CellDraft inspect_cell(const std::string& text, const fs::path& file,
                       const ParameterOverrides& overrides, const CellPatches& patches) {
  CellDraft draft;
  Collector out(file.string());
  auto finish = [&] {
    draft.diagnostics = std::move(out.diags());
    return std::move(draft);
  };
  if (json_nesting_depth(text) > kMaxJsonNesting) {
    out.add("", "not a cell file: it " + too_deeply_nested());
    return finish();
  }
  OJson doc;
  try {
    doc = OJson::parse(text);
  } catch (const OJson::parse_error& e) {
    std::string what = without_quoted_input(e.what());
    if (auto pos = what.find("syntax error"); pos != std::string::npos) what = what.substr(pos);
    out.add("",
            "not valid JSON (" + line_column(text, e.byte == 0 ? 0 : e.byte - 1) + "): " + what);
    return finish();
  } catch (const OJson::exception& e) {
    // A number past what a double holds (1e400) is not a parse_error but out_of_range.
    out.add("", std::string("not valid JSON: ") + without_quoted_input(e.what()));
    return finish();
  }
  if (!doc.is_object()) {
    out.add("", "a cell file holds one JSON object");
    return finish();
  }
  for (const auto& [pointer, value] : patches) {
    try {
      const OJson::json_pointer ptr(pointer);
      if (!ptr.empty() && !doc.contains(ptr.parent_pointer()))
        throw std::invalid_argument("its parent does not exist");
      doc[ptr] = OJson::parse(value.dump());
    } catch (const std::exception& e) {
      out.add(pointer, std::string("cannot set this value: ") + e.what());
    }
  }

  // Parameters first: they are substituted before the schema sees the document.
  Cell& cell = draft.cell;
  cell.file = file;
  if (doc.contains("parameters") && doc["parameters"].is_object()) {
    for (auto& [name, spec] : doc["parameters"].items()) {
      const std::string ptr = "/parameters/" + pointer_token(name);
      if (!spec.is_object() || !spec.contains("default") || !spec["default"].is_number_integer()) {
        out.add(ptr, "a parameter needs an integer \"default\"");
        continue;
      }
      long long v = spec["default"].get<long long>();
      if (auto it = overrides.find(name); it != overrides.end()) v = it->second;
      if (spec.contains("minimum") && spec["minimum"].is_number_integer() &&
          v < spec["minimum"].get<long long>())
        out.add(ptr,
                "value " + std::to_string(v) + " is below the minimum " + spec["minimum"].dump());
      if (spec.contains("maximum") && spec["maximum"].is_number_integer() &&
          v > spec["maximum"].get<long long>())
        out.add(ptr,
                "value " + std::to_string(v) + " is above the maximum " + spec["maximum"].dump());
      cell.parameters[name] = v;
    }
  }
  for (const auto& [name, value] : overrides)
    if (!cell.parameters.contains(name))
      out.add("/parameters",
              "no parameter \"" + name + "\" to set" +
                  did_you_mean(name, keys_of(doc.value("parameters", OJson::object()))));
  for (const char* section : {"devices", "net", "properties", "handovers"})
    if (doc.contains(section))
      substitute(doc[section], std::string("/") + section, cell.parameters, out);

  // What the schema finds where nothing was said yet (a "${x}" left in place is one problem).
  const std::size_t before_schema = out.diags().size();
  for (const auto& v : cell_schema().validate(nlohmann::json::parse(doc.dump()))) {
    const bool said = std::any_of(
        out.diags().begin(), out.diags().begin() + before_schema, [&](const Diagnostic& d) {
          return d.pointer != "/parameters" && !d.pointer.empty() &&
                 v.pointer.rfind(d.pointer, 0) == 0 &&
                 (v.pointer.size() == d.pointer.size() || v.pointer[d.pointer.size()] == '/');
        });
    if (!said) out.add(v.pointer, v.message);
  }
  const std::size_t after_schema = out.diags().size();
  auto broken = [&](const std::string& pointer) {
    return diagnosed(out.diags(), after_schema, pointer);
  };

  // From here on any part may be malformed where the schema said so: every access checks.
  cell.name = string_at(doc, "cell");
  cell.description = string_at(doc, "description");
  if (doc.contains("frames") && doc["frames"].is_object())
    cell.frames = nlohmann::json::parse(doc["frames"].dump());
  if (auto it = doc.find("dds"); it != doc.end() && it->is_object()) {
    if (auto d = it->find("domain"); d != it->end() && d->is_number_integer())
      cell.dds.domain = d->get<int>();
    cell.dds.partition = string_at(*it, "partition");
  }

  // Every device name counts for references, even a device left out for its own problems.
  std::vector<std::string> device_names;
  // Devices whose on_fault is an object (by index into cell.devices): read once the places are.
  std::vector<std::pair<std::size_t, OJson>> fault_objects;
  if (doc.contains("devices") && doc["devices"].is_object()) {
    for (auto& [name, d] : doc["devices"].items()) {
      device_names.push_back(name);
      const std::string ptr = "/devices/" + pointer_token(name);
      // A device whose object or type is wrong, or with a parameter left unresolved, is not
      // configured: its plugin would only repeat the problem.
      if (!d.is_object() || !d.contains("type") || !d["type"].is_string() ||
          broken(ptr + "/type") || diagnosed(out.diags(), before_schema, ptr))
        continue;
      DeviceSpec spec;
      spec.name = name;
      spec.type = d["type"].get<std::string>();
      spec.on_fault =
          string_at(d, "on_fault", "hold") == "abort" ? FaultRule::abort : FaultRule::hold;
      if (d.contains("on_fault") && d["on_fault"].is_object())
        fault_objects.emplace_back(cell.devices.size(), d["on_fault"]);
      spec.host = string_at(d, "host");
      spec.config = nlohmann::json::parse(d.dump());
      cell.devices.push_back(std::move(spec));
    }
  }
  const bool known_devices = doc.contains("devices") && doc["devices"].is_object();
  auto no_device = [&](const std::string& name) {
    return known_devices &&
           std::find(device_names.begin(), device_names.end(), name) == device_names.end();
  };
  auto no_device_message = [&](const std::string& name) {
    return "no device \"" + name + "\"" + did_you_mean(name, device_names) +
           "; the cell's devices: " +
           (device_names.empty() ? std::string("none") : quoted_list(device_names));
  };

  if (!doc.contains("net") || !doc["net"].is_object()) {
    draft.checkable = true;
    return finish();
  }
  OJson net = doc["net"];
  if (net.contains("pnml")) {
    if (!net["pnml"].is_string() || broken("/net/pnml")) {
      draft.checkable = true;
      return finish();
    }
    net = net_from_pnml(net, file.parent_path(), out);
    if (net.is_null()) {
      draft.checkable = true;
      return finish();
    }
  }

  // The declared meaning of device events: /events/<device>/<event>: buffer | drop | fault.
  struct DeclaredRule {
    EventRule rule;
    bool used = false;
  };
  std::map<std::pair<std::string, std::string>, DeclaredRule> declared_rules;
  if (doc.contains("events") && doc["events"].is_object()) {
    for (auto& [device, rules] : doc["events"].items()) {
      const std::string ptr = "/events/" + pointer_token(device);
      if (no_device(device)) {
        out.add(ptr, no_device_message(device));
        continue;
      }
      if (!rules.is_object()) continue;
      for (auto& [event, r] : rules.items()) {
        if (!r.is_string() || broken(ptr + "/" + pointer_token(event))) continue;
        const std::string rule = r.get<std::string>();
        declared_rules[{device, event}] = {rule == "drop"    ? EventRule::drop
                                           : rule == "fault" ? EventRule::fault
                                                             : EventRule::buffer};
      }
    }
  }

  std::vector<std::string> place_names;
  if (net.contains("places") && net["places"].is_object()) {
    for (auto& [name, p] : net["places"].items()) {
      const std::string ptr = "/net/places/" + pointer_token(name);
      place_names.push_back(name);
      petri::Place place;
      place.name = name;
      PlaceInfo info;
      if (p.is_object()) {
        if (p.contains("tokens")) {
          check_count(p["tokens"], ptr + "/tokens", out);
          place.initial = tokens_of(p["tokens"]).value_or(0);
        }
        if (p.contains("capacity")) {
          check_count(p["capacity"], ptr + "/capacity", out);
          if (auto c = tokens_of(p["capacity"]); c && *c > 0) place.capacity = *c;
        }
        const std::string kind = string_at(p, "kind", "buffer");
        info.kind = kind == "workpiece"  ? PlaceKind::workpiece
                    : kind == "resource" ? PlaceKind::resource
                                         : PlaceKind::buffer;
        info.description = string_at(p, "description");
        info.position = position_of(p);
      }
      place.resource = info.kind == PlaceKind::resource;
      try {
        cell.net.add_place(std::move(place));
        cell.places.push_back(std::move(info));
      } catch (const petri::NetError& e) {
        out.add(ptr, e.what());
      }
    }
  }
  auto is_place = [&](const std::string& place) {
    return std::find(place_names.begin(), place_names.end(), place) != place_names.end();
  };
  auto no_place_message = [&](const std::string& place) {
    return "no place \"" + place + "\"" + did_you_mean(place, place_names);
  };

  // A device's on_fault object: fault code (or "*") -> "hold" | "abort" | the tokens it puts
  // into places. Safety faults hold or abort, and an abandoned device (watchdog) never comes
  // back by itself, so neither can be routed.
  for (auto& [index, object] : fault_objects) {
    DeviceSpec& spec = cell.devices[index];
    const std::string base = "/devices/" + pointer_token(spec.name) + "/on_fault";
    for (auto& [code, v] : object.items()) {
      const std::string at = base + "/" + pointer_token(code);
      if (code != "*" && !valid_failure_code(code)) {
        out.add(at, "\"" + code +
                        "\" is not a fault code: lower-case letters, digits and _, like "
                        "\"heartbeat_lost\" or \"following_error\", or \"*\" for every other code");
        continue;
      }
      FaultRoute r{code, FaultRule::hold, {}};
      if (v.is_string() && !broken(at)) {
        r.rule = v.get<std::string>() == "abort" ? FaultRule::abort : FaultRule::hold;
        if (code == "*") spec.on_fault = r.rule;
        spec.fault_routes.push_back(std::move(r));
        continue;
      }
      if (!v.is_object() || broken(at)) continue;
      if (is_safety_fault(code)) {
        out.add(at, "\"" + code +
                        "\" is a safety fault (an emergency stop): it must stop the cell, so it "
                        "cannot be routed into the net; use \"abort\" or \"hold\"");
        continue;
      }
      if (code == "watchdog") {
        out.add(at,
                "a device faulted by the watchdog is abandoned and comes back only with a reload "
                "or a restart, so \"watchdog\" cannot be routed into the net; use \"hold\" or "
                "\"abort\"");
        continue;
      }
      bool ok = true;
      for (auto& [place, w] : v.items()) {
        const std::string pat = at + "/" + pointer_token(place);
        check_count(w, pat, out);
        auto weight = tokens_of(w);
        auto id = cell.net.find_place(place);
        if (!id) {
          if (!is_place(place)) out.add(pat, no_place_message(place));
          ok = false;
          continue;
        }
        if (cell.places[*id].kind == PlaceKind::workpiece) {
          out.add(pat, "\"" + place +
                           "\" is a workpiece place, and a device fault brings no workpiece; "
                           "route the fault into a buffer place");
          ok = false;
          continue;
        }
        if (!weight || broken(pat)) {
          ok = false;
          continue;
        }
        r.out.push_back({*id, *weight});
      }
      if (ok && !r.out.empty()) spec.fault_routes.push_back(std::move(r));
    }
  }

  if (net.contains("transitions") && net["transitions"].is_object()) {
    for (auto& item : net["transitions"].items()) {
      // Not a structured binding: the arcs lambda below captures t, which clang before 16
      // refuses for a binding.
      const std::string& name = item.key();
      auto& t = item.value();
      const std::string ptr = "/net/transitions/" + pointer_token(name);
      if (!t.is_object()) continue;
      petri::Transition tr;
      tr.name = name;
      if (t.contains("priority") && t["priority"].is_number_integer() && !broken(ptr + "/priority"))
        tr.priority = t["priority"].get<int>();
      bool ok = true;
      // The arcs of one member (`in`, `out`, a failure route), found at `base`.
      auto arcs_at = [&](const OJson& member, const std::string& base,
                         std::vector<petri::Arc>& into) {
        for (auto& [place, w] : member.items()) {
          const std::string at = base + "/" + pointer_token(place);
          check_count(w, at, out);
          auto weight = tokens_of(w);
          auto id = cell.net.find_place(place);
          if (!id) {
            // A place the net refused has its own error already.
            if (!is_place(place)) out.add(at, no_place_message(place));
            ok = false;
            continue;
          }
          if (!weight || broken(at)) {
            ok = false;
            continue;
          }
          into.push_back({*id, *weight});
        }
      };
      auto arcs = [&](const char* member, std::vector<petri::Arc>& into) {
        if (t.contains(member) && t[member].is_object())
          arcs_at(t[member], ptr + "/" + member, into);
      };
      arcs("in", tr.in);
      arcs("out", tr.out);
      arcs("inhibit", tr.inhibit);
      arcs("fail", tr.fail_out);
      if (t.contains("on_failure") && t["on_failure"].is_object()) {
        for (auto& [code, route] : t["on_failure"].items()) {
          const std::string at = ptr + "/on_failure/" + pointer_token(code);
          if (!valid_failure_code(code)) {
            out.add(at, "\"" + code +
                            "\" is not a failure code: lower-case letters, digits and _, like "
                            "\"timeout\" or \"following_error\"");
            ok = false;
            continue;
          }
          petri::FailureRoute r{code, {}};
          if (route.is_object()) arcs_at(route, at, r.out);
          if (!r.out.empty()) tr.fail_routes.push_back(std::move(r));
        }
      }

      TransitionInfo info;
      info.description = string_at(t, "description");
      info.position = position_of(t);
      const bool has_do = t.contains("do") && t["do"].is_object();
      if (has_do) {
        const auto& d = t["do"];
        if (d.contains("device") && d["device"].is_string() && d.contains("instruction") &&
            d["instruction"].is_string()) {
          StepBinding step{d["device"].get<std::string>(), d["instruction"].get<std::string>(),
                           d.contains("args") && d["args"].is_object()
                               ? nlohmann::json::parse(d["args"].dump())
                               : Json::object(),
                           std::nullopt};
          if (t.contains("timeout_s") && t["timeout_s"].is_number() && !broken(ptr + "/timeout_s"))
            step.timeout_s = t["timeout_s"].get<double>();
          if (no_device(step.device)) {
            out.add(ptr + "/do/device", no_device_message(step.device));
            ok = false;
          }
          info.step = std::move(step);
        } else {
          ok = false;
        }
        tr.task = true;
      } else {
        if (t.contains("timeout_s"))
          out.add(ptr + "/timeout_s", "a timeout needs a task (\"do\")"), ok = false;
        if (t.contains("fail"))
          out.add(ptr + "/fail", "fail arcs need a task (\"do\")"), ok = false;
        if (t.contains("on_failure"))
          out.add(ptr + "/on_failure", "failure routes need a task (\"do\")"), ok = false;
      }
      const bool has_when = t.contains("when") && t["when"].is_object();
      if (has_when) {
        const auto& w = t["when"];
        if (has_do) {
          out.add(
              ptr + "/when",
              "a transition is either a task (\"do\") or waits for an event (\"when\"), not both");
          ok = false;
        }
        if (w.contains("device") && w["device"].is_string() && w.contains("event") &&
            w["event"].is_string()) {
          EventBinding ev{w["device"].get<std::string>(), w["event"].get<std::string>()};
          if (no_device(ev.device)) {
            out.add(ptr + "/when/device", no_device_message(ev.device));
            ok = false;
          }
          info.when = std::move(ev);
        } else {
          ok = false;
        }
      }
      if (tr.in.empty() && tr.inhibit.empty() && !has_when && ok) {
        out.add(ptr + "/in",
                "a transition without input arcs would fire forever; give it inputs or a \"when\"");
        ok = false;
      }
      if (!ok) continue;
      if (info.when) {
        // The event's meaning; a buffered event waits as a token in its event place, which the
        // transition consumes with the rest of its inputs.
        EventMeaning* spec = nullptr;
        for (auto& e : cell.events)
          if (e.device == info.when->device && e.event == info.when->event) spec = &e;
        if (!spec) {
          EventMeaning e{info.when->device, info.when->event, EventRule::buffer, true,
                         std::nullopt};
          if (auto it = declared_rules.find({e.device, e.event}); it != declared_rules.end()) {
            e.rule = it->second.rule;
            it->second.used = true;
          }
          if (e.rule == EventRule::buffer) {
            const std::string place = "events." + e.device + "." + e.event;
            if (is_place(place)) {
              out.add(ptr + "/when", "the event place \"" + place + "\" that keeps event \"" +
                                         e.event + "\" of device \"" + e.device +
                                         "\" is already a place of the net; rename that place");
              continue;
            }
            try {
              e.place = cell.net.add_place(petri::Place{place, 0, std::nullopt, false});
              cell.places.push_back(
                  {PlaceKind::buffer,
                   "events \"" + e.event + "\" of device \"" + e.device + "\" not yet consumed",
                   std::nullopt});
            } catch (const petri::NetError& err) {
              out.add(ptr + "/when", err.what());
              continue;
            }
          }
          cell.events.push_back(std::move(e));
          spec = &cell.events.back();
        }
        if (spec->place) tr.in.push_back({*spec->place, 1});
      }
      try {
        cell.net.add_transition(std::move(tr));
        cell.transitions.push_back(std::move(info));
      } catch (const petri::NetError& e) {
        out.add(ptr, e.what());
      }
    }
  }

  // Rules for events no transition waits for: drop and fault mean something, buffer would keep
  // what nothing consumes.
  for (const auto& [key, declared] : declared_rules) {
    if (declared.used) continue;
    const std::string ptr = "/events/" + pointer_token(key.first) + "/" + pointer_token(key.second);
    if (declared.rule == EventRule::buffer) {
      out.add(ptr, "no event transition waits for event \"" + key.second + "\" of device \"" +
                       key.first +
                       "\", so nothing would consume what buffer keeps; use drop or fault");
      continue;
    }
    cell.events.push_back({key.first, key.second, declared.rule, false, std::nullopt});
  }

  if (net.contains("final") && net["final"].is_array()) {
    for (std::size_t i = 0; i < net["final"].size(); ++i) {
      const auto& f = net["final"][i];
      if (!f.is_object()) continue;
      petri::PartialMarking m;
      for (auto& [place, n] : f.items()) {
        const std::string at = "/net/final/" + std::to_string(i) + "/" + pointer_token(place);
        check_count(n, at, out);
        auto id = cell.net.find_place(place);
        if (!id) {
          if (!is_place(place)) out.add(at, no_place_message(place));
          continue;
        }
        if (auto count = tokens_of(n)) m.tokens.emplace_back(*id, *count);
      }
      cell.finals.push_back(std::move(m));
    }
  }
  read_handovers(doc, cell, out);
  read_properties(doc, cell, out);
  draft.checkable = true;
  return finish();
}

std::vector<Diagnostic> check_bindings(const Cell& cell, const DeviceCheckInput& devices) {
  std::vector<Diagnostic> out;
  const std::string file = cell.file.string();
  for (petri::TransitionId t = 0; t < cell.transitions.size(); ++t) {
    const auto& info = cell.transitions[t];
    if (info.step && info.step->instruction == reset_fault_instruction) {
      // The supervisor's own instruction, for every device.
      if (!info.step->args.empty())
        out.push_back({file, transition_pointer(cell, t, "do/args"),
                       "reset_fault is the supervisor's own instruction and takes no arguments"});
      continue;
    }
    if (info.step) {
      auto it = devices.described.find(info.step->device);
      if (it == devices.described.end()) continue;
      const DeviceDescription& d = it->second;
      const InstructionSpec* spec = d.find_instruction(info.step->instruction);
      if (!spec) {
        std::vector<std::string> known;
        for (const auto& i : d.instructions) known.push_back(i.name);
        out.push_back({file, transition_pointer(cell, t, "do/instruction"),
                       "device \"" + info.step->device + "\" (" + d.type +
                           ") has no instruction \"" + info.step->instruction + "\"" +
                           did_you_mean(info.step->instruction, known) +
                           "; it accepts: " + (known.empty() ? "none" : join(known))});
        continue;
      }
      try {
        JsonSchema schema(spec->args_schema);
        const auto violations = schema.validate(info.step->args);
        for (const auto& v : violations)
          out.push_back({file, transition_pointer(cell, t, "do/args") + v.pointer,
                         "argument of " + info.step->device + "." + spec->name + ": " + v.message});
        if (violations.empty() && devices.check_instruction) {
          if (auto why = devices.check_instruction(
                  info.step->device, Instruction{0, info.step->instruction, info.step->args}))
            out.push_back(
                {file, transition_pointer(cell, t, "do/args"),
                 info.step->device + "." + spec->name + " can never be carried out: " + *why});
        }
      } catch (const std::invalid_argument& e) {
        out.push_back({file, transition_pointer(cell, t, "do/instruction"),
                       "device type " + d.type + " declares a bad schema for \"" + spec->name +
                           "\": " + e.what()});
      }
    }
    if (info.when) {
      auto it = devices.described.find(info.when->device);
      if (it == devices.described.end()) continue;
      if (!it->second.declares_event(info.when->event)) {
        std::vector<std::string> known;
        for (const auto& e : it->second.events) known.push_back(e.name);
        out.push_back({file, transition_pointer(cell, t, "when/event"),
                       "device \"" + info.when->device + "\" (" + it->second.type +
                           ") emits no event \"" + info.when->event + "\"" +
                           did_you_mean(info.when->event, known) +
                           "; it emits: " + (known.empty() ? "none" : join(known))});
      }
    }
  }
  for (const auto& e : cell.events) {
    if (e.named) continue;  // the transition's own check above names it
    auto it = devices.described.find(e.device);
    if (it == devices.described.end() || it->second.declares_event(e.event)) continue;
    std::vector<std::string> known;
    for (const auto& k : it->second.events) known.push_back(k.name);
    out.push_back({file, "/events/" + pointer_token(e.device) + "/" + pointer_token(e.event),
                   "device \"" + e.device + "\" (" + it->second.type + ") emits no event \"" +
                       e.event + "\"" + did_you_mean(e.event, known) +
                       "; it emits: " + (known.empty() ? "none" : join(known))});
  }
  return out;
}

}  // namespace cellvisor::server
