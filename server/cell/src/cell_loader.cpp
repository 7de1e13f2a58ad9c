#include <cellvisor/server/cell.hpp>
#include <cellvisor/petri/pnml.hpp>
#include <cellvisor/server/json_schema.hpp>
#include <fstream>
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
  bool empty() const { return diags_.empty(); }
  void throw_if_any() {
    if (!diags_.empty()) throw CellError(std::move(diags_));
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
void substitute(OJson& node, const std::string& pointer, const std::map<std::string, long long>& params,
                Collector& out) {
  static const std::regex whole(R"(^\$\{([A-Za-z_][A-Za-z0-9_]*)\}$)");
  if (node.is_string()) {
    const auto& s = node.get_ref<const std::string&>();
    if (s.find("${") == std::string::npos) return;
    std::smatch m;
    if (!std::regex_match(s, m, whole)) {
      out.add(pointer, "\"" + s + "\": a parameter reference must be the whole string, like \"${workpieces}\"");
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

std::optional<std::pair<double, double>> position_of(const OJson& j) {
  if (!j.contains("position")) return std::nullopt;
  return std::make_pair(j["position"][0].get<double>(), j["position"][1].get<double>());
}

// A net whose structure comes from a PNML file: its places and transitions, in file order, in
// the cell's own form, with what the cell file adds (kinds, descriptions, device bindings).
OJson net_from_pnml(const OJson& net, const fs::path& dir, Collector& out) {
  const std::string file = net["pnml"].get<std::string>();
  petri::Net pn;
  try {
    pn = petri::read_pnml_file((fs::path(file).is_absolute() ? fs::path(file) : dir / file).string());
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
    if (tr.priority != 0) j["priority"] = tr.priority;
    transitions[tr.name] = std::move(j);
  }
  if (net.contains("places"))
    for (auto& [name, extra] : net["places"].items()) {
      const std::string ptr = "/net/places/" + pointer_token(name);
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
  if (net.contains("transitions"))
    for (auto& [name, extra] : net["transitions"].items()) {
      const std::string ptr = "/net/transitions/" + pointer_token(name);
      if (!transitions.contains(name)) {
        out.add(ptr, "no transition \"" + name + "\" in " + file);
        continue;
      }
      for (auto& [k, v] : extra.items()) {
        if (k == "in" || k == "out" || k == "inhibit" || k == "fail" || k == "priority")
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

Cell load_cell(const fs::path& file, const ParameterOverrides& overrides, const CellPatches& patches) {
  std::ifstream in(file, std::ios::binary);
  if (!in) throw CellError({{file.string(), "", "cannot read the cell file"}});
  std::stringstream ss;
  ss << in.rdbuf();
  return parse_cell(ss.str(), file, overrides, patches);
}

Cell parse_cell(const std::string& text, const fs::path& file, const ParameterOverrides& overrides,
                const CellPatches& patches) {
  Collector out(file.string());
  OJson doc;
  try {
    doc = OJson::parse(text);
  } catch (const OJson::parse_error& e) {
    std::string what = e.what();
    if (auto pos = what.find("syntax error"); pos != std::string::npos) what = what.substr(pos);
    out.add("", "not valid JSON (" + line_column(text, e.byte == 0 ? 0 : e.byte - 1) + "): " + what);
    out.throw_if_any();
  }
  if (!doc.is_object()) {
    out.add("", "a cell file holds one JSON object");
    out.throw_if_any();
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
  out.throw_if_any();

  // Parameters first: they are substituted before the schema sees the document.
  Cell cell;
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
      if (spec.contains("minimum") && spec["minimum"].is_number_integer() && v < spec["minimum"].get<long long>())
        out.add(ptr, "value " + std::to_string(v) + " is below the minimum " + spec["minimum"].dump());
      if (spec.contains("maximum") && spec["maximum"].is_number_integer() && v > spec["maximum"].get<long long>())
        out.add(ptr, "value " + std::to_string(v) + " is above the maximum " + spec["maximum"].dump());
      cell.parameters[name] = v;
    }
  }
  for (const auto& [name, value] : overrides)
    if (!cell.parameters.contains(name)) out.add("/parameters", "no parameter \"" + name + "\" to set");
  for (const char* section : {"devices", "net"})
    if (doc.contains(section)) substitute(doc[section], std::string("/") + section, cell.parameters, out);
  out.throw_if_any();

  for (const auto& v : cell_schema().validate(nlohmann::json::parse(doc.dump())))
    out.add(v.pointer, v.message);
  out.throw_if_any();

  cell.name = doc["cell"].get<std::string>();
  cell.description = doc.value("description", "");
  if (doc.contains("frames")) cell.frames = nlohmann::json::parse(doc["frames"].dump());

  for (auto& [name, d] : doc["devices"].items()) {
    DeviceSpec spec;
    spec.name = name;
    spec.type = d["type"].get<std::string>();
    spec.on_fault = d.value("on_fault", "hold") == "abort" ? FaultRule::abort : FaultRule::hold;
    spec.config = nlohmann::json::parse(d.dump());
    cell.devices.push_back(std::move(spec));
  }

  const OJson net = doc["net"].contains("pnml") ? net_from_pnml(doc["net"], file.parent_path(), out) : doc["net"];
  out.throw_if_any();
  for (auto& [name, p] : net["places"].items()) {
    petri::Place place;
    place.name = name;
    place.initial = p.value("tokens", 0u);
    if (p.contains("capacity")) place.capacity = p["capacity"].get<petri::Tokens>();
    PlaceInfo info;
    const std::string kind = p.value("kind", "buffer");
    info.kind = kind == "workpiece" ? PlaceKind::workpiece : kind == "resource" ? PlaceKind::resource : PlaceKind::buffer;
    place.resource = info.kind == PlaceKind::resource;
    info.description = p.value("description", "");
    info.position = position_of(p);
    try {
      cell.net.add_place(std::move(place));
      cell.places.push_back(std::move(info));
    } catch (const petri::NetError& e) {
      out.add("/net/places/" + pointer_token(name), e.what());
    }
  }
  out.throw_if_any();

  for (auto& [name, t] : net["transitions"].items()) {
    const std::string ptr = "/net/transitions/" + pointer_token(name);
    petri::Transition tr;
    tr.name = name;
    tr.priority = t.value("priority", 0);
    bool ok = true;
    auto arcs = [&](const char* member, std::vector<petri::Arc>& into) {
      if (!t.contains(member)) return;
      for (auto& [place, w] : t[member].items()) {
        auto id = cell.net.find_place(place);
        if (!id) {
          out.add(ptr + "/" + member + "/" + pointer_token(place), "no place \"" + place + "\"");
          ok = false;
          continue;
        }
        into.push_back({*id, w.get<petri::Tokens>()});
      }
    };
    arcs("in", tr.in);
    arcs("out", tr.out);
    arcs("inhibit", tr.inhibit);
    arcs("fail", tr.fail_out);

    TransitionInfo info;
    info.description = t.value("description", "");
    info.position = position_of(t);
    if (t.contains("do")) {
      const auto& d = t["do"];
      StepBinding step{d["device"].get<std::string>(), d["instruction"].get<std::string>(),
                       d.contains("args") ? nlohmann::json::parse(d["args"].dump()) : Json::object(),
                       std::nullopt};
      if (t.contains("timeout_s")) step.timeout_s = t["timeout_s"].get<double>();
      if (!cell.find_device(step.device)) {
        out.add(ptr + "/do/device", "no device \"" + step.device + "\"");
        ok = false;
      }
      info.step = std::move(step);
      tr.task = true;
    } else {
      if (t.contains("timeout_s")) out.add(ptr + "/timeout_s", "a timeout needs a task (\"do\")"), ok = false;
      if (t.contains("fail")) out.add(ptr + "/fail", "fail arcs need a task (\"do\")"), ok = false;
    }
    if (t.contains("when")) {
      const auto& w = t["when"];
      EventBinding ev{w["device"].get<std::string>(), w["event"].get<std::string>()};
      if (info.step) {
        out.add(ptr + "/when", "a transition is either a task (\"do\") or waits for an event (\"when\"), not both");
        ok = false;
      }
      if (!cell.find_device(ev.device)) {
        out.add(ptr + "/when/device", "no device \"" + ev.device + "\"");
        ok = false;
      }
      info.when = std::move(ev);
    }
    if (tr.in.empty() && tr.inhibit.empty() && !info.when && ok) {
      out.add(ptr + "/in", "a transition without input arcs would fire forever; give it inputs or a \"when\"");
      ok = false;
    }
    if (!ok) continue;
    try {
      cell.net.add_transition(std::move(tr));
      cell.transitions.push_back(std::move(info));
    } catch (const petri::NetError& e) {
      out.add(ptr, e.what());
    }
  }

  if (net.contains("final")) {
    for (std::size_t i = 0; i < net["final"].size(); ++i) {
      petri::PartialMarking m;
      for (auto& [place, n] : net["final"][i].items()) {
        auto id = cell.net.find_place(place);
        if (!id) {
          out.add("/net/final/" + std::to_string(i) + "/" + pointer_token(place), "no place \"" + place + "\"");
          continue;
        }
        m.tokens.emplace_back(*id, n.get<petri::Tokens>());
      }
      cell.finals.push_back(std::move(m));
    }
  }
  out.throw_if_any();
  return cell;
}

std::vector<Diagnostic> check_bindings(const Cell& cell, const DeviceCheckInput& devices) {
  std::vector<Diagnostic> out;
  const std::string file = cell.file.string();
  for (petri::TransitionId t = 0; t < cell.transitions.size(); ++t) {
    const auto& info = cell.transitions[t];
    if (info.step) {
      auto it = devices.described.find(info.step->device);
      if (it == devices.described.end()) continue;
      const DeviceDescription& d = it->second;
      const InstructionSpec* spec = d.find_instruction(info.step->instruction);
      if (!spec) {
        std::string known;
        for (const auto& i : d.instructions) known += (known.empty() ? "" : ", ") + i.name;
        out.push_back({file, transition_pointer(cell, t, "do/instruction"),
                       "device \"" + info.step->device + "\" (" + d.type + ") has no instruction \"" +
                           info.step->instruction + "\"; it accepts: " + (known.empty() ? "none" : known)});
        continue;
      }
      try {
        JsonSchema schema(spec->args_schema);
        const auto violations = schema.validate(info.step->args);
        for (const auto& v : violations)
          out.push_back({file, transition_pointer(cell, t, "do/args") + v.pointer,
                         "argument of " + info.step->device + "." + spec->name + ": " + v.message});
        if (violations.empty() && devices.check_instruction) {
          if (auto why = devices.check_instruction(info.step->device,
                                                   Instruction{0, info.step->instruction, info.step->args}))
            out.push_back({file, transition_pointer(cell, t, "do/args"),
                           info.step->device + "." + spec->name + " can never be carried out: " + *why});
        }
      } catch (const std::invalid_argument& e) {
        out.push_back({file, transition_pointer(cell, t, "do/instruction"),
                       "device type " + d.type + " declares a bad schema for \"" + spec->name + "\": " + e.what()});
      }
    }
    if (info.when) {
      auto it = devices.described.find(info.when->device);
      if (it == devices.described.end()) continue;
      if (!it->second.declares_event(info.when->event))
        out.push_back({file, transition_pointer(cell, t, "when/event"),
                       "device \"" + info.when->device + "\" (" + it->second.type + ") emits no event \"" +
                           info.when->event + "\""});
    }
  }
  return out;
}

}  // namespace cellvisor::server
