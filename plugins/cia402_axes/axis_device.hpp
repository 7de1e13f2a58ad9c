// The instruction bookkeeping the CANopen device plugins share, around an AxisGroup: one
// instruction at a time, started once every axis is up and no stop is under way (re-enabling
// the axes after a quick stop); cancel, emergency stop and a fault quick-stop every axis; a
// generation number bumped by every stop and every end drops the late callbacks of an
// instruction that is over.
//
// A plugin derives from AxisDevice<ItsJob>, where ItsJob extends Job with what the plugin keeps
// while an instruction runs, and provides accept() (refusing bad arguments before anything
// happens), begin() (the axes are enabled: start moving) and the mode its axes run in.
#pragma once

#include <cellvisor/device.hpp>

#include "cia402_axes.hpp"

#include <memory>
#include <optional>
#include <string>

namespace cellvisor::axes {

struct Job {
  InstructionId id = 0;
  std::string name;
  Json args;
  Completion done;
  TimePoint started_at{};
  bool started = false;  // begin() was reached, or the axes are being enabled for it
};

template <class J>
class AxisDevice : public Device {
 public:
  void activate() override {
    active_ = true;
    faulted_ = false;
    ready_ = false;
    const auto activation = ++activation_;
    group_->bring_up(mode(), [this, activation](const canopen::Status& s) {
      if (activation != activation_) return;
      if (!s) return report_fault(s.code, "activation failed: " + s.message);
      ready_ = true;
      start_if_waiting();
    });
  }

  void deactivate() override {
    active_ = false;
    ready_ = false;
    ++activation_;
    group_->set_fault_reporting(false);
    finish("cancelled", "device deactivated");
    group_->disable([](const canopen::Status&) {});
  }

  void execute(Instruction instruction, Completion done) override {
    J job;
    if (auto refusal = accept(instruction, job)) return done(std::move(*refusal));
    const std::string& me = ctx_->name();
    if (stopped_) return done(Outcome::failure("emergency_stop", me + " is emergency-stopped"));
    if (faulted_) return done(Outcome::failure("device_fault", me + " is in fault: " + fault_));
    if (!active_) return done(Outcome::failure("inactive", me + " is not active"));
    if (running_)
      return done(Outcome::failure("busy", me + " is already running " + running_->name + " (instruction " +
                                               std::to_string(running_->id) + ")"));
    job.id = instruction.id;
    job.name = std::move(instruction.name);
    job.args = std::move(instruction.args);
    job.done = std::move(done);
    job.started_at = ctx_->clock().now();
    running_ = std::move(job);
    start_if_waiting();
  }

  void cancel(InstructionId id) override {
    if (!running_ || running_->id != id) return;
    finish("cancelled", "cancelled by the supervisor");
    stop_axes();
  }

  void emergency_stop() override {
    try {
      stopped_ = true;
      finish("emergency_stop", "emergency stop");
      stop_axes();
    } catch (...) {
      // Nothing may escape an emergency stop; the drives' own reaction stands.
    }
  }

  bool reset_fault() override {
    stopped_ = false;
    faulted_ = false;
    fault_.clear();
    return true;
  }

 protected:
  // The arguments checked, and `job`'s own fields filled, before the device's state is looked at;
  // a refusal (unknown instruction, bad arguments, a target out of range) is returned.
  virtual std::optional<Outcome> accept(const Instruction& instruction, J& job) = 0;
  // The running instruction may move: every axis is enabled in mode(). `gen` is current until
  // the instruction ends or is stopped.
  virtual void begin(std::uint64_t gen) = 0;
  virtual canopen::cia402::Mode mode() const = 0;

  // Called from configure() with the device's axes.
  void set_group(DeviceContext& ctx, std::unique_ptr<AxisGroup> group) {
    ctx_ = &ctx;
    group_ = std::move(group);
    group_->on_fault([this](const canopen::Status& s) { report_fault(s.code, s.message); });
  }

  // The running instruction's generation, and whether `gen` is still it.
  std::uint64_t generation() const { return generation_; }
  bool current(std::uint64_t gen) const { return gen == generation_ && running_.has_value(); }

  void succeed(Json result) {
    if (!running_) return;
    auto r = std::move(*running_);
    running_.reset();
    ++generation_;
    r.done(Outcome::success(std::move(result)));
  }

  void finish(const std::string& code, const std::string& message) {
    if (!running_) return;
    auto r = std::move(*running_);
    running_.reset();
    ++generation_;
    r.done(Outcome::failure(code, message));
  }

  void report_fault(const std::string& code, const std::string& message) {
    if (faulted_) return;
    faulted_ = true;
    ready_ = false;
    fault_ = message;
    // The cause before its consequence: the supervisor learns of the fault before the instruction
    // it ends fails, so the cell holds naming the fault, and the fault is recorded before Held.
    ctx_->fault(code, message);
    finish("device_fault", message);
    // The other axes stop too: a fault of one must not leave the others following a path.
    stop_axes();
  }

  // ready, emergency_stopped and fault, for status().
  Json base_status() const {
    Json s = {{"ready", ready_}, {"emergency_stopped", stopped_}};
    if (!fault_.empty()) s["fault"] = fault_;
    return s;
  }

  DeviceContext* ctx_ = nullptr;
  std::unique_ptr<AxisGroup> group_;
  std::optional<J> running_;

 private:
  bool axes_enabled() const {
    for (std::size_t i = 0; i < group_->size(); ++i) {
      const auto& d = group_->drive(i);
      if (d.state() != canopen::cia402::State::operation_enabled) return false;
      if (mode() == canopen::cia402::Mode::cyclic_sync_position && !d.csp_active()) return false;
    }
    return true;
  }

  void start_if_waiting() {
    if (!running_ || running_->started || !ready_ || stopping_ || faulted_ || stopped_) return;
    running_->started = true;
    const auto gen = ++generation_;
    if (axes_enabled()) return begin(gen);
    // After a quick stop the drives are switched off: enable them again, from where they stand.
    group_->enable(mode(), [this, gen](const canopen::Status& s) {
      if (!current(gen)) return;
      if (!s) return finish(s.code, s.message);
      begin(gen);
    });
  }

  void stop_axes() {
    ++generation_;
    if (!group_ || !group_->open()) return;
    stopping_ = true;
    group_->quick_stop([this](const canopen::Status& s) {
      stopping_ = false;
      if (!s) ctx_->logger().warn("quick stop: " + s.message);
      start_if_waiting();
    });
  }

  std::uint64_t generation_ = 0;
  std::uint64_t activation_ = 0;  // a bring-up overtaken by deactivate() or a new activate() is dropped
  bool active_ = false, ready_ = false, stopping_ = false, stopped_ = false, faulted_ = false;
  std::string fault_;
};

}  // namespace cellvisor::axes
