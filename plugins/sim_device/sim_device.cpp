// sim_device: the cheapest way to model any device. Its instructions, their durations and
// failures, and the events it emits are all declared in its configuration:
//
//   "press": { "type": "sim_device", "seed": 7,
//              "instructions": {
//                "close": { "duration_s": 2.5, "fault_rate": 0.01, "fault_code": "bus" },
//                "form":  { "duration_s": {"min": 8, "max": 12}, "failure_rate": 0.02,
//                           "args": { "type": "object", "properties": {"force_kN": {"type":
//                           "number"}} } } },
//              "events": { "part_seen": { "period_s": 30, "count": 4 } },
//              "log": "press.log" }
//
// "log" (optional, relative to the cell file) is the device's own record of what it executed:
// one JSON line per instruction it starts and per instruction it ends (done, failed,
// cancelled), appended and written out before the completion is reported. query_outcome()
// answers from it after a restart of cellvisord.
// Durations run on the cell's clock, so in virtual time a cell of sim_devices is a simulation.
#include <fcntl.h>
#include <unistd.h>

#include <cellvisor/plugin.hpp>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <map>
#include <random>
#include <set>

namespace {

using cellvisor::ConfigError;
using cellvisor::Json;

struct InstructionModel {
  cellvisor::InstructionSpec spec;
  double min_s = 0, max_s = 0;
  double failure_rate = 0;
  std::set<std::uint64_t> fail_on;             // 1-based call numbers that fail
  std::set<std::uint64_t> fault_on;            // 1-based call numbers that raise a device fault
  double fault_rate = 0;                       // probability that a call raises a device fault
  std::string fault_code = "simulated_fault";  // the code of the fault raised
  std::string emit;                            // event emitted when the instruction completes
  std::uint64_t calls = 0;
};

struct EventModel {
  std::string name;
  std::string description;
  double period_s = 0;
  std::uint64_t count = 0;  // 0: unlimited
  std::uint64_t emitted = 0;
};

std::set<std::uint64_t> calls_of(const Json& j) {
  std::set<std::uint64_t> out;
  for (const auto& n : j) out.insert(n.get<std::uint64_t>());
  return out;
}

class SimDevice final : public cellvisor::Device {
 public:
  static Json settings_schema() {
    const Json seconds = {{"type", "number"}, {"minimum", 0}};
    const Json calls = {{"type", "array"},
                        {"items", {{"type", "integer"}, {"minimum", 1}}},
                        {"description", "call numbers, 1 for the first call"}};
    const Json instruction = {
        {"type", "object"},
        {"required", {"duration_s"}},
        {"properties",
         {{"description", {{"type", "string"}}},
          {"args",
           {{"type", "object"}, {"description", "JSON Schema of the instruction's arguments"}}},
          {"duration_s",
           {{"type", {"number", "object"}},
            {"description", "seconds, or {\"min\", \"max\"} for a uniformly random duration"},
            {"minimum", 0},
            {"required", {"min", "max"}},
            {"properties", {{"min", seconds}, {"max", seconds}}},
            {"additionalProperties", false}}},
          {"failure_rate",
           {{"type", "number"},
            {"minimum", 0},
            {"maximum", 1},
            {"default", 0},
            {"description", "probability that a call fails"}}},
          {"fail_on", calls},
          {"fault_on", calls},
          {"fault_rate",
           {{"type", "number"},
            {"minimum", 0},
            {"maximum", 1},
            {"default", 0},
            {"description", "probability that a call raises a device fault"}}},
          {"fault_code",
           {{"type", "string"},
            {"pattern", "^[a-z][a-z0-9_]*$"},
            {"default", "simulated_fault"},
            {"description",
             "the code of the device fault a call raises (fault_on, fault_rate), e.g. "
             "following_error"}}},
          {"emit",
           {{"type", "string"},
            {"minLength", 1},
            {"description", "event emitted on completion"}}}}},
        {"additionalProperties", false}};
    const Json event = {
        {"type", "object"},
        {"properties",
         {{"description", {{"type", "string"}}},
          {"period_s",
           {{"type", "number"}, {"exclusiveMinimum", 0}, {"description", "emitted every period"}}},
          {"count",
           {{"type", "integer"},
            {"minimum", 0},
            {"default", 0},
            {"description", "how many; 0: no end"}}}}},
        {"additionalProperties", false}};
    return {{"type", "object"},
            {"required", {"instructions"}},
            {"properties",
             {{"seed",
               {{"type", "integer"},
                {"minimum", 0},
                {"description",
                 "seed of the random durations and failures (from the name unless set)"}}},
              {"instructions",
               {{"type", "object"},
                {"minProperties", 1},
                {"additionalProperties", instruction},
                {"description", "the instructions the device accepts, by name"}}},
              {"events",
               {{"type", "object"},
                {"additionalProperties", event},
                {"description", "the events it emits, by name"}}},
              {"log",
               {{"type", "string"},
                {"minLength", 1},
                {"description",
                 "the device's record of what it executed, relative to the cell file"}}}}}};
  }

