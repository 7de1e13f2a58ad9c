// linear_stage: a 1-DOF linear axis on one CiA 402 drive, moved in Profile Position between
// named stations or to a position in millimetres.
//
//   "stage": { "type": "linear_stage", "bus": "virtual:stage", "node": 1, "stroke_mm": 1500,
//              "stations": {"A": 0, "B": 1500}, "velocity_mm_s": 500, "acceleration_mm_s2": 1000,
//              "counts_per_mm": 100, "simulate": true }
//
// Targets are checked against the stroke before anything is sent; the drive's software limits
// (0x607D) are set to the stroke as well, so a drive never runs past it whatever it is told.
#include <cellvisor/plugin.hpp>

#include "axis_device.hpp"

#include <cmath>
#include <limits>
#include <map>
#include <optional>

namespace {

using cellvisor::ConfigError;
using cellvisor::Json;
using cellvisor::Outcome;
using cellvisor::canopen::Status;
namespace cia402 = cellvisor::canopen::cia402;

std::string mm_text(double mm) {
  char buf[48];
  std::snprintf(buf, sizeof buf, "%.6g mm", mm);
  return buf;
}

// While a move runs: its target.
struct Move : cellvisor::axes::Job {
  double target_mm = 0;
  std::string station;
};

class LinearStage final : public cellvisor::axes::AxisDevice<Move> {
 public:
  static Json settings_schema() {
    using cellvisor::axes::number_setting;
    Json props = cellvisor::axes::bus_settings_properties();
    props["stroke_mm"] = {{"type", "number"},
                          {"exclusiveMinimum", 0},
                          {"maximum", 1'000'000},
                          {"description", "the travel in mm, from 0"}};
    props["stations"] = {{"type", "object"},
                         {"description", "named positions in mm, within the stroke"},
                         {"additionalProperties", {{"type", "number"}}}};
    props["counts_per_mm"] = number_setting(0, 1'000'000, 100, "drive increments per mm");
    props["velocity_mm_s"] = number_setting(0, 100'000, 500, "profile velocity");
    props["acceleration_mm_s2"] =
        number_setting(0, 1'000'000, 1000, "profile acceleration and deceleration");
    props["following_error_mm"] = number_setting(0, 1'000'000, 5, "the drive's following error window");
    props["move_timeout_s"] = number_setting(0, 3600, 60, "how long a move may take");
    props["initial_mm"] = {
        {"type", "number"},
        {"minimum", 0},
        {"default", 0},
        {"description", "where a simulated drive stands at power-up, within the stroke"}};
    const Json vec3 = {
        {"type", "array"}, {"items", {{"type", "number"}}}, {"minItems", 3}, {"maxItems", 3}};
    props["base"] = {{"type", "object"},
                     {"description",
                      "where the carriage's top centre stands in the cell at 0 mm, its x axis the "
                      "direction of travel (m, rad); the stage is drawn there (device.model)"},
                     {"properties", {{"xyz", vec3}, {"rpy", vec3}}},
                     {"additionalProperties", false}};
    props["simulation_tick_ms"]["default"] = 1;
    return {{"type", "object"}, {"required", {"bus", "stroke_mm"}}, {"properties", props}};
  }

  void configure(const Json& config, cellvisor::DeviceContext& ctx) override {
    cellvisor::axes::BusSettings bus;
    bus.uri = cellvisor::axes::read_bus_uri(config, ctx.clock());
    bus.simulate = config.at("simulate").get<bool>();
    const int node = config.at("node").get<int>();
    stroke_mm_ = config.at("stroke_mm").get<double>();
    counts_per_mm_ = config.at("counts_per_mm").get<double>();
    velocity_mm_s_ = config.at("velocity_mm_s").get<double>();
    acceleration_mm_s2_ = config.at("acceleration_mm_s2").get<double>();
    const double fe_mm = config.at("following_error_mm").get<double>();
    const double timeout_s = config.at("move_timeout_s").get<double>();
    const double initial_mm = config.at("initial_mm").get<double>();
    if (initial_mm > stroke_mm_)
      throw ConfigError("/initial_mm", "initial_mm " + mm_text(initial_mm) +
                                           " is outside the stroke [0, " + mm_text(stroke_mm_) +
                                           "]");
    const double max_counts = double(std::numeric_limits<std::int32_t>::max());
    if (stroke_mm_ * counts_per_mm_ > max_counts)
      throw ConfigError("/counts_per_mm", "stroke_mm x counts_per_mm exceeds the drive's 32-bit position range");
    if (velocity_mm_s_ * counts_per_mm_ > max_counts || acceleration_mm_s2_ * 2 * counts_per_mm_ > max_counts)
      throw ConfigError("/counts_per_mm", "velocity or acceleration in counts exceeds the drive's 32-bit range");

    base_ = config.contains("base") ? config["base"] : Json();
    if (base_.is_object()) {
      base_.emplace("xyz", Json::array({0, 0, 0}));  // emplace keeps a value given
      base_.emplace("rpy", Json::array({0, 0, 0}));
    }
    stations_.clear();
    if (config.contains("stations")) {
      for (auto& [name, v] : config["stations"].items()) {
        const std::string ptr = "/stations/" + name;
        const double mm = v.get<double>();
        if (mm < 0 || mm > stroke_mm_)
          throw ConfigError(ptr, "station " + name + " at " + mm_text(mm) + " is outside the stroke [0, " +
                                     mm_text(stroke_mm_) + "]");
        stations_.emplace(name, mm);
      }
    }

    cellvisor::axes::AxisSettings axis;
    axis.name = ctx.name();
    axis.node = cellvisor::canopen::NodeId(node);
    axis.min_position = 0;
    axis.max_position = counts(stroke_mm_);
    axis.max_velocity = std::uint32_t(std::lround(velocity_mm_s_ * counts_per_mm_));
    axis.acceleration = std::uint32_t(std::lround(acceleration_mm_s2_ * counts_per_mm_));
    axis.quick_stop_deceleration = 2 * axis.acceleration;
    axis.following_error_window = std::uint32_t(std::lround(fe_mm * counts_per_mm_));
    axis.initial_position = counts(initial_mm);
    bus.drive.move_timeout = cellvisor::from_seconds(timeout_s);
    cellvisor::axes::read_bus_timing(config, bus.drive, ctx.clock());
    cellvisor::axes::read_eds(config, ctx, bus.drive);
    bus.simulation_tick =
        cellvisor::from_seconds(config.at("simulation_tick_ms").get<double>() / 1000.0);
    set_group(ctx, std::make_unique<cellvisor::axes::AxisGroup>(ctx, bus, std::vector{axis}));
  }

  // What every stage accepts; a configured one names its stations in "to".
  static std::vector<cellvisor::InstructionSpec> instructions() {
    return {{"move",
             "move to a named station (\"to\") or to a position in mm (\"position_mm\") in Profile "
             "Position",
             Json{{"type", "object"},
                  {"properties",
                   {{"to", {{"type", "string"}, {"description", "a station name"}}},
                    {"position_mm", {{"type", "number"}}}}},
                  {"oneOf",
                   Json::array({Json{{"required", {"to"}}}, Json{{"required", {"position_mm"}}}})},
                  {"additionalProperties", false}}}};
  }

  cellvisor::DeviceDescription describe() const override {
    cellvisor::DeviceDescription d;
    d.type = "linear_stage";
    d.instructions = instructions();
    if (!stations_.empty()) {
      Json names = Json::array();
      for (const auto& [name, mm] : stations_) names.push_back(name);
      d.instructions[0].args_schema["properties"]["to"]["enum"] = names;
    }
    if (base_.is_object()) d.model = drawing_model();
    return d;
  }

  // A one-joint drawing (docs/api.md, device.model): a rail along the stroke and the carriage on
  // a prismatic joint along x, its position status.q (m).
  Json drawing_model() const {
    const double stroke = stroke_mm_ / 1000.0;
    const Json zero = {{"xyz", {0, 0, 0}}, {"rpy", {0, 0, 0}}};
    return {{"format", "cellvisor-drawing/1"},
            {"name", "linear stage"},
            {"kind", "linear"},
            {"base", base_},
            {"positions", "q"},
            {"joints",
             {{{"name", "carriage"},
               {"type", "prismatic"},
               {"parent", -1},
               {"origin", zero},
               {"axis", {1, 0, 0}},
               {"limits", {0, stroke}},
               {"actuated", true}}}},
            {"visuals",
             {{{"link", -1},
               {"shape", "box"},
               {"size", {stroke + 0.3, 0.12, 0.04}},
               {"origin", {{"xyz", {stroke / 2, 0, -0.07}}, {"rpy", {0, 0, 0}}}}},
              {{"link", 0},
               {"shape", "box"},
               {"size", {0.24, 0.2, 0.05}},
               {"origin", {{"xyz", {0, 0, -0.025}}, {"rpy", {0, 0, 0}}}}}}},
            {"tool", {{"parent", 0}, {"origin", zero}}}};
  }

  Json status() const override {
    Json s = base_status();
    s["stroke_mm"] = stroke_mm_;
    if (group_ && group_->open()) {
      const auto& d = group_->drive(0);
      const double mm = d.position() / counts_per_mm_;
      s["position_mm"] = mm;
      s["q"] = Json::array({mm / 1000.0});  // the carriage joint of device.model, in m
      s["state"] = cia402::to_string(d.state());
      s["following_error_mm"] = d.following_error() / counts_per_mm_;
      if (!d.feedback_plan().empty()) s["feedback"] = d.feedback_plan();
      s["station"] = nullptr;
      for (const auto& [name, at] : stations_)
        if (std::abs(at - mm) <= 1.0 / counts_per_mm_ + 1e-9) s["station"] = name;
    }
    if (running_) s["moving_to_mm"] = running_->target_mm;
    return s;
  }

 private:
  cia402::Mode mode() const override { return cia402::Mode::profile_position; }

  std::optional<Outcome> accept(const cellvisor::Instruction& instruction, Move& move) override {
    if (instruction.name != "move")
      return Outcome::failure("unknown_instruction", "linear_stage has no instruction " + instruction.name);
    return target_of(instruction.args, move);
  }

  // A move leaves the stage at its target, within the drive's position window.
  Goal goal_of(const cellvisor::Instruction& instruction) const override {
    Goal g;
    Move m;
    if (instruction.name != "move") {
      g.why = "linear_stage has no instruction " + instruction.name;
      return g;
    }
    if (auto refusal = target_of(instruction.args, m)) {
      g.why = refusal->message;
      return g;
    }
    g.counts = {counts(m.target_mm)};
    g.window = {0};
    return g;
  }

  Json result_at(const cellvisor::Instruction& instruction,
                 const std::vector<cellvisor::axes::AxisReading>& axes) const override {
    Move m;
    target_of(instruction.args, m);
    Json result = {{"position_mm", axes.at(0).position / counts_per_mm_},
                   {"target_mm", m.target_mm}};
    if (!m.station.empty()) result["station"] = m.station;
    return result;
  }

  // A station that exists, a position within the stroke.
  std::optional<std::string> check(const cellvisor::Instruction& instruction) override {
    Move unused;
    if (auto refusal = accept(instruction, unused)) return refusal->message;
    return std::nullopt;
  }

  std::int32_t counts(double mm) const { return std::int32_t(std::lround(mm * counts_per_mm_)); }

  // The move's target, or why there is none.
  std::optional<Outcome> target_of(const Json& args, Move& t) const {
    auto refuse = [](std::string code, std::string message) {
      return std::optional<Outcome>(Outcome::failure(std::move(code), std::move(message)));
    };
    if (!args.is_object()) return refuse("invalid_args", "move takes an object with \"to\" or \"position_mm\"");
    const bool has_to = args.contains("to"), has_mm = args.contains("position_mm");
    if (has_to == has_mm) return refuse("invalid_args", "move takes exactly one of \"to\" and \"position_mm\"");
    if (has_to) {
      if (!args["to"].is_string()) return refuse("invalid_args", "\"to\" names a station");
      t.station = args["to"].get<std::string>();
      auto it = stations_.find(t.station);
      if (it == stations_.end()) {
        std::string known;
        for (const auto& [name, mm] : stations_) known += (known.empty() ? "" : ", ") + name;
        return refuse("unknown_station", "no station \"" + t.station + "\" (stations: " +
                                             (known.empty() ? "none configured" : known) + ")");
      }
      t.target_mm = it->second;
      return std::nullopt;
    }
    if (!args["position_mm"].is_number()) return refuse("invalid_args", "\"position_mm\" is a number");
    t.target_mm = args["position_mm"].get<double>();
    if (!(t.target_mm >= 0 && t.target_mm <= stroke_mm_))
      return refuse("out_of_stroke", "target " + mm_text(t.target_mm) + " is outside the stroke [0, " +
                                         mm_text(stroke_mm_) + "] of " + ctx_->name() + "; nothing moved");
    return std::nullopt;
  }

  void begin(std::uint64_t gen) override {
    const auto velocity = std::uint32_t(std::lround(velocity_mm_s_ * counts_per_mm_));
    group_->drive(0).move_pp(counts(running_->target_mm), velocity, [this, gen](const Status& s) {
      if (!current(gen)) return;
      if (!s) return finish(s.code, s.message);
      Json result = {{"position_mm", group_->drive(0).position() / counts_per_mm_},
                     {"target_mm", running_->target_mm}};
      if (!running_->station.empty()) result["station"] = running_->station;
      succeed(std::move(result));
    });
  }

  std::map<std::string, double> stations_;
  Json base_;  // the "base" setting, or null: no drawing
  double stroke_mm_ = 0, counts_per_mm_ = 100, velocity_mm_s_ = 500, acceleration_mm_s2_ = 1000;
};

}  // namespace

CELLVISOR_PLUGIN("linear_stage", "0.1.0", CELLVISOR_DEVICE_TYPE("linear_stage", LinearStage))
