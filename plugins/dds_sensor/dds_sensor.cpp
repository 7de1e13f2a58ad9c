// dds_sensor: a sensor whose readings (cellvisor::dds::Reading) arrive on a DDS topic. Crossing
// a threshold emits device events, which event transitions of the net wait on; instructions
// read the next value or wait for one above or below a level.
//
//   "presence": { "type": "dds_sensor", "topic": "cell/sensors", "sensor": "cam1",
//                 "threshold": 0.5, "rising": "part_seen", "falling": "part_gone",
//                 "max_silence_s": 2, "simulate": {"period_ms": 200, "values": [0, 1, 1, 0]} }
//
// DDS is a real network: the sensor runs in real time only. With "simulate" the device also
// publishes the listed values in a loop on the same topic, as a sensor would.
#include <cellvisor/dds/participant.hpp>
#include <cellvisor/plugin.hpp>

#include <cmath>
#include <optional>

namespace {

using cellvisor::ConfigError;
using cellvisor::Json;
using cellvisor::Outcome;
namespace dds = cellvisor::dds;

const char* const kKnown[] = {"type",       "description", "on_fault", "topic",   "sensor",      "domain",
                              "threshold",  "rising",      "falling",  "reading", "max_silence_s",
                              "best_effort", "simulate"};

std::string event_name(const Json& config, const char* key) {
  if (!config.contains(key)) return {};
  const Json& v = config[key];
  if (!v.is_string() || v.get<std::string>().empty())
    throw ConfigError(std::string("/") + key, std::string(key) + " names the event to emit (a non-empty string)");
  return v.get<std::string>();
}

double number(const Json& config, const char* key, double fallback, double lo, double hi) {
  if (!config.contains(key)) return fallback;
  const Json& v = config[key];
  if (!v.is_number() || !std::isfinite(v.get<double>()) || v.get<double>() < lo || v.get<double>() > hi)
    throw ConfigError(std::string("/") + key, std::string(key) + " is a number from " + std::to_string(lo) + " to " +
                                                  std::to_string(hi));
  return v.get<double>();
}

Json reading_json(const dds::Reading& r) {
  return {{"sensor", r.sensor}, {"quantity", r.quantity}, {"value", r.value},
          {"unit", r.unit},     {"sequence", r.sequence}, {"stamp_ns", r.stamp_ns}};
}

class DdsSensor final : public cellvisor::Device {
 public:
  void configure(const Json& config, cellvisor::DeviceContext& ctx) override {
    ctx_ = &ctx;
    if (!config.is_object()) throw ConfigError("", "a dds_sensor is configured by an object");
    for (auto& [k, v] : config.items())
      if (std::find(std::begin(kKnown), std::end(kKnown), k) == std::end(kKnown))
        throw ConfigError("/" + k, "dds_sensor has no setting \"" + k + "\"");
    if (!config.contains("topic") || !config["topic"].is_string())
      throw ConfigError("/topic", "missing topic (the DDS topic the readings come on)");
    topic_ = config["topic"].get<std::string>();
    if (auto why = dds::check_topic_name(topic_); !why.empty()) throw ConfigError("/topic", why);
    if (ctx.clock().is_virtual())
      throw ConfigError("/topic", "a dds_sensor reads a real DDS network, which only runs in real time");
    sensor_ = ctx.name();
    if (config.contains("sensor")) {
      if (!config["sensor"].is_string() || config["sensor"].get<std::string>().empty() ||
          config["sensor"].get<std::string>().size() > 255)
        throw ConfigError("/sensor", "sensor is the name readings carry (1 to 255 characters)");
      sensor_ = config["sensor"].get<std::string>();
    }
    const double domain = number(config, "domain", 0, 0, 232);
    if (domain != std::floor(domain)) throw ConfigError("/domain", "a DDS domain id is an integer from 0 to 232");
    domain_ = int(domain);
    threshold_ = number(config, "threshold", 0.5, -1e300, 1e300);
    rising_ = event_name(config, "rising");
    falling_ = event_name(config, "falling");
    reading_event_ = event_name(config, "reading");
    silence_ = cellvisor::from_seconds(number(config, "max_silence_s", 0, 0, 86400));
    if (config.contains("best_effort")) {
      if (!config["best_effort"].is_boolean()) throw ConfigError("/best_effort", "expected true or false");
      qos_.reliable = !config["best_effort"].get<bool>();
    }
    simulated_.clear();
    if (config.contains("simulate")) {
      const Json& s = config["simulate"];
      if (!s.is_object()) throw ConfigError("/simulate", "simulate is {\"period_ms\": P, \"values\": [...]}");
      for (auto& [k, v] : s.items())
        if (k != "period_ms" && k != "values") throw ConfigError("/simulate/" + k, "simulate has no setting \"" + k + "\"");
      if (!s.contains("values") || !s["values"].is_array() || s["values"].empty())
        throw ConfigError("/simulate/values", "the values the simulated sensor publishes, in a loop (a non-empty array)");
      for (std::size_t i = 0; i < s["values"].size(); ++i) {
        if (!s["values"][i].is_number()) throw ConfigError("/simulate/values/" + std::to_string(i), "expected a number");
        simulated_.push_back(s["values"][i].get<double>());
      }
      period_ = cellvisor::from_seconds(number(s, "period_ms", 200, 1, 3600000) / 1000.0);
    }
  }

