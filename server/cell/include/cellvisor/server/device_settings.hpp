// A device's settings checked against the JSON Schema its type declares (plugin.hpp, "Settings"),
// before the plugin's configure() sees them.
#pragma once

#include <cellvisor/server/cell.hpp>
#include <cellvisor/server/diagnostic.hpp>
#include <string>
#include <vector>

namespace cellvisor::server {

// The members every device has, whatever its type: the loader's, checked by the cell schema
// (cells/cell.schema.json), never by a plugin's settings schema.
const std::vector<std::string>& common_device_keys();

struct CheckedSettings {
  Json config;                          // the device's object with every default filled in
  std::vector<Diagnostic> diagnostics;  // every mistake, located in the cell file
};

// Validates spec.config against `schema` (the type's settings schema; the common keys are
// allowed beside its own, and a schema that says nothing of "additionalProperties" is closed).
// Every violation becomes a diagnostic at /devices/<name>/...; unknown keys name the closest
// setting. With no mistake, config is spec.config with each missing setting that has a default
// (at any depth of nested objects) filled in.
CheckedSettings check_device_settings(const std::string& file, const DeviceSpec& spec,
                                      const Json& schema);

// The schema as the loader applies it: the type's own with the common keys beside its settings.
Json effective_settings_schema(const Json& schema);

}  // namespace cellvisor::server
