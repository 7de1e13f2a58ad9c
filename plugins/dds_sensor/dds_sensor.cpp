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

Json reading_json(const dds::Reading& r) {
  return {{"sensor", r.sensor}, {"quantity", r.quantity}, {"value", r.value},
          {"unit", r.unit},     {"sequence", r.sequence}, {"stamp_ns", r.stamp_ns}};
}

class DdsSensor final : public cellvisor::Device {
 public:
  static Json settings_schema() {
    const Json event = {{"type", "string"}, {"minLength", 1}};
    const auto named = [&](const char* what) {
      Json e = event;
      e["description"] = what;
      return e;
    };
    return {
        {"type", "object"},
        {"required", {"topic"}},
        {"properties",
         {{"topic", {{"type", "string"}, {"description", "the DDS topic the readings come on"}}},
          {"sensor",
           {{"type", "string"},
            {"minLength", 1},
            {"maxLength", 255},
            {"description", "the name readings carry (the device's name unless set)"}}},
          {"domain",
           {{"type", "integer"},
            {"minimum", 0},
            {"maximum", 232},
            {"default", 0},
            {"description", "DDS domain id"}}},
          {"threshold",
           {{"type", "number"},
            {"default", 0.5},
            {"description", "the level whose crossing emits rising and falling"}}},
          {"rising", named("event emitted when a reading rises above the threshold")},
          {"falling", named("event emitted when a reading falls to the threshold or below")},
          {"reading", named("event emitted for every reading")},
          {"max_silence_s",
           {{"type", "number"},
            {"minimum", 0},
            {"maximum", 86400},
            {"default", 0},
            {"description", "fault after this long without a reading; 0: never"}}},
          {"best_effort",
           {{"type", "boolean"},
            {"default", false},
            {"description", "best-effort instead of reliable QoS"}}},
          {"simulate",
           {{"type", "object"},
            {"description", "also publish these values in a loop on the topic, as a sensor would"},
            {"required", {"values"}},
            {"properties",
             {{"period_ms",
               {{"type", "number"}, {"minimum", 1}, {"maximum", 3600000}, {"default", 200}}},
              {"values", {{"type", "array"}, {"minItems", 1}, {"items", {{"type", "number"}}}}}}},
            {"additionalProperties", false}}}}}};
  }

  void configure(const Json& config, cellvisor::DeviceContext& ctx) override {
    ctx_ = &ctx;
    topic_ = config.at("topic").get<std::string>();
    if (auto why = dds::check_topic_name(topic_); !why.empty()) throw ConfigError("/topic", why);
    if (ctx.clock().is_virtual())
      throw ConfigError("/topic",
                        "a dds_sensor reads a real DDS network, which only runs in real time");
    sensor_ = config.value("sensor", ctx.name());
    domain_ = config.at("domain").get<int>();
    threshold_ = config.at("threshold").get<double>();
    rising_ = config.value("rising", std::string());
    falling_ = config.value("falling", std::string());
    reading_event_ = config.value("reading", std::string());
    silence_ = cellvisor::from_seconds(config.at("max_silence_s").get<double>());
    qos_.reliable = !config.at("best_effort").get<bool>();
    simulated_.clear();
    if (config.contains("simulate")) {
      const Json& s = config["simulate"];
      for (const auto& v : s["values"]) simulated_.push_back(v.get<double>());
      period_ = cellvisor::from_seconds(s.at("period_ms").get<double>() / 1000.0);
    }
  }

  static std::vector<cellvisor::InstructionSpec> instructions() {
    const Json timeout = {
        {"type", "number"}, {"minimum", 0}, {"description", "give up after this many seconds"}};
    return {{"read", "the next reading",
             Json{{"type", "object"},
                  {"properties", {{"timeout_s", timeout}}},
                  {"additionalProperties", false}}},
            {"wait_until", "wait for a reading above (\"above\") or below (\"below\") a level",
             Json{{"type", "object"},
                  {"properties",
                   {{"above", {{"type", "number"}}},
                    {"below", {{"type", "number"}}},
                    {"timeout_s", timeout}}},
                  {"oneOf",
                   Json::array({Json{{"required", {"above"}}}, Json{{"required", {"below"}}}})},
                  {"additionalProperties", false}}}};
  }

  cellvisor::DeviceDescription describe() const override {
    cellvisor::DeviceDescription d;
    d.type = "dds_sensor";
    d.instructions = instructions();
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