  cellvisor::DeviceDescription describe() const override {
    cellvisor::DeviceDescription d;
    d.type = "dds_sensor";
    const Json timeout = {{"type", "number"}, {"minimum", 0}, {"description", "give up after this many seconds"}};
    d.instructions.push_back({"read", "the next reading",
                              Json{{"type", "object"},
                                   {"properties", {{"timeout_s", timeout}}},
                                   {"additionalProperties", false}}});
    d.instructions.push_back(
        {"wait_until", "wait for a reading above (\"above\") or below (\"below\") a level",
         Json{{"type", "object"},
              {"properties", {{"above", {{"type", "number"}}}, {"below", {{"type", "number"}}}, {"timeout_s", timeout}}},
              {"oneOf", Json::array({Json{{"required", {"above"}}}, Json{{"required", {"below"}}}})},
              {"additionalProperties", false}}});
    if (!rising_.empty()) d.events.push_back({rising_, "a reading rose above the threshold"});
    if (!falling_.empty()) d.events.push_back({falling_, "a reading fell to the threshold or below"});
    if (!reading_event_.empty()) d.events.push_back({reading_event_, "every reading"});
    return d;
  }

  void activate() override {
    above_ = false;
    stopped_ = false;
    participant_ = std::make_unique<dds::Participant>(dds::ParticipantOptions{domain_, "cellvisor " + ctx_->name()});
    reader_ = participant_->reader(topic_, ctx_->executor(), [this](dds::Reading r) { on_reading(std::move(r)); }, qos_);
    if (!simulated_.empty()) {
      writer_ = participant_->writer(topic_, qos_);
      sim_index_ = 0;
      sim_timer_ = std::make_unique<cellvisor::Timer>(ctx_->clock(), ctx_->executor());
      publish_next();
    }
    arm_silence();
  }

  void deactivate() override {
    finish("cancelled", "device deactivated");
    sim_timer_.reset();
    silence_timer_.reset();
    writer_.reset();
    reader_.reset();
    participant_.reset();
  }

  void execute(cellvisor::Instruction ins, cellvisor::Completion done) override {
    if (stopped_) return done(Outcome::failure("emergency_stop", ctx_->name() + " is emergency-stopped"));
    if (!reader_) return done(Outcome::failure("inactive", ctx_->name() + " is not active"));
    if (waiting_) return done(Outcome::failure("busy", ctx_->name() + " is already running instruction " +
                                                          std::to_string(waiting_->id)));
    Wait w;
    w.id = ins.id;
    w.done = std::move(done);
    if (ins.name == "wait_until") {
      if (ins.args.contains("above")) w.above = ins.args["above"].get<double>();
      if (ins.args.contains("below")) w.below = ins.args["below"].get<double>();
    } else if (ins.name != "read") {
      return w.done(Outcome::failure("unknown_instruction", "dds_sensor has no instruction " + ins.name));
    }
    if (ins.args.contains("timeout_s")) {
      w.timer = std::make_unique<cellvisor::Timer>(ctx_->clock(), ctx_->executor());
      const double s = ins.args["timeout_s"].get<double>();
      w.timer->start_after(cellvisor::from_seconds(s), [this, s] {
        finish("timeout", "no matching reading of " + sensor_ + " on \"" + topic_ + "\" within " + num(s) + " s");
      });
    }
    waiting_ = std::move(w);
  }

