// A device whose settings schema has defaults at two depths, an enum and a required setting;
// its status() is the configuration configure() was given, so a test sees what the loader filled.
#include "common.hpp"

class SettingsDevice : public EchoDevice {
 public:
  static cellvisor::Json settings_schema() {
    return {{"type", "object"},
            {"required", {"mode"}},
            {"properties",
             {{"mode", {{"enum", {"fast", "careful"}}, {"description", "how it works"}}},
              {"speed", {{"type", "number"}, {"minimum", 0}, {"maximum", 10}, {"default", 2.5}}},
              {"label", {{"type", "string"}}},
              {"limits",
               {{"type", "object"},
                {"properties",
                 {{"low", {{"type", "integer"}, {"default", -1}}},
                  {"high", {{"type", "integer"}, {"default", 1}}}}},
                {"additionalProperties", false}}}}}};
  }
  static std::vector<cellvisor::InstructionSpec> instructions() {
    return {{"echo", "returns its arguments", {{"type", "object"}}}};
  }
  cellvisor::Json status() const override { return config_; }
};

// A type whose schema is not a JSON Schema valijson can read (a "minimum" that is a string).
class BadSchemaDevice : public EchoDevice {
 public:
  static cellvisor::Json settings_schema() {
    return {{"type", "object"},
            {"properties", {{"speed", {{"type", "number"}, {"minimum", "zero"}}}}}};
  }
};

CELLVISOR_PLUGIN("test_settings", "1.0.0", CELLVISOR_DEVICE_TYPE("settings", SettingsDevice),
                 CELLVISOR_DEVICE_TYPE("bad_schema", BadSchemaDevice))
