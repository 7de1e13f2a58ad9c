#include <cellvisor/server/device_settings.hpp>
#include <cellvisor/server/json_schema.hpp>
#include <stdexcept>

namespace cellvisor::server {

const std::vector<std::string>& common_device_keys() {
  static const std::vector<std::string> keys{"type", "description", "on_fault", "host"};
  return keys;
}

Json effective_settings_schema(const Json& schema) {
  Json s = schema;
  s["type"] = "object";
  if (!s.contains("additionalProperties") && !s.contains("patternProperties"))
    s["additionalProperties"] = false;
  if (!s.contains("properties") || !s["properties"].is_object()) s["properties"] = Json::object();
  // Any value here: the cell schema has checked these already and says so in its own words.
  for (const auto& k : common_device_keys())
    if (!s["properties"].contains(k)) s["properties"][k] = Json::object();
  return s;
}

namespace {

bool is_common(const std::string& pointer) {
  for (const auto& k : common_device_keys())
    if (pointer == "/" + k || pointer.rfind("/" + k + "/", 0) == 0) return true;
  return false;
}

// Fills each absent member that has a default, then descends into the members present.
void fill_defaults(Json& value, const Json& schema) {
  if (!value.is_object() || !schema.is_object()) return;
  auto props = schema.find("properties");
  if (props == schema.end() || !props->is_object()) return;
  for (auto& [name, sub] : props->items()) {
    if (!sub.is_object()) continue;
    if (!value.contains(name)) {
      if (auto d = sub.find("default"); d != sub.end()) value[name] = *d;
      continue;
    }
    fill_defaults(value[name], sub);
  }
}

}  // namespace

CheckedSettings check_device_settings(const std::string& file, const DeviceSpec& spec,
                                      const Json& schema) {
  CheckedSettings out{spec.config, {}};
  const std::string ptr = "/devices/" + pointer_token(spec.name);
  const Json effective = effective_settings_schema(schema);
  std::vector<SchemaViolation> violations;
  try {
    violations = JsonSchema(effective).validate(spec.config);
  } catch (const std::invalid_argument& e) {
    out.diagnostics.push_back(
        {file, ptr + "/type",
         "device type " + spec.type + " declares a bad settings schema: " + e.what()});
    return out;
  }
  for (const auto& v : violations) {
    if (is_common(v.pointer)) continue;
    std::string message = v.message;
    // The schema's words are about members; in a device they are its settings.
    for (const char* from : {"unknown member", "missing required member"})
      if (message.rfind(from, 0) == 0)
        message = std::string(from).replace(std::string(from).find("member"), 6, "setting") +
                  message.substr(std::string(from).size());
    out.diagnostics.push_back({file, ptr + v.pointer, std::move(message)});
  }
  if (out.diagnostics.empty()) fill_defaults(out.config, effective);
  return out;
}

}  // namespace cellvisor::server