  void cancel(cellvisor::InstructionId id) override {
    if (waiting_ && waiting_->id == id) finish("cancelled", "cancelled by the supervisor");
  }

  void emergency_stop() override {
    stopped_ = true;
    finish("emergency_stop", "emergency stop");
  }

  bool reset_fault() override {
    stopped_ = false;
    return true;
  }

  Json status() const override {
    Json s = {{"topic", topic_}, {"sensor", sensor_}, {"domain", domain_}, {"readings", readings_},
              {"above_threshold", above_}, {"emergency_stopped", stopped_}};
    s["writers_matched"] = reader_ ? Json(reader_->matched()) : Json(nullptr);
    s["last"] = last_ ? reading_json(*last_) : Json(nullptr);
    if (!simulated_.empty()) s["simulated"] = true;
    return s;
  }

 private:
  struct Wait {
    cellvisor::InstructionId id = 0;
    cellvisor::Completion done;
    std::optional<double> above, below;
    std::unique_ptr<cellvisor::Timer> timer;
  };

  static std::string num(double v) {
    char b[32];
    std::snprintf(b, sizeof b, "%g", v);
    return b;
  }

  void on_reading(dds::Reading r) {
    if (!reader_ || r.sensor != sensor_) return;
    ++readings_;
    last_ = r;
    arm_silence();
    const bool above = r.value > threshold_;
    const Json data = reading_json(r);
    if (!reading_event_.empty()) ctx_->emit(reading_event_, data);
    if (above != above_) {
      above_ = above;
      const std::string& ev = above ? rising_ : falling_;
      if (!ev.empty()) ctx_->emit(ev, data);
    }
    if (waiting_) {
      const bool match = (!waiting_->above && !waiting_->below) || (waiting_->above && r.value > *waiting_->above) ||
                         (waiting_->below && r.value < *waiting_->below);
      if (match) {
        auto w = std::move(*waiting_);
        waiting_.reset();
        w.done(Outcome::success(data));
      }
    }
  }

  void publish_next() {
    const double v = simulated_[sim_index_++ % simulated_.size()];
    const auto now = std::chrono::duration_cast<std::chrono::nanoseconds>(
                         std::chrono::system_clock::now().time_since_epoch())
                         .count();
    if (!writer_->write(dds::Reading{sensor_, "value", "", v, now, ++sim_sequence_}))
      ctx_->logger().warn("simulated reading " + std::to_string(sim_sequence_) + " was not taken by Fast DDS");
    sim_timer_->start_after(period_, [this] { publish_next(); });
  }

  void arm_silence() {
    if (silence_ <= cellvisor::Duration::zero()) return;
    if (!silence_timer_) silence_timer_ = std::make_unique<cellvisor::Timer>(ctx_->clock(), ctx_->executor());
    silence_timer_->start_after(silence_, [this] {
      const std::string m = "no reading of " + sensor_ + " on \"" + topic_ + "\" for " +
                            num(cellvisor::to_seconds(silence_)) + " s";
      finish("sensor_silent", m);
      ctx_->fault("sensor_silent", m);
    });
  }

  void finish(const std::string& code, const std::string& message) {
    if (!waiting_) return;
    auto w = std::move(*waiting_);
    waiting_.reset();
    w.done(Outcome::failure(code, message));
  }

  cellvisor::DeviceContext* ctx_ = nullptr;
  std::string topic_, sensor_, rising_, falling_, reading_event_;
  int domain_ = 0;
  double threshold_ = 0.5;
  dds::TopicQos qos_;
  cellvisor::Duration silence_{}, period_{};
  std::vector<double> simulated_;
  std::size_t sim_index_ = 0;
  std::uint32_t sim_sequence_ = 0;
  std::unique_ptr<dds::Participant> participant_;
  std::unique_ptr<dds::ReadingReader> reader_;
  std::unique_ptr<dds::ReadingWriter> writer_;
  std::unique_ptr<cellvisor::Timer> sim_timer_, silence_timer_;
  std::optional<Wait> waiting_;
  std::optional<dds::Reading> last_;
  std::uint64_t readings_ = 0;
  bool above_ = false, stopped_ = false;
};

}  // namespace

CELLVISOR_PLUGIN("dds_sensor", "0.1.0", CELLVISOR_DEVICE_TYPE("dds_sensor", DdsSensor))