  void configure(const Json& config, cellvisor::DeviceContext& ctx) override {
    ctx_ = &ctx;
    if (config.contains("seed"))
      rng_.seed(config["seed"].get<std::uint64_t>());
    else
      rng_.seed(std::hash<std::string>{}(ctx.name()));
    for (auto& [name, m] : config["instructions"].items()) {
      const std::string ptr = "/instructions/" + name;
      InstructionModel im;
      im.spec.name = name;
      im.spec.description = m.value("description", "simulated " + name);
      if (m.contains("args")) im.spec.args_schema = m["args"];
      const Json& d = m["duration_s"];
      if (d.is_object()) {
        im.min_s = d["min"].get<double>();
        im.max_s = d["max"].get<double>();
      } else {
        im.min_s = im.max_s = d.get<double>();
      }
      if (im.max_s < im.min_s)
        throw ConfigError(ptr + "/duration_s", "durations must satisfy 0 <= min <= max");
      im.failure_rate = m.value("failure_rate", 0.0);
      if (m.contains("fail_on")) im.fail_on = calls_of(m["fail_on"]);
      if (m.contains("fault_on")) im.fault_on = calls_of(m["fault_on"]);
      im.fault_rate = m.value("fault_rate", 0.0);
      im.fault_code = m.value("fault_code", std::string("simulated_fault"));
      im.emit = m.value("emit", std::string());
      instructions_.emplace(name, std::move(im));
    }
    if (config.contains("events")) {
      for (auto& [name, e] : config["events"].items()) {
        EventModel em;
        em.name = name;
        em.description = e.value("description", "");
        em.period_s = e.value("period_s", 0.0);
        em.count = e.value("count", std::uint64_t{0});
        events_.push_back(std::move(em));
      }
    }
    for (const auto& [name, im] : instructions_)
      if (!im.emit.empty() && !declares(im.emit))
        events_.push_back({im.emit, "emitted when " + name + " completes", 0, 0, 0});
    if (config.contains("log")) open_log(ctx.resolve_path(config["log"].get<std::string>()));
  }

  ~SimDevice() override {
    if (log_fd_ >= 0) ::close(log_fd_);
  }

  void query_outcome(const cellvisor::Instruction& instruction,
                     cellvisor::OutcomeAnswer answer) override {
    answer(outcome_of(instruction.id));
  }

  // From the log alone: the record is read at configure().
  cellvisor::QueriedOutcome outcome_of(cellvisor::InstructionId id) const {
    using Kind = cellvisor::QueriedOutcome::Kind;
    cellvisor::QueriedOutcome q;
    if (log_fd_ < 0) return q;  // no record kept: unknown
    auto it = logged_.find(id);
    if (it == logged_.end()) {
      q.kind = Kind::not_started;
      return q;
    }
    const Json& last = it->second;
    const std::string event = last.value("event", "");
    if (event == "done") {
      q.kind = Kind::done;
      q.result = last.value("result", Json::object());
    } else if (event == "start") {
      // A simulated instruction lives on a timer of the process: one that ended mid-instruction
      // stopped it midway.
      q.kind = Kind::failed;
      q.code = "interrupted";
      q.message = last.value("instruction", std::string("the instruction")) +
                  " was running when cellvisord stopped";
    } else {
      q.kind = Kind::failed;
      q.code = last.value("code", std::string("failed"));
      q.message = last.value("message", std::string());
    }
    return q;
  }

