// A plugin built against the SDK before device types declared their settings schemas (ABI 3):
// the loader must refuse it, saying why.
#include "common.hpp"

extern "C" __attribute__((visibility("default"))) const cellvisor::PluginDescriptor*
cellvisor_plugin_descriptor() {
  static const cellvisor::DeviceType types[] = {CELLVISOR_DEVICE_TYPE("old", EchoDevice)};
  static const cellvisor::PluginDescriptor d{3,     "0.9.0", "test_old_abi", "1.0.0",
                                             types, 1,       nullptr};
  return &d;
}
