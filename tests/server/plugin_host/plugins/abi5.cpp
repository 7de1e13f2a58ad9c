// A plugin built against the SDK before DeviceDescription carried a model (ABI 5): its
// DeviceDescription has another layout, so the loader must refuse it, saying why.
#include "common.hpp"

extern "C" __attribute__((visibility("default"))) const cellvisor::PluginDescriptor*
cellvisor_plugin_descriptor() {
  static const cellvisor::DeviceType types[] = {CELLVISOR_DEVICE_TYPE("abi5", EchoDevice)};
  static const cellvisor::PluginDescriptor d{5,     "0.9.0", "test_abi5", "1.0.0",
                                             types, 1,       nullptr};
  return &d;
}
