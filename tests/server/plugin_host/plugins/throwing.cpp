// Devices that throw from their methods: the host must turn that into a device fault.
#include <stdexcept>

#include "common.hpp"

class ThrowingDevice : public EchoDevice {
 public:
  cellvisor::DeviceDescription describe() const override {
    return {"throwing", {{"explode", "throws", {{"type", "object"}}}}, {}};
  }
  void execute(cellvisor::Instruction, cellvisor::Completion) override {
    throw std::runtime_error("servo amplifier on fire");
  }
};

class UnbuildableDevice : public EchoDevice {
 public:
  UnbuildableDevice() { throw std::runtime_error("no memory for you"); }
};

CELLVISOR_PLUGIN("test_throwing", "1.0.0", CELLVISOR_DEVICE_TYPE("throwing", ThrowingDevice),
                 CELLVISOR_DEVICE_TYPE("unbuildable", UnbuildableDevice))
