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
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "cia402_axes.hpp"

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
    reread_ = true;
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
    reread_ = true;
    return true;
  }

  // After a restart, before activation: the drives are read where they stand (AxisGroup::
  // read_standing, which moves nothing) and compared with the instruction's goal. Every axis
  // within its window of the goal: done. In Profile Position, every drive standing at a target
  // that is not this instruction's: its target never reached the drive, so it never started.
  // Anything else, or a bus or drive that does not answer: unknown, with the reason logged.
  void query_outcome(const Instruction& instruction, OutcomeAnswer answer) override {
    const std::string step =
        "step " + std::to_string(instruction.id) + " (" + instruction.name + ")";
    auto unknown = [this, step, answer](const std::string& why) {
      ctx_->logger().warn(step + ": outcome unknown, the operator decides: " + why);
      QueriedOutcome q;
      q.message = why;
      answer(std::move(q));
    };
    if (!group_) return unknown("the device is not configured");
    if (group_->simulated_drives())
      return unknown("its drives are simulated in this process and started again with it");
    const Goal goal = goal_of(instruction);
    if (!goal.why.empty()) return unknown(goal.why);
    const auto limit =
        std::chrono::milliseconds(group_->master_heartbeat_timeout_ms()) + std::chrono::seconds(2);
    group_->read_standing(
        [this, step, instruction, goal, answer, unknown](const canopen::Status& s,
                                                         std::vector<AxisReading> axes) {
          if (!s) return unknown("the drives cannot be read: " + s.message);
          bool at_goal = true, before = mode() == canopen::cia402::Mode::profile_position;
          std::string where;
          for (std::size_t i = 0; i < axes.size(); ++i) {
            const auto& a = axes[i];
            const std::int64_t window =
                goal.window[i] ? goal.window[i] : a.window.value_or(kDefaultWindow);
            const auto off = [](std::int64_t x, std::int64_t y) { return x > y ? x - y : y - x; };
            if (off(a.position, goal.counts[i]) > window) at_goal = false;
            if (a.target == goal.counts[i] || off(a.position, a.target) > window) before = false;
            where += (where.empty() ? "" : "; ") + group_->axis(i).name + " at " +
                     std::to_string(a.position) + ", goal " + std::to_string(goal.counts[i]) +
                     ", drive's target " + std::to_string(a.target);
          }
          QueriedOutcome q;
          if (at_goal) {
            q.kind = QueriedOutcome::Kind::done;
            q.result = result_at(instruction, axes);
            q.result["resumed_from"] = "the drives' measured positions";
            ctx_->logger().info(step + ": done, every axis stands at its goal (" + where + ")");
          } else if (before) {
            q.kind = QueriedOutcome::Kind::not_started;
            q.message = "its target never reached the drive, which stands at its previous one (" +
                        where + ")";
            ctx_->logger().info(step + ": not started: " + q.message);
          } else {
            return unknown("the axes stand neither at the goal nor where it began (" + where + ")");
          }
          answer(std::move(q));
        },
        limit);
  }

 protected:
  // The arguments checked, and `job`'s own fields filled, before the device's state is looked at;
  // a refusal (unknown instruction, bad arguments, a target out of range) is returned.
  virtual std::optional<Outcome> accept(const Instruction& instruction, J& job) = 0;
  // The running instruction may move: every axis is enabled in mode(). `gen` is current until
  // the instruction ends or is stopped.
  virtual void begin(std::uint64_t gen) = 0;
  virtual canopen::cia402::Mode mode() const = 0;

  // Where an instruction leaves every axis, in increments, and the window (increments; 0: the
  // drive's position window 0x6067) within which an axis counts as there; or why where the axes
  // stand cannot tell whether it was carried out (`why` set).
  struct Goal {
    std::vector<std::int32_t> counts;
    std::vector<std::uint32_t> window;
    std::string why;
  };
  virtual Goal goal_of(const Instruction& instruction) const = 0;
  // The result a completion of `instruction` would have carried, from where the axes stand.
  virtual Json result_at(const Instruction& instruction,
                         const std::vector<AxisReading>& axes) const = 0;
  // A drive without a position window (0x6067) and a plugin without a tolerance of its own.
  static constexpr std::int64_t kDefaultWindow = 10;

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
    if (axes_enabled()) return begin_fresh(gen);
    // After a quick stop the drives are switched off: enable them again, from where they stand.
    group_->enable(mode(), [this, gen](const canopen::Status& s) {
      if (!current(gen)) return;
      if (!s) return finish(s.code, s.message);
      begin_fresh(gen);
    });
  }

  // The first motion after a bring-up (a resume among them) or a reset reads where the axes
  // stand from the drives (0x6064 by SDO) and makes that the CSP set-point before anything is
  // planned: no trajectory starts from, and no set-point goes towards, a stale position.
  void begin_fresh(std::uint64_t gen) {
    if (!reread_) return begin(gen);
    group_->refresh_positions([this, gen](const canopen::Status& s) {
      if (!current(gen)) return;
      if (!s) return finish(s.code, s.message);
      reread_ = false;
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
  bool reread_ = true;  // positions to be read from the drives before the next motion
  std::string fault_;
};

}  // namespace cellvisor::axes
