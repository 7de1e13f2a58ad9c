// A plugin built against a future SDK: its descriptor carries another ABI version.
#include "common.hpp"

extern "C" __attribute__((visibility("default"))) const cellvisor::PluginDescriptor*
cellvisor_plugin_descriptor() {
  static const cellvisor::DeviceType types[] = {CELLVISOR_DEVICE_TYPE("future", EchoDevice)};
  static const cellvisor::PluginDescriptor d{
      cellvisor::kPluginAbiVersion + 1, "99.0.0", "test_wrong_abi", "1.0.0", types, 1, nullptr};
  return &d;
}