  cellvisor::DeviceDescription describe() const override {
    cellvisor::DeviceDescription d;
    d.type = "sim_device";
    for (const auto& [name, im] : instructions_) d.instructions.push_back(im.spec);
    for (const auto& e : events_) d.events.push_back({e.name, e.description});
    return d;
  }

  void activate() override {
    stopped_ = false;
    for (std::size_t i = 0; i < events_.size(); ++i)
      if (events_[i].period_s > 0) schedule_event(i);
  }

  void deactivate() override {
    event_timers_.clear();
    fail_all("cancelled", "device deactivated");
  }

  void execute(cellvisor::Instruction instruction, cellvisor::Completion done) override {
    auto it = instructions_.find(instruction.name);
    if (it == instructions_.end()) {
      done(cellvisor::Outcome::failure("unknown_instruction",
                                       "sim_device has no instruction " + instruction.name));
      return;
    }
    if (stopped_) {
      done(cellvisor::Outcome::failure("emergency_stop", "device is emergency-stopped"));
      return;
    }
    InstructionModel& im = it->second;
    const std::uint64_t call = ++im.calls;
    const double duration = im.min_s == im.max_s
                                ? im.min_s
                                : std::uniform_real_distribution<double>(im.min_s, im.max_s)(rng_);
    bool fail = im.fail_on.contains(call);
    if (im.failure_rate > 0 && std::uniform_real_distribution<double>(0, 1)(rng_) < im.failure_rate)
      fail = true;
    bool fault = im.fault_on.contains(call);
    // Drawn only when set, so the draws of cells without fault_rate stay as they were.
    if (im.fault_rate > 0 && std::uniform_real_distribution<double>(0, 1)(rng_) < im.fault_rate)
      fault = true;

    log_line({{"id", instruction.id},
              {"event", "start"},
              {"instruction", instruction.name},
              {"args", instruction.args}});
    auto& run = running_[instruction.id];
    run.name = instruction.name;
    run.done = std::move(done);
    run.timer = std::make_unique<cellvisor::Timer>(ctx_->clock(), ctx_->executor());
    const auto id = instruction.id;
    run.timer->start_after(cellvisor::from_seconds(duration), [this, id, duration, fail, fault,
                                                               call, &im] {
      auto node = running_.extract(id);
      if (node.empty()) return;
      auto& r = node.mapped();
      if (fault) {
        ctx_->fault(im.fault_code, im.spec.name + " call " + std::to_string(call) + " faulted");
        end(id, cellvisor::Outcome::failure("device_fault", "simulated device fault"), r.done);
      } else if (fail) {
        end(id,
            cellvisor::Outcome::failure("simulated_failure",
                                        im.spec.name + " call " + std::to_string(call) + " failed"),
            r.done);
      } else {
        ++completed_;
        end(id, cellvisor::Outcome::success({{"duration_s", duration}, {"call", call}}), r.done);
        if (!im.emit.empty()) ctx_->emit(im.emit, {{"instruction", im.spec.name}, {"call", call}});
      }
    });
  }

  void cancel(cellvisor::InstructionId id) override {
    auto node = running_.extract(id);
    if (!node.empty())
      end(id, cellvisor::Outcome::failure("cancelled", "cancelled by the supervisor"),
          node.mapped().done);
  }

  void emergency_stop() override {
    stopped_ = true;
    event_timers_.clear();
    fail_all("emergency_stop", "emergency stop");
  }

  bool reset_fault() override {
    stopped_ = false;
    return true;
  }

