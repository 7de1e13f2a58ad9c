#include "describe.hpp"

#include <algorithm>
#include <sstream>

namespace cellvisor::server {

namespace {

using nlohmann::json;

// "integer 1..127", "number > 0, <= 1000", "\"hold\" | \"abort\"", "object".
std::string kind_of(const json& s) {
  std::string k;
  if (auto e = s.find("enum"); e != s.end() && e->is_array()) {
    for (const auto& v : *e) k += (k.empty() ? "" : " | ") + v.dump();
    return k;
  }
  if (auto t = s.find("type"); t != s.end()) {
    if (t->is_string())
      k = t->get<std::string>();
    else if (t->is_array())
      for (const auto& v : *t) k += (k.empty() ? "" : " or ") + v.get<std::string>();
  }
  std::vector<std::string> bounds;
  auto bound = [&](const char* key, const char* op) {
    if (auto b = s.find(key); b != s.end() && b->is_number())
      bounds.push_back(std::string(op) + b->dump());
  };
  bound("exclusiveMinimum", "> ");
  bound("minimum", ">= ");
  bound("exclusiveMaximum", "< ");
  bound("maximum", "<= ");
  for (std::size_t i = 0; i < bounds.size(); ++i) k += (i ? ", " : " ") + bounds[i];
  return k.empty() ? "any" : k;
}

}  // namespace

std::string describe_types_text(const json& types) {
  std::ostringstream o;
  for (const auto& t : types) {
    o << t.value("type", "") << " (plugin " << t.value("plugin", "") << " "
      << t.value("version", "") << ")\n  settings (besides type, description, on_fault, host):\n";
    const json& schema = t["settings_schema"];
    std::vector<std::string> required;
    if (auto r = schema.find("required"); r != schema.end() && r->is_array())
      for (const auto& n : *r) required.push_back(n.get<std::string>());
    const json props = schema.value("properties", json::object());
    std::size_t width = 0;
    for (auto& [name, sub] : props.items()) width = std::max(width, name.size());
    if (props.empty()) o << "    none\n";
    for (auto& [name, sub] : props.items()) {
      o << "    " << name << std::string(width - name.size() + 2, ' ') << kind_of(sub);
      if (std::find(required.begin(), required.end(), name) != required.end()) o << ", required";
      if (auto d = sub.find("default"); d != sub.end()) o << ", default " << d->dump();
      if (auto d = sub.find("description"); d != sub.end() && d->is_string())
        o << ": " << d->get<std::string>();
      o << "\n";
    }
    o << "  instructions:\n";
    const json& instructions = t["instructions"];
    if (!instructions.is_array()) {
      o << "    declared by each device's settings\n";
    } else {
      if (instructions.empty()) o << "    none\n";
      for (const auto& i : instructions)
        o << "    " << i.value("name", "") << ": " << i.value("description", "") << "\n      args "
          << i.value("args_schema", json::object()).dump() << "\n";
    }
  }
  return o.str();
}

}  // namespace cellvisor::server
