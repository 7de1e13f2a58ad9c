// The plugin entry point (SDK v2). A plugin is a shared library that exports one extern "C"
// function, named by kPluginEntrySymbol, returning a descriptor of the device types it makes:
//
//   #include <cellvisor/plugin.hpp>
//   class Gripper : public cellvisor::Device {
//    public:
//     static cellvisor::Json settings_schema();  // the JSON Schema of its settings, first
//     ...
//   };
//   CELLVISOR_PLUGIN("my_grippers", "1.0.0", CELLVISOR_DEVICE_TYPE("gripper", Gripper))
//
// The loader checks abi_version before it reads anything else of the descriptor.
//
// Settings. Every device type declares the JSON Schema (draft 7) of its settings: the members of
// its object in the cell file besides the ones every device has (type, description, on_fault, host),
// which belong to the loader. The loader validates each device's settings against it before
// configure() and reports every mistake of every device at once (an unknown key with the closest
// known one, a wrong type, a value out of range, a missing required setting, a value not in an
// enum), and fills in each missing setting that has a "default", so configure() reads values
// without checking them again. What a schema cannot say (a station outside the stroke, one
// setting longer than another) configure() still refuses with ConfigError. A schema without
// "additionalProperties" is closed: a key it does not name is a mistake.
//
// A type may also declare, before any device is configured, the instructions every device of it
// accepts (static std::vector<InstructionSpec> instructions()); cellvisord --describe-plugins and
// the API's plugins.describe show them. describe() still says what a configured device accepts.
//
// One Asio for the whole process. A device runs its timers and sockets on the supervisor's
// io_context, so the Asio code compiled into the plugin and the Asio code of the host that runs
// the io_context must share Asio's per-thread state (the scheduler's call stack, kept in
// template statics of the header-only library). The C++ ABI gives a process one copy of such
// an entity only when every copy has default visibility and the host exports its own: so a
// plugin is built without hidden visibility (cellvisor_add_plugin does this), the programs
// that load plugins are linked with --export-dynamic (cellvisor::plugin_host carries it), and
// the loader asks each plugin, through shares_host_asio, whether it sees the host's state,
// refusing it with words when it does not. A plugin with a private copy would crash the host
// the first time a socket operation completes.
#pragma once

#include <boost/asio/io_context.hpp>
#include <cellvisor/device.hpp>
#include <cellvisor/version.hpp>
#include <concepts>
#include <cstddef>
#include <cstdint>

namespace cellvisor {

// Bumped whenever Device, DeviceContext or the descriptor change incompatibly.
// 2: the descriptor gained shares_host_asio.
// 3: Device gained query_outcome().
// 4: DeviceType gained settings_schema and instructions; the loader validates settings.
// 5: query_outcome() takes the instruction (id, name, args) and answers through a callback, so
//    a device can ask its hardware (a drive's position) before it answers.
// 6: DeviceDescription gained `model`, what a viewer draws (device.model in the API).
inline constexpr std::uint32_t kPluginAbiVersion = 6;
inline constexpr const char* kPluginEntrySymbol = "cellvisor_plugin_descriptor";

struct DeviceType {
  const char* type;
  Device* (*create)();
  void (*destroy)(Device*);
  // The JSON Schema (draft 7) of a device's settings; an object schema.
  Json (*settings_schema)();
  // The instructions every device of the type accepts, as InstructionSpec objects
  // ({"name", "description", "args_schema"}) in an array; null when only a configured device
  // can tell (its instructions come from its settings).
  Json (*instructions)();
};

namespace detail {
template <class Class>
Json type_instructions() {
  if constexpr (requires { Class::instructions(); }) {
    Json out = Json::array();
    for (const InstructionSpec& i : Class::instructions())
      out.push_back(
          {{"name", i.name}, {"description", i.description}, {"args_schema", i.args_schema}});
    return out;
  } else {
    return nullptr;
  }
}
}  // namespace detail

struct PluginDescriptor {
  std::uint32_t abi_version;  // first, always: kPluginAbiVersion of the SDK the plugin built with
  const char* sdk_version;
  const char* name;
  const char* version;
  const DeviceType* types;
  std::size_t type_count;
  // Called by the loader from a handler that `io` is running on this thread: true when the
  // plugin's Asio sees that (the process has one Asio), false when it has a copy of its own.
  bool (*shares_host_asio)(boost::asio::io_context& io);
};

using PluginEntry = const PluginDescriptor* (*)();

}  // namespace cellvisor

// Class declares `static cellvisor::Json settings_schema()`, and may declare
// `static std::vector<cellvisor::InstructionSpec> instructions()`.
#define CELLVISOR_DEVICE_TYPE(type_name, Class)                                         \
  ::cellvisor::DeviceType {                                                             \
    type_name, []() -> ::cellvisor::Device* { return new Class(); },                    \
        [](::cellvisor::Device* d) { delete d; },                                       \
        []() -> ::cellvisor::Json {                                                     \
          static_assert(                                                                \
              requires {                                                                \
                { Class::settings_schema() } -> std::convertible_to<::cellvisor::Json>; \
              },                                                                        \
              "a device class declares static cellvisor::Json settings_schema() "       \
              "(docs/plugin-guide.md, \"Settings\")");                                  \
          return Class::settings_schema();                                              \
        },                                                                              \
        &::cellvisor::detail::type_instructions<Class>                                  \
  }

#define CELLVISOR_PLUGIN(plugin_name, plugin_version, ...)                                  \
  extern "C" __attribute__((visibility("default"))) const ::cellvisor::PluginDescriptor*   \
  cellvisor_plugin_descriptor() {                                                           \
    static const ::cellvisor::DeviceType types[] = {__VA_ARGS__};                          \
    static const ::cellvisor::PluginDescriptor descriptor{                                  \
        ::cellvisor::kPluginAbiVersion, ::cellvisor::kSdkVersion, plugin_name,              \
        plugin_version, types, sizeof(types) / sizeof(types[0]),                            \
        /* a lambda, so the plugin's own Asio answers, never an exported copy */            \
        [](::boost::asio::io_context& io) { return io.get_executor().running_in_this_thread(); }}; \
    return &descriptor;                                                                     \
  }
