// The plugin entry point (SDK v1). A plugin is a shared library that exports one extern "C"
// function, named by kPluginEntrySymbol, returning a descriptor of the device types it makes:
//
//   #include <cellvisor/plugin.hpp>
//   class Gripper : public cellvisor::Device { ... };
//   CELLVISOR_PLUGIN("my_grippers", "1.0.0", CELLVISOR_DEVICE_TYPE("gripper", Gripper))
//
// The loader checks abi_version before it reads anything else of the descriptor.
#pragma once

#include <cellvisor/device.hpp>
#include <cellvisor/version.hpp>
#include <cstddef>
#include <cstdint>

namespace cellvisor {

// Bumped whenever Device, DeviceContext or the descriptor change incompatibly.
inline constexpr std::uint32_t kPluginAbiVersion = 1;
inline constexpr const char* kPluginEntrySymbol = "cellvisor_plugin_descriptor";

struct DeviceType {
  const char* type;
  Device* (*create)();
  void (*destroy)(Device*);
};

struct PluginDescriptor {
  std::uint32_t abi_version;  // first, always: kPluginAbiVersion of the SDK the plugin built with
  const char* sdk_version;
  const char* name;
  const char* version;
  const DeviceType* types;
  std::size_t type_count;
};

using PluginEntry = const PluginDescriptor* (*)();

}  // namespace cellvisor

#define CELLVISOR_DEVICE_TYPE(type_name, Class)                                   \
  ::cellvisor::DeviceType {                                                       \
    type_name, []() -> ::cellvisor::Device* { return new Class(); },              \
        [](::cellvisor::Device* d) { delete d; }                                  \
  }

#define CELLVISOR_PLUGIN(plugin_name, plugin_version, ...)                                  \
  extern "C" __attribute__((visibility("default"))) const ::cellvisor::PluginDescriptor*   \
  cellvisor_plugin_descriptor() {                                                           \
    static const ::cellvisor::DeviceType types[] = {__VA_ARGS__};                          \
    static const ::cellvisor::PluginDescriptor descriptor{                                  \
        ::cellvisor::kPluginAbiVersion, ::cellvisor::kSdkVersion, plugin_name,              \
        plugin_version, types, sizeof(types) / sizeof(types[0])};                           \
    return &descriptor;                                                                     \
  }
