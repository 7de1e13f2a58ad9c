// A minimal device for the plugin loader's tests.
#pragma once
#include <cellvisor/plugin.hpp>

class EchoDevice : public cellvisor::Device {
 public:
  // Takes any setting: the loader's tests give it what they need.
  static cellvisor::Json settings_schema() {
    return {{"type", "object"}, {"additionalProperties", true}};
  }
  void configure(const cellvisor::Json& config, cellvisor::DeviceContext&) override {
    config_ = config;
  }
  cellvisor::DeviceDescription describe() const override {
    return {"echo", {{"echo", "returns its arguments", {{"type", "object"}}}}, {}};
  }
  void execute(cellvisor::Instruction i, cellvisor::Completion done) override {
    done(cellvisor::Outcome::success(i.args));
  }
  void cancel(cellvisor::InstructionId) override {}
  void emergency_stop() override {}

 protected:
  cellvisor::Json config_;
};
