// A device that gets stuck or crashes on purpose, for the watchdog's and the device hosts'
// tests. Its configuration:
//   "stall": "execute"  execute() of "work" loops forever (a busy loop, as a plugin with a bug)
//            "status"   status() blocks forever (as a plugin waiting for a lock that never comes)
//            "segfault" execute() of "work" writes through a null pointer (SIGSEGV)
//            "abort"    execute() of "work" calls std::abort() (SIGABRT)
//            "none"     neither (the default)
//   "once": a file (relative to the cell) created just before the device stalls or crashes; while
//           it exists the device does neither, so a restarted host (a new process, its call
//           count back at 0) works
//   "stall_on": which call of "work" stalls (1 = the first, the default)
//   "duration_s": how long a "work" that does not stall takes, on the device's clock (0.05);
//                 0 completes it inside execute()
//   "log": a file that gets one line per call into the device ("execute 3 on dev:spinner", the
//          last words naming the thread it ran on; "emergency_stop"), so a test sees which calls
//          reached it, on which thread, and which never did
#include <pthread.h>

#include <atomic>
#include <cellvisor/plugin.hpp>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <memory>
#include <string>
#include <thread>

using cellvisor::Json;

namespace {

std::atomic<bool> g_never{false};  // nothing sets it: the stalls are for ever

class StallDevice final : public cellvisor::Device {
 public:
  ~StallDevice() override {
    if (log_) std::fclose(log_);
  }
  static Json settings_schema() {
    return {{"type", "object"},
            {"properties",
             {{"stall",
               {{"enum", {"none", "execute", "status", "segfault", "abort"}}, {"default", "none"}}},
              {"once", {{"type", "string"}}},
              {"stall_on", {{"type", "integer"}, {"minimum", 1}, {"default", 1}}},
              {"duration_s", {{"type", "number"}, {"minimum", 0}, {"default", 0.05}}},
              {"log", {{"type", "string"}}}}}};
  }
  void configure(const Json& config, cellvisor::DeviceContext& ctx) override {
    ctx_ = &ctx;
    stall_ = config.at("stall").get<std::string>();
    stall_on_ = config.at("stall_on").get<int>();
    duration_s_ = config.at("duration_s").get<double>();
    if (config.contains("once")) once_ = ctx.resolve_path(config["once"].get<std::string>());
    if (config.contains("log"))
      log_ = std::fopen(ctx.resolve_path(config["log"].get<std::string>()).c_str(), "a");
    note("configure");
  }
  cellvisor::DeviceDescription describe() const override {
    return {"stall", {{"work", "works for duration_s, or stalls", {{"type", "object"}}}}, {}};
  }
  void activate() override { note("activate"); }
  void deactivate() override { note("deactivate"); }
  void execute(cellvisor::Instruction i, cellvisor::Completion done) override {
    const int call = ++calls_;
    char thread[16] = {};
    pthread_getname_np(pthread_self(), thread, sizeof thread);
    note("execute " + std::to_string(call) + " on " + thread);
    if (call == stall_on_ && stall_ != "none" && stall_ != "status" && arm()) {
      if (stall_ == "execute")
        while (!g_never.load(std::memory_order_relaxed)) std::this_thread::yield();
      if (stall_ == "segfault") {
        volatile int* nowhere = nullptr;
        *nowhere = call;
      }
      if (stall_ == "abort") std::abort();
    }
    if (duration_s_ <= 0) {
      done(cellvisor::Outcome::success());
      return;
    }
    auto timer = std::make_unique<cellvisor::Timer>(ctx_->clock(), ctx_->executor());
    timer->start_after(cellvisor::from_seconds(duration_s_), [this, id = i.id] {
      auto node = running_.extract(id);
      if (!node.empty()) node.mapped().done(cellvisor::Outcome::success());
    });
    running_.emplace(i.id, Run{std::move(done), std::move(timer)});
  }
  void cancel(cellvisor::InstructionId id) override {
    note("cancel");
    finish(id, "cancelled");
  }
  void emergency_stop() override {
    note("emergency_stop");
    while (!running_.empty()) finish(running_.begin()->first, "emergency_stop");
  }
  Json status() const override {
    if (stall_ == "status") {
      while (!g_never.load()) std::this_thread::sleep_for(std::chrono::seconds(1));
    }
    return {{"calls", calls_}, {"running", running_.size()}};
  }

 private:
  struct Run {
    cellvisor::Completion done;
    std::unique_ptr<cellvisor::Timer> timer;
  };
  void finish(cellvisor::InstructionId id, const char* code) {
    auto node = running_.extract(id);
    if (!node.empty())
      node.mapped().done(cellvisor::Outcome::failure(code, std::string("work ") + code));
  }
  // False when the once file says it happened already; otherwise creates it.
  bool arm() {
    if (once_.empty()) return true;
    if (std::filesystem::exists(once_)) return false;
    std::FILE* f = std::fopen(once_.c_str(), "w");
    if (f) std::fclose(f);
    return true;
  }
  void note(const std::string& line) {
    if (!log_) return;
    std::fprintf(log_, "%s\n", line.c_str());
    std::fflush(log_);
  }

  cellvisor::DeviceContext* ctx_ = nullptr;
  std::string stall_;
  int stall_on_ = 1;
  double duration_s_ = 0.05;
  int calls_ = 0;
  std::FILE* log_ = nullptr;
  std::filesystem::path once_;
  std::map<cellvisor::InstructionId, Run> running_;
};

}  // namespace

CELLVISOR_PLUGIN("test_stall", "1.0.0", CELLVISOR_DEVICE_TYPE("stall", StallDevice))