  Json status() const override {
    Json running = Json::array();
    for (const auto& [id, r] : running_) running.push_back({{"id", id}, {"instruction", r.name}});
    Json calls = Json::object();
    for (const auto& [name, im] : instructions_) calls[name] = im.calls;
    return {{"running", running},
            {"completed", completed_},
            {"calls", calls},
            {"emergency_stopped", stopped_}};
  }

 private:
  struct Running {
    std::string name;
    cellvisor::Completion done;
    std::unique_ptr<cellvisor::Timer> timer;
  };

  bool declares(const std::string& e) const {
    for (const auto& x : events_)
      if (x.name == e) return true;
    return false;
  }

  void schedule_event(std::size_t i) {
    auto& t = event_timers_[i];
    t = std::make_unique<cellvisor::Timer>(ctx_->clock(), ctx_->executor());
    t->start_after(cellvisor::from_seconds(events_[i].period_s), [this, i] {
      auto& e = events_[i];
      ++e.emitted;
      ctx_->emit(e.name, {{"count", e.emitted}});
      if (e.count == 0 || e.emitted < e.count) schedule_event(i);
    });
  }

  void fail_all(const std::string& code, const std::string& message) {
    auto running = std::move(running_);
    running_.clear();
    for (auto& [id, r] : running) end(id, cellvisor::Outcome::failure(code, message), r.done);
  }

  // Recorded in the log before the supervisor hears of it, so a restart finds what was done.
  void end(cellvisor::InstructionId id, cellvisor::Outcome o, const cellvisor::Completion& done) {
    Json line = {{"id", id}, {"event", o.ok ? "done" : "failed"}};
    if (o.ok)
      line["result"] = o.result;
    else {
      line["code"] = o.code;
      line["message"] = o.message;
    }
    log_line(line);
    done(std::move(o));
  }

  // The earlier lines are read (the newest line of an id wins), then the file is appended to.
  void open_log(const std::filesystem::path& file) {
    {
      std::ifstream in(file);
      std::size_t n = 0;
      for (std::string line; std::getline(in, line);) {
        ++n;
        if (line.empty()) continue;
        Json j = Json::parse(line, nullptr, false);
        // A line cut short by a crash is the last one; it is skipped, as the write never ended.
        if (j.is_discarded() || !j.is_object() || !j.contains("id") ||
            !j["id"].is_number_unsigned())
          continue;
        const auto id = j["id"].get<cellvisor::InstructionId>();
        logged_[id] = std::move(j);
      }
    }
    log_fd_ = ::open(file.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
    if (log_fd_ < 0)
      throw ConfigError("/log", "cannot open " + file.string() + ": " + std::strerror(errno));
  }

  // One write() per line on an O_APPEND file: whole once it returns, even if the process dies.
  void log_line(const Json& j) {
    if (log_fd_ < 0) return;
    const std::string text = "\n" + j.dump() + "\n";
    // The leading newline ends a line a crash may have cut short, so this one parses.
    const char* p = text.data();
    std::size_t left = text.size();
    while (left > 0) {
      const ssize_t n = ::write(log_fd_, p, left);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) {
        ctx_->logger().error("cannot append to the device log: " +
                             std::string(std::strerror(errno)));
        return;
      }
      p += n;
      left -= static_cast<std::size_t>(n);
    }
    logged_[j["id"].get<cellvisor::InstructionId>()] = j;
  }

  cellvisor::DeviceContext* ctx_ = nullptr;
  std::map<std::string, InstructionModel> instructions_;
  std::vector<EventModel> events_;
  std::map<std::size_t, std::unique_ptr<cellvisor::Timer>> event_timers_;
  std::map<cellvisor::InstructionId, Running> running_;
  std::mt19937_64 rng_;
  std::uint64_t completed_ = 0;
  bool stopped_ = false;
  int log_fd_ = -1;
  std::map<cellvisor::InstructionId, Json> logged_;  // the newest log line of each instruction
};

}  // namespace

CELLVISOR_PLUGIN("sim_device", "0.1.0", CELLVISOR_DEVICE_TYPE("sim_device", SimDevice))
