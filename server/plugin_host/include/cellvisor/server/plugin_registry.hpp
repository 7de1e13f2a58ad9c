// Loads device plugins (shared libraries) and creates devices of the types they export.
#pragma once

#include <cellvisor/plugin.hpp>
#include <filesystem>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace cellvisor::server {

// A refused plugin; what() names the file and the reason.
class PluginError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct LoadedPlugin {
  std::filesystem::path file;
  std::string name;
  std::string version;
  std::string sdk_version;
  std::vector<std::string> types;
};

// A device together with the plugin function that must destroy it.
using DevicePtr = std::unique_ptr<Device, void (*)(Device*)>;

class PluginRegistry {
 public:
  PluginRegistry() = default;
  PluginRegistry(const PluginRegistry&) = delete;
  PluginRegistry& operator=(const PluginRegistry&) = delete;
  ~PluginRegistry();

  // Loads one plugin file; throws PluginError for a missing file, a library that does not
  // load, a missing entry symbol, an ABI mismatch (an older plugin is refused with why: it
  // declares no settings schema), a device type another plugin has, or a settings schema that
  // is not one of an object.
  const LoadedPlugin& load(const std::filesystem::path& file);
  // Loads every cellvisor_*.so in each directory. Returns the errors of refused files instead
  // of throwing, so one bad plugin does not hide others; a folder or a file writable by every
  // user is refused. Logs every file considered and why it was not loaded: a missing folder and
  // a .so file of another name (libx.so) as warnings, the rest at debug level.
  std::vector<std::string> load_directories(const std::vector<std::filesystem::path>& dirs);

  bool has_type(const std::string& type) const { return types_.contains(type); }
  std::vector<std::string> types() const;
  const std::vector<LoadedPlugin>& plugins() const { return plugins_; }
  // Which plugin provides a type; throws PluginError if none does.
  const LoadedPlugin& plugin_of(const std::string& type) const;

  // The JSON Schema of a type's settings, as its plugin declared it (plugin.hpp, "Settings").
  const Json& settings_schema(const std::string& type) const;
  // The instructions a type declares before any device is configured, an array of
  // {"name", "description", "args_schema"}; null when only a configured device can tell.
  const Json& type_instructions(const std::string& type) const;

  // Every device type, sorted by name, as plugins.describe and --describe-plugins show it:
  // [{"type", "plugin", "version", "settings_schema", "instructions"}] (instructions null when
  // only a configured device can tell). Only `type` when it is given; an unknown one throws.
  Json describe_types(const std::string& type = "") const;

  // Creates a device; a factory that throws becomes a PluginError naming the type.
  DevicePtr create(const std::string& type) const;

  // The plugin directory of the installation (or build tree) the program runs from:
  // <prefix>/<libdir>/cellvisor/plugins, <prefix> being the parent of the program's bin/.
  static std::vector<std::filesystem::path> default_directories();

 private:
  struct Entry {
    const DeviceType* type;
    std::size_t plugin;
    Json settings_schema;
    Json instructions;
  };
  std::vector<LoadedPlugin> plugins_;
  std::vector<void*> handles_;
  std::map<std::string, Entry> types_;
};

}  // namespace cellvisor::server
