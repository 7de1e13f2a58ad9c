// modular_robot: a modular arm whose model is generated from its assembly (module catalog +
// Assembly Incidence Matrix -> Local POE), one CiA 402 drive per joint on one CAN bus. Motions
// are planned in full before anything moves (IK to the cell's frames, a joint-space trajectory
// within the joints' velocity and acceleration limits) and streamed as Cyclic Synchronous
// Position set-points, one per SYNC.
//
// A closed-chain assembly ("parallel": true, e.g. Robot B's 3-RRRS) gets one drive per
// actuated joint; its passive joints and platform pose come from forward kinematics of the
// drives' positions. Tool paths (move_linear, mill_path) are sampled at the SYNC rate and solved
// sample by sample before anything moves, each sample within reach, within the singularity
// bound and within the actuators' velocity limits (tool_path.hpp has the geometry).
//
// In real time a tool path is planned on a thread of its own (a long path takes seconds), so
// the device's executor stays free for status, cancel and the emergency stop meanwhile; what
// the plan needs from the cell (frames, path files) is read on the executor first. In virtual
// time it is planned in place, taking no simulated time.
//
//   "robotA": { "type": "modular_robot", "assembly": "assemblies/serial7.json",
//               "bus": "virtual:robotA", "node": 1, "base": {"xyz": [0, 0, 0], "rpy": [0, 0, 0]},
//               "simulate": true, "sync_hz": 250 }
#include <cellvisor/kinematics/assembly.hpp>
#include <cellvisor/kinematics/catalog.hpp>
#include <cellvisor/kinematics/dynamics.hpp>
#include <cellvisor/kinematics/error.hpp>
#include <cellvisor/kinematics/ik.hpp>
#include <cellvisor/kinematics/kinematics.hpp>
#include <cellvisor/kinematics/model.hpp>
#include <cellvisor/kinematics/parallel.hpp>
#include <cellvisor/kinematics/trajectory.hpp>
#include <cellvisor/plugin.hpp>

#include "axis_device.hpp"
#include "tool_path.hpp"

#include <atomic>
#include <cmath>
#include <cstdio>
#include <future>
#include <limits>
#include <map>
#include <optional>

namespace {

using cellvisor::ConfigError;
using cellvisor::Json;
using cellvisor::Outcome;
using cellvisor::canopen::Status;
namespace cia402 = cellvisor::canopen::cia402;
namespace kin = cellvisor::kinematics;
using namespace cellvisor::modular_robot;  // tool paths

std::string num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

kin::Vector3 vec3_at(const Json& j, const std::string& ptr) {
  if (!j.is_array() || j.size() != 3) throw ConfigError(ptr, "expected [x, y, z]");
  kin::Vector3 v;
  for (int i = 0; i < 3; ++i) {
    if (!j[std::size_t(i)].is_number()) throw ConfigError(ptr + "/" + std::to_string(i), "expected a number");
    v[i] = j[std::size_t(i)].get<double>();
  }
  return v;
}

// {"xyz": [m], "rpy": [rad]}, both optional.
kin::Pose pose_at(const Json& j, const std::string& ptr) {
  if (!j.is_object()) throw ConfigError(ptr, "expected a pose {\"xyz\": [x, y, z], \"rpy\": [roll, pitch, yaw]}");
  for (auto& [k, v] : j.items())
    if (k != "xyz" && k != "rpy") throw ConfigError(ptr + "/" + k, "a pose has only xyz and rpy");
  const kin::Vector3 xyz = j.contains("xyz") ? vec3_at(j["xyz"], ptr + "/xyz") : kin::Vector3::Zero();
  const kin::Vector3 rpy = j.contains("rpy") ? vec3_at(j["rpy"], ptr + "/rpy") : kin::Vector3::Zero();
  return kin::Pose::from_xyz_rpy(xyz, rpy);
}

Json pose_json(const kin::Pose& p) {
  const kin::Vector3 rpy = p.rpy();
  return {{"xyz", {p.p.x(), p.p.y(), p.p.z()}}, {"rpy", {rpy.x(), rpy.y(), rpy.z()}}};
}

Json joints_json(const kin::JointVector& q) {
  Json a = Json::array();
  for (int i = 0; i < q.size(); ++i) a.push_back(q[i]);
  return a;
}

// Bits per second the CSP stream puts on the bus, with worst-case bit stuffing: per SYNC one
// SYNC frame, a 4-byte set-point RPDO and an 8-byte feedback TPDO per axis; besides that, the
// timed TPDO3 of each axis (at most every 10 ms) and the heartbeats (10 per second each).
double csp_bits_per_second(std::size_t axes, double sync_hz) {
  using cellvisor::can::BitStuffing;
  using cellvisor::can::frame_bits;
  using cellvisor::can::make_frame;
  const auto bits = [](const cellvisor::can::Frame& f) { return double(frame_bits(f, BitStuffing::worst_case)); };
  const double sync = bits(make_frame(0x080, {}));
  const double rpdo = bits(make_frame(0x201, {0, 0, 0, 0}));
  const double tpdo2 = bits(make_frame(0x281, {0, 0, 0, 0, 0, 0, 0, 0}));
  const double tpdo3 = bits(make_frame(0x381, {0, 0, 0, 0, 0}));
  const double heartbeat = bits(make_frame(0x701, {5}));
  const double n = double(axes);
  return sync_hz * (sync + n * (rpdo + tpdo2)) + n * 100 * tpdo3 + (n + 1) * 10 * heartbeat;
}

constexpr double kMaxBusLoad = 0.75;
// A tool path longer than this many SYNC periods is refused (an hour at 250 Hz): the plan is
// made in full, in memory, before anything moves.
constexpr double kMaxPathSamples = 900000;

// One piece of a planned instruction: a trajectory to stream, or a gripper action.
struct Segment {
  std::string what;
  kin::Trajectory trajectory;  // empty samples: a gripper action
  bool close_gripper = false;
};

// While an instruction runs: its plan and how far it has got.
struct Motion : cellvisor::axes::Job {
  std::vector<Segment> program;
  std::size_t segment = 0;
  std::size_t sample = 0;      // next sample of the segment's trajectory to send
  bool settling = false;       // every sample sent, waiting for the joints to arrive
  std::unique_ptr<cellvisor::Timer> timer;  // settle timeout or gripper action
};

class ModularRobot final : public cellvisor::axes::AxisDevice<Motion> {
 public:
  static Json settings_schema() {
    using cellvisor::axes::number_setting;
    const Json vec3 = {
        {"type", "array"}, {"items", {{"type", "number"}}}, {"minItems", 3}, {"maxItems", 3}};
    const auto pose = [&](const char* what) {
      return Json{{"type", "object"},
                  {"description", what},
                  {"properties", {{"xyz", vec3}, {"rpy", vec3}}},
                  {"additionalProperties", false}};
    };
    Json props = cellvisor::axes::bus_settings_properties();
    props["node"]["description"] = "CANopen node id of the first joint; the next joints follow";
    props["simulation_tick_ms"]["description"] =
        "control period of a simulated drive (the SYNC period unless set)";
    props["assembly"] = {{"type", "string"},
                         {"description", "the robot's assembly JSON, relative to the cell file"}};
    props["catalog"] = {{"type", "string"},
                        {"description", "a module catalog, relative to the cell file"}};
    props["base"] = pose("where the robot's base stands in the cell (m, rad)");
    props["tool"] = pose("the tool's offset from the last module's flange (m, rad)");
    props["sync_hz"] = number_setting(0, 1000, 250, "SYNC rate of the CSP stream");
    props["bitrate"] =
        number_setting(0, 8'000'000, 1'000'000,
               "the bus's bit rate, for the load estimate and a virtual bus's timing");
    props["virtual_bus_timing"] = {
        {"type", "boolean"},
        {"default", true},
        {"description", "a virtual: bus models the wire at the bit rate"}};
    props["velocity_scale"] = number_setting(0, 1, 1, "fraction of the catalog's joint velocity limits");
    props["acceleration_scale"] = number_setting(0, 1, 1, "fraction of acceleration_rad_s2");
    props["acceleration_rad_s2"] = number_setting(0, 1000, 5, "joint acceleration limit");
    props["counts_per_rad"] =
        number_setting(0, 10'000'000, 10000, "drive increments per rad of a revolute joint");
    props["counts_per_mm"] =
        number_setting(0, 10'000'000, 1000, "drive increments per mm of a prismatic joint");
    props["tolerance_rad"] = number_setting(0, 1, 0.002, "how close a joint must come to its target");
    props["following_error_rad"] = number_setting(0, 10, 0.1, "the drives' following error window");
    props["settle_timeout_s"] =
        number_setting(0, 600, 2, "how long the joints may take to settle after a trajectory");
    props["approach_mm"] = {{"type", "number"},
                            {"minimum", 0},
                            {"maximum", 2000},
                            {"default", 100},
                            {"description", "height above a frame for pick and place"}};
    props["gripper_s"] = {{"type", "number"},
                          {"minimum", 0},
                          {"maximum", 600},
                          {"default", 0.5},
                          {"description", "how long the gripper takes to close or open"}};
    props["initial_q"] = {
        {"type", "array"},
        {"items", {{"type", "number"}}},
        {"description", "joint positions of simulated drives at power-up, one per joint"}};
    props["max_condition"] = number_setting(
        0, 1e6, 40,
        "parallel robots: refuse poses whose singularity measure exceeds this (0: no bound)");
    props["linear_speed_mm_s"] =
        number_setting(0, 10000, 100, "tool speed of move_linear and approaches");
    props["linear_acceleration_mm_s2"] =
        number_setting(0, 100000, 500, "tool acceleration of Cartesian lines");
    props["angular_speed_rad_s"] =
        number_setting(0, 100, 0.5, "tool rotation speed of Cartesian lines");
    props["shift"] = {{"type", "object"},
                      {"description", "the shift instruction's defaults"},
                      {"properties",
                       {{"at", {{"type", "string"}, {"description", "a frame of the cell"}}},
                        {"direction", vec3}}},
                      {"additionalProperties", false}};
    return {{"type", "object"}, {"required", {"assembly", "bus"}}, {"properties", props}};
  }

  ~ModularRobot() override { abandon_planning(); }

  // Both end the instruction at once; a plan still being made for it is told to stop.
  void cancel(cellvisor::InstructionId id) override {
    if (running_ && running_->id == id) abandon_ = true;
    AxisDevice::cancel(id);
  }
  void emergency_stop() override {
    abandon_ = true;
    AxisDevice::emergency_stop();
  }

  void configure(const Json& config, cellvisor::DeviceContext& ctx) override {
    ctx_ = &ctx;
    name_ = ctx.name();
    load_model(config);
    cellvisor::axes::BusSettings bus;
    bus.uri = cellvisor::axes::read_bus_uri(config, ctx.clock());
    bus.simulate = config.at("simulate").get<bool>();
    const int dof = model_.dof();
    const int first_node = config.at("node").get<int>();
    if (first_node + dof - 1 > 127)
      throw ConfigError("/node", "the first node id is an integer from 1 to " +
                                     std::to_string(128 - dof) + " (one node per joint, " +
                                     std::to_string(dof) + " joints)");

    sync_hz_ = config.at("sync_hz").get<double>();
    const double bitrate = config.at("bitrate").get<double>();
    const double load = csp_bits_per_second(std::size_t(dof), sync_hz_) / bitrate;
    if (load > kMaxBusLoad) {
      double fits = sync_hz_;
      while (fits > 1 && csp_bits_per_second(std::size_t(dof), fits) / bitrate > kMaxBusLoad) fits -= 1;
      throw ConfigError("/sync_hz", "sync_hz " + num(sync_hz_) + " puts an estimated " + num(std::round(load * 100)) +
                                        "% load on the " + num(bitrate / 1000) + " kbit/s bus for " +
                                        std::to_string(dof) + " axes (limit " + num(kMaxBusLoad * 100) +
                                        "%); at most " + num(std::floor(fits)) + " Hz fits");
    }
    bus_load_ = load;
    // A virtual: bus models the wire at the bit rate (arbitration, latency) unless told not to:
    // the model times every frame, which costs a long simulation time and, in real time on a
    // busy machine, can fall behind a fast CSP stream.
    const bool timing = config.at("virtual_bus_timing").get<bool>();
    bus.bus_options.bitrate = timing ? std::uint32_t(bitrate) : 0;
    const double velocity_scale = config.at("velocity_scale").get<double>();
    const double acceleration_scale = config.at("acceleration_scale").get<double>();
    const double acceleration = config.at("acceleration_rad_s2").get<double>();
    counts_per_rad_ = config.at("counts_per_rad").get<double>();
    counts_per_mm_ = config.at("counts_per_mm").get<double>();
    tolerance_rad_ = config.at("tolerance_rad").get<double>();
    const double following_error = config.at("following_error_rad").get<double>();
    settle_timeout_ = cellvisor::from_seconds(config.at("settle_timeout_s").get<double>());
    approach_m_ = config.at("approach_mm").get<double>() / 1000.0;
    gripper_ = cellvisor::from_seconds(config.at("gripper_s").get<double>());

    base_ = config.contains("base") ? pose_at(config["base"], "/base") : kin::Pose::identity();
    // Gravity is -z of the cell; the models take it in their base frame (a robot hanging upside
    // down has it along its +z).
    const kin::Vector3 gravity = base_.R.transpose() * kin::Vector3(0, 0, -9.81);
    if (parallel_) {
      std::vector<kin::RobotModel> legs;
      for (const auto& leg : parallel_->legs()) {
        legs.push_back(leg.chain);
        legs.back().set_gravity(gravity);
      }
      parallel_ = std::make_unique<kin::ParallelModel>(parallel_->with_leg_chains(std::move(legs)));
    } else {
      model_.set_gravity(gravity);
    }
    initial_q_ = kin::JointVector::Zero(dof);
    if (config.contains("initial_q")) initial_q_ = joints_at(config["initial_q"], "/initial_q");
    for (int i = 0; i < dof; ++i)
      initial_q_[i] = std::clamp(initial_q_[i], model_.joint(i).lower, model_.joint(i).upper);
    linear_speed_ = config.at("linear_speed_mm_s").get<double>() / 1000.0;
    linear_acceleration_ = config.at("linear_acceleration_mm_s2").get<double>() / 1000.0;
    angular_speed_ = config.at("angular_speed_rad_s").get<double>();
    if (parallel_) configure_parallel(config);
    if (config.contains("shift")) read_shift(config["shift"]);

    limits_.max_velocity = kin::JointVector(dof);
    limits_.max_acceleration = kin::JointVector(dof);
    rated_effort_.assign(std::size_t(dof), 0.0);
    for (int i = 0; i < dof; ++i)
      if (const auto* j = catalog_joint(i)) rated_effort_[std::size_t(i)] = j->max_effort;
    std::vector<cellvisor::axes::AxisSettings> axes;
    for (int i = 0; i < dof; ++i) {
      const auto& j = model_.joint(i);
      const double vmax = joint_velocity_limit(i);
      limits_.max_velocity[i] = vmax * velocity_scale;
      limits_.max_acceleration[i] = acceleration * acceleration_scale;
      const double cpu = counts_per_unit(i);
      cellvisor::axes::AxisSettings a;
      a.name = ctx.name() + "." + j.name;
      a.node = cellvisor::canopen::NodeId(first_node + i);
      a.min_position = std::int32_t(std::floor(j.lower * cpu));
      a.max_position = std::int32_t(std::ceil(j.upper * cpu));
      a.max_velocity = std::uint32_t(std::ceil(vmax * cpu));
      a.acceleration = std::uint32_t(std::ceil(acceleration * cpu));
      a.quick_stop_deceleration = 2 * a.acceleration;
      a.following_error_window = std::uint32_t(std::ceil(following_error * cpu));
      a.initial_position = std::int32_t(std::lround(initial_q_[i] * cpu));
      if (std::max(std::abs(j.lower), std::abs(j.upper)) * cpu > double(std::numeric_limits<std::int32_t>::max()) ||
          vmax * cpu * 2 > double(std::numeric_limits<std::int32_t>::max()))
        throw ConfigError(j.type == kin::JointType::revolute ? "/counts_per_rad" : "/counts_per_mm",
                          "joint " + j.name + " does not fit the drive's 32-bit range at this resolution");
      axes.push_back(a);
    }
    bus.sync_period = cellvisor::from_seconds(1.0 / sync_hz_);
    // A simulated drive's control period: by default its CSP cycle, the SYNC period.
    bus.simulation_tick = cellvisor::from_seconds(
        config.value("simulation_tick_ms", std::max(1.0, std::floor(1000.0 / sync_hz_))) / 1000.0);
    bus.drive.sync_tpdo = true;
    cellvisor::axes::read_bus_timing(config, bus.drive, ctx.clock());
    cellvisor::axes::read_eds(config, ctx, bus.drive);
    set_group(ctx, std::make_unique<cellvisor::axes::AxisGroup>(ctx, bus, std::move(axes)));
    group_->on_sync([this] { on_sync(); });

    kin::IkOptions ik;
    // Bounded by attempts, not by CPU time, so a solve gives the same answer on any machine.
    ik.time_budget = std::chrono::seconds(10);
    ik.max_attempts = 64;
    if (!parallel_) ik_ = std::make_unique<kin::IkSolver>(model_, ik);
  }

  // What every robot accepts; a configured one says how many joint positions "q" holds.
  static std::vector<cellvisor::InstructionSpec> instructions() {
    const Json at = {{"type", "string"}, {"description", "a frame of the cell"}};
    const Json at_args = {{"type", "object"},
                          {"required", {"at"}},
                          {"properties", {{"at", at}}},
                          {"additionalProperties", false}};
    const Json pose = {
        {"type", "object"},
        {"description", "a tool pose in the cell (m, rad)"},
        {"properties",
         {{"xyz",
           {{"type", "array"}, {"items", {{"type", "number"}}}, {"minItems", 3}, {"maxItems", 3}}},
          {"rpy",
           {{"type", "array"},
            {"items", {{"type", "number"}}},
            {"minItems", 3},
            {"maxItems", 3}}}}},
        {"additionalProperties", false}};
    const Json pose_args = {
        {"type", "object"},
        {"oneOf", Json::array({{{"required", {"pose"}}}, {{"required", {"at"}}}})},
        {"properties", {{"pose", pose}, {"at", at}}},
        {"additionalProperties", false}};
    Json linear_args = pose_args;
    linear_args["properties"]["speed_mm_s"] = {
        {"type", "number"},
        {"exclusiveMinimum", 0},
        {"description", "tool speed (default: linear_speed_mm_s)"}};
    const Json positive = {{"type", "number"}, {"exclusiveMinimum", 0}};
    const Json dome = {
        {"type", "object"},
        {"description",
         "the dome-shaped top of a cylinder, milled by a spiral from the rim to the apex"},
        {"properties",
         {{"radius_mm", positive},
          {"height_mm", positive},
          {"stepover_mm", positive},
          {"stock_mm", {{"type", "number"}, {"minimum", 0}}},
          {"pass", {{"enum", {"rough", "finish"}}}}}},
        {"additionalProperties", false}};
    const Json mill_args = {
        {"type", "object"},
        {"oneOf", Json::array({{{"required", {"path"}}}, {{"required", {"dome"}}}})},
        {"properties",
         {{"at",
           {{"type", "string"},
            {"description",
             "the frame the path is given in (required for a dome: the centre of the cylinder's "
             "top, z into the material)"}}},
          {"path",
           {{"type", "string"},
            {"description",
             "a CSV of tool poses x, y, z[, roll, pitch, yaw] (m, rad), relative to the cell "
             "file"}}},
          {"dome", dome},
          {"feed_mm_s",
           {{"type", "number"},
            {"exclusiveMinimum", 0},
            {"description", "feed along the path (default 50)"}}},
          {"force_n",
           {{"type", "array"},
            {"items", {{"type", "number"}}},
            {"minItems", 3},
            {"maxItems", 3},
            {"description",
             "the cutting force the material exerts on the tool along the path, in the tool "
             "frame (N); the actuators' efforts against it and gravity are checked against "
             "their rated efforts"}}},
          {"program", {{"type", "string"}, {"description", "a name for the journal"}}}}},
        {"additionalProperties", false}};
    return {
        {"move_pose",
         "move the tool to a pose or a frame of the cell (IK, then a joint-space trajectory)",
         pose_args},
        {"move_linear",
         "move the tool along a straight Cartesian line to a pose or frame, sampled at the SYNC "
         "rate; refused before "
         "any motion when a sample is out of reach or too near a singularity",
         linear_args},
        {"mill_path",
         "mill a tool path (a CSV of poses or a generated dome) at a feed, streamed at the SYNC "
         "rate: approach above "
         "its start, the path, retreat; every sample checked before anything moves",
         mill_args},
        {"move_joints",
         "move to joint positions (rad, or m for prismatic joints) along a joint-space trajectory",
         Json{{"type", "object"},
              {"required", {"q"}},
              {"properties", {{"q", {{"type", "array"}, {"items", {{"type", "number"}}}}}}},
              {"additionalProperties", false}}},
        {"move_to", "move the tool to a frame of the cell (IK from the current position)", at_args},
        {"pick", "approach above a frame, move to it, close the gripper, retreat", at_args},
        {"place", "approach above a frame, move to it, open the gripper, retreat", at_args},
        {"shift",
         "shift a row of parts by one pitch towards a frame: take the next part and drag it onto "
         "the frame",
         Json{{"type", "object"},
              {"properties", {{"pitch_mm", {{"type", "number"}, {"minimum", 0}}}, {"at", at}}},
              {"additionalProperties", false}}}};
  }

  cellvisor::DeviceDescription describe() const override {
    cellvisor::DeviceDescription d;
    d.type = "modular_robot";
    d.instructions = instructions();
    Json& q = d.instructions[3].args_schema["properties"]["q"];
    q["minItems"] = model_.dof();
    q["maxItems"] = model_.dof();
    d.model = drawing_model();
    return d;
  }

  Json status() const override {
    Json s = base_status();
    s["gripper"] = gripper_closed_ ? "closed" : "open";
    s["model"] = model_.name();
    s["joints"] = Json::array();
    s["sync_hz"] = sync_hz_;
    s["estimated_bus_load"] = bus_load_;
    for (const auto& j : model_.joints()) s["joints"].push_back(j.name);
    if (group_ && group_->open()) {
      const auto q = measured();
      s["q"] = joints_json(q);
      if (parallel_)
        parallel_status(q, s);
      else
        s["tool"] = pose_json(base_ * kin::forward_kinematics(model_, q));
      Json drives = Json::array();
      for (std::size_t i = 0; i < group_->size(); ++i) {
        const auto& d = group_->drive(i);
        drives.push_back({{"name", d.name()},
                          {"node", d.node()},
                          {"state", cia402::to_string(d.state())},
                          {"following_error", d.following_error() / counts_per_unit(int(i))},
                          {"feedback", d.feedback_plan()}});
      }
      s["drives"] = drives;
      s["bus_load"] = group_->master().bus().statistics().load;
    }
    if (running_) {
      s["running"] = running_->name;
      s["segment"] = running_->segment;
      s["segments"] = running_->program.size();
    }
    return s;
  }

 private:
  struct Plan {
    std::vector<Segment> program;
    std::string code, message;  // a refusal
    Json target;                // for the result
    kin::JointVector peak_effort;  // per actuator, over the tool paths followed (N m or N)
    const std::atomic<bool>* abandon = nullptr;  // set: stop planning, the plan is not wanted
  };

  // What a tool motion (move_pose, move_linear, mill_path) takes from the cell and the device's
  // state, read on the executor; planning it from there reads only the model and settings.
  struct ToolMotion {
    std::string name;
    std::vector<kin::Pose> waypoints;  // mill_path: in the cell
    kin::Pose target;                  // move_pose, move_linear: in the cell
    double feed = 0, length = 0;       // mill_path
    kin::Wrench cutting;               // mill_path: on the tool, in the tool frame
    kin::JointVector q, all;           // where it starts (all: every joint of a parallel robot)
    std::string cache_key;
  };
  static bool is_tool_motion(const std::string& name) {
    return name == "move_pose" || name == "move_linear" || name == "mill_path";
  }

  // The generated model as a viewer draws it (docs/api.md, device.model): every joint's frame
  // at q = 0 relative to its parent, its axis and limits; the catalog's bodies on the links they
  // move with; the base's pose in the cell. A viewer applies T_parent,i(0) * exp([axis] q_i)
  // down each chain with the joint positions device.status reports ("q", or for a closed chain
  // "all_joints"), and needs no kinematics of its own.
  Json drawing_model() const {
    Json joints = Json::array(), visuals = Json::array();
    const auto add_visual = [&](const kin::Visual& v, const Json& link) {
      const auto& g = v.geometry;
      Json j = {{"link", link}, {"origin", pose_json(g.origin)}};
      if (g.shape == kin::Geometry::Shape::box) {
        j["shape"] = "box";
        j["size"] = {g.size.x(), g.size.y(), g.size.z()};
      } else {
        j["shape"] = "cylinder";
        j["radius"] = g.size.x();
        j["length"] = g.size.y();
      }
      visuals.push_back(std::move(j));
    };
    const auto add_chain = [&](const kin::RobotModel& chain, int offset, const std::vector<bool>* actuated) {
      for (int i = 0; i < chain.dof(); ++i) {
        const auto& j = chain.joint(i);
        joints.push_back({{"name", parallel_ ? parallel_->joint_name(offset + i) : j.name},
                          {"type", j.type == kin::JointType::revolute ? "revolute" : "prismatic"},
                          {"parent", j.parent < 0 ? -1 : j.parent + offset},
                          {"origin", pose_json(j.origin)},
                          {"axis", {j.axis.x(), j.axis.y(), j.axis.z()}},
                          {"limits", {j.lower, j.upper}},
                          {"actuated", actuated ? bool((*actuated)[std::size_t(i)]) : true}});
      }
      for (const auto& v : chain.visuals()) add_visual(v, v.link < 0 ? -1 : v.link + offset);
    };
    Json m = {{"format", "cellvisor-drawing/1"}, {"base", pose_json(base_)}};
    if (parallel_) {
      m["name"] = parallel_->name();
      m["kind"] = "parallel";
      m["positions"] = "all_joints";
      Json legs = Json::array();
      for (const auto& leg : parallel_->legs()) {
        add_chain(leg.chain, leg.offset, &leg.actuated);
        legs.push_back({{"name", leg.name},
                        {"first_joint", leg.offset},
                        {"joints", leg.chain.dof()},
                        {"platform", {{"parent", leg.offset + leg.chain.dof() - 1},
                                      {"origin", pose_json(leg.chain.tool())}}}});
      }
      m["legs"] = std::move(legs);
      for (const auto& v : parallel_->base_visuals()) add_visual(v, -1);
      for (const auto& v : parallel_->platform_visuals()) add_visual(v, "platform");
      const auto& leg0 = parallel_->legs().front();
      m["platform"] = {{"parent", leg0.offset + leg0.chain.dof() - 1},
                       {"origin", pose_json(leg0.chain.tool())}};
      m["tool"] = {{"parent", "platform"}, {"origin", pose_json(parallel_->tool())}};
    } else {
      m["name"] = model_.name();
      m["kind"] = "serial";
      m["positions"] = "q";
      add_chain(model_, 0, nullptr);
      m["tool"] = {{"parent", model_.tool_parent()}, {"origin", pose_json(model_.tool())}};
    }
    m["joints"] = std::move(joints);
    m["visuals"] = std::move(visuals);
    return m;
  }

  void load_model(const Json& config) {
    const auto assembly = ctx_->resolve_path(config["assembly"].get<std::string>());
    try {
      if (config.contains("catalog")) {
        catalog_ = std::make_unique<kin::ModuleCatalog>(kin::ModuleCatalog::load_file(
            ctx_->resolve_path(config["catalog"].get<std::string>())));
      }
    } catch (const kin::KinematicsError& e) {
      throw ConfigError("/catalog", e.what());
    }
    try {
      aim_ = std::make_unique<kin::AssemblyIncidenceMatrix>(kin::AssemblyIncidenceMatrix::load_file(assembly, catalog_.get()));
      if (aim_->parallel()) {
        parallel_ = std::make_unique<kin::ParallelModel>(kin::ParallelModel::generate(*aim_));
        model_ = actuator_model(*parallel_);
      } else {
        model_ = kin::generate_model(*aim_);
      }
    } catch (const kin::KinematicsError& e) {
      throw ConfigError("/assembly", e.what());
    } catch (const std::exception& e) {
      throw ConfigError("/assembly", "assembly " + assembly.string() + ": " + e.what());
    }
    if (model_.dof() == 0) throw ConfigError("/assembly", "assembly " + assembly.string() + " has no actuated joint");
    if (config.contains("tool")) {
      if (parallel_) throw ConfigError("/tool", "a parallel robot's tool is set in its assembly");
      model_.set_tool(model_.tool() * pose_at(config["tool"], "/tool"));
    }
  }

  // The catalog's spec of a model joint ("j1" is instance j1's only joint, "wrist.pitch" joint
  // pitch of instance wrist, "leg1/j1a" joint j1a of leg 1), or null.
  const kin::JointSpec* catalog_joint(int i) const {
    std::string name = model_.joint(i).name;
    if (const auto slash = name.find('/'); slash != std::string::npos)
      name = name.substr(slash + 1);  // leg/joint
    const auto dot = name.find('.');
    const int inst = aim_->find_instance(dot == std::string::npos ? name : name.substr(0, dot));
    if (inst < 0) return nullptr;
    const auto* spec = aim_->instances()[std::size_t(inst)].spec;
    for (const auto& j : spec->joints)
      if (dot == std::string::npos || j.name == name.substr(dot + 1)) return &j;
    return nullptr;
  }
  // Its velocity limit; 1 rad/s (or m/s) where the catalog gives none.
  double joint_velocity_limit(int i) const {
    const auto* j = catalog_joint(i);
    return j && j->max_velocity > 0 ? j->max_velocity : 1.0;
  }

  // Why a path sample (actuators q moving at qd, accelerating at qdd; every joint `all` of a
  // parallel robot) needs more of an actuator than its rated effort, against gravity, the
  // robot's own inertia and `wrench` (the environment's on the tool, in the tool frame); empty
  // if none does.
  // The efforts are added to `peak` (the largest magnitude per actuator so far).
  std::string effort_problem(const kin::JointVector& q, const kin::JointVector& all,
                             const kin::JointVector& qd, const kin::JointVector& qdd,
                             const kin::Wrench& wrench, kin::JointVector& peak) const {
    kin::JointVector tau;
    try {
      tau = parallel_ ? kin::actuator_inverse_dynamics(*parallel_, all, qd, qdd, wrench)
                      : kin::inverse_dynamics(model_, q, qd, qdd, wrench);
    } catch (const kin::KinematicsError& e) {
      return e.what();
    }
    peak = peak.cwiseMax(tau.cwiseAbs());
    for (int i = 0; i < model_.dof(); ++i) {
      const double rated = rated_effort_[std::size_t(i)];
      if (rated > 0 && std::abs(tau[i]) > rated) {
        const char* unit = model_.joint(i).type == kin::JointType::prismatic ? " N" : " N m";
        return "joint " + model_.joint(i).name + " would need " + num(std::abs(tau[i])) + unit +
               " against gravity, its acceleration and the tool force, more than its rated " +
               num(rated) + unit;
      }
    }
    return {};
  }

  double counts_per_unit(int i) const {
    return model_.joint(i).type == kin::JointType::revolute ? counts_per_rad_ : counts_per_mm_ * 1000.0;
  }

  kin::JointVector joints_at(const Json& j, const std::string& ptr) const {
    if (!j.is_array() || int(j.size()) != model_.dof())
      throw ConfigError(ptr, "expected " + std::to_string(model_.dof()) + " joint positions");
    kin::JointVector q(model_.dof());
    for (int i = 0; i < model_.dof(); ++i) {
      if (!j[std::size_t(i)].is_number()) throw ConfigError(ptr + "/" + std::to_string(i), "expected a number");
      q[i] = j[std::size_t(i)].get<double>();
    }
    return q;
  }

  void read_shift(const Json& s) {
    if (s.contains("at")) {
      shift_at_ = s["at"].get<std::string>();
      if (!ctx_->frame(shift_at_)) throw ConfigError("/shift/at", "the cell has no frame \"" + shift_at_ + "\"");
    }
    if (s.contains("direction")) {
      shift_direction_ = vec3_at(s["direction"], "/shift/direction");
      if (shift_direction_.norm() < 1e-9) throw ConfigError("/shift/direction", "the direction must not be zero");
      shift_direction_.normalize();
    }
  }

  kin::JointVector measured() const {
    kin::JointVector q(model_.dof());
    for (int i = 0; i < model_.dof(); ++i) q[i] = group_->drive(std::size_t(i)).position() / counts_per_unit(i);
    return q;
  }

  // A cell frame in the robot's base coordinates, or a refusal.
  std::optional<kin::Pose> frame_pose(const std::string& name, Plan& plan) const {
    auto f = ctx_->frame(name);
    if (!f) {
      plan.code = "unknown_frame";
      plan.message = "the cell has no frame \"" + name + "\"";
      return std::nullopt;
    }
    try {
      return pose_at(*f, "/frames/" + name);
    } catch (const ConfigError& e) {
      plan.code = "invalid_frame";
      plan.message = "frame \"" + name + "\": " + e.what();
      return std::nullopt;
    }
  }

  // IK to a pose given in cell coordinates; false (with the refusal in plan) when out of reach.
  bool solve(const kin::Pose& in_cell, const kin::JointVector& seed, const std::string& what, kin::JointVector& q,
             Plan& plan) const {
    const auto r = ik_->solve(base_.inverse() * in_cell, seed);
    if (!r.converged) {
      plan.code = "out_of_reach";
      plan.message = what + " at [" + num(in_cell.p.x()) + ", " + num(in_cell.p.y()) + ", " + num(in_cell.p.z()) +
                     "] m is out of reach of " + name_ + " (best " + num(r.position_error * 1000) + " mm, " +
                     num(r.orientation_error) + " rad away, within the joint limits); nothing moved";
      return false;
    }
    q = r.q;
    return true;
  }

  bool move(const kin::JointVector& from, const kin::JointVector& to, const std::string& what, Plan& plan) const {
    auto t = kin::plan_joint_move(model_, from, to, limits_, kin::Profile::trapezoidal, 1.0 / sync_hz_);
    if (!t.ok) {
      plan.code = "trajectory_refused";
      plan.message = what + ": " + t.reason + "; nothing moved";
      return false;
    }
    plan.program.push_back(Segment{what, std::move(t), false});
    return true;
  }

  void grip(bool close, const std::string& what, Plan& plan) {
    plan.program.push_back(Segment{what, {}, close});
  }

  static kin::Pose above(const kin::Pose& p, double height) {
    kin::Pose a = p;
    a.p.z() += height;
    return a;
  }

  // Approach above `at`, down to it, the gripper action, back up. Appends to plan; q is where it ends.
  bool approach_and(const std::string& name, const kin::Pose& at, std::optional<bool> close, kin::JointVector& q,
                    Plan& plan) {
    kin::JointVector qa, qt;
    const std::string label = "\"" + name + "\"";
    if (!solve(above(at, approach_m_), q, "the approach above " + label, qa, plan)) return false;
    if (!solve(at, qa, label, qt, plan)) return false;
    if (!move(q, qa, "approach " + label, plan) || !move(qa, qt, "move to " + label, plan)) return false;
    if (close) grip(*close, (*close ? "close the gripper at " : "open the gripper at ") + label, plan);
    if (!move(qt, qa, "retreat from " + label, plan)) return false;
    q = qa;
    return true;
  }

  // `from`, or where the joints stand (a reading a count beyond a limit is still the limit).
  kin::JointVector start_joints(const kin::JointVector* from) const {
    kin::JointVector q = from ? *from : measured();
    for (int i = 0; i < model_.dof(); ++i)
      q[i] = std::clamp(q[i], model_.joint(i).lower, model_.joint(i).upper);
    return q;
  }

  // Plans from `from`, or from where the joints stand.
  Plan plan(const std::string& name, const Json& args, const kin::JointVector* from = nullptr) {
    Plan p;
    kin::JointVector q = start_joints(from);
    auto refuse = [&p](std::string code, std::string message) {
      p.program.clear();
      p.code = std::move(code);
      p.message = std::move(message);
      return p;
    };
    if (is_tool_motion(name)) {
      ToolMotion m;
      if (!tool_plan_settled(name, args, q, from == &initial_q_, m, p)) {
        plan_tool_motion(m, p);
        keep_plan(m, p);
      }
      return p;
    }
    if (name == "move_joints") {
      if (!args.contains("q") || !args["q"].is_array() || int(args["q"].size()) != model_.dof())
        return refuse("invalid_args", "move_joints takes \"q\": " + std::to_string(model_.dof()) + " joint positions");
      kin::JointVector goal(model_.dof());
      for (int i = 0; i < model_.dof(); ++i) {
        const Json& v = args["q"][std::size_t(i)];
        if (!v.is_number()) return refuse("invalid_args", "q[" + std::to_string(i) + "] is not a number");
        goal[i] = v.get<double>();
      }
      if (const int bad = model_.first_violation(goal); bad >= 0) {
        const auto& j = model_.joint(bad);
        return refuse("joint_limit", "joint " + j.name + " target " + num(goal[bad]) + " is outside its limits [" +
                                         num(j.lower) + ", " + num(j.upper) + "]; nothing moved");
      }
      if (!move(q, goal, "move_joints", p)) return p;
      if (parallel_) {
        auto seed = assembled_seed(q, from == &initial_q_);
        if (!stays_assembled(p.program.back(), seed, p)) return refuse(p.code, p.message);
      }
      p.target = {{"q", joints_json(goal)}};
      return p;
    }
    const std::string at = args.contains("at") && args["at"].is_string() ? args["at"].get<std::string>() : shift_at_;
    if (at.empty())
      return refuse("invalid_args", name == "shift" ? "shift needs a frame: give \"at\" or configure shift.at"
                                                    : name + " needs \"at\": a frame of the cell");
    auto target = frame_pose(at, p);
    if (!target) return p;
    p.target = {{"at", at}, {"frame", pose_json(*target)}};
    if (name == "move_to") {
      kin::JointVector goal;
      if (!solve(*target, q, "frame \"" + at + "\"", goal, p) || !move(q, goal, "move to \"" + at + "\"", p)) return p;
      return p;
    }
    if (name == "pick" || name == "place") {
      approach_and(at, *target, name == "pick", q, p);
      return p;
    }
    // shift: take the next part, one pitch along the row, and drag it onto the frame.
    const double pitch = args.value("pitch_mm", 0.0) / 1000.0;
    kin::Pose next = *target;
    next.p += shift_direction_ * pitch;
    kin::JointVector qa, qn, qt;
    const std::string label = "the part one pitch from \"" + at + "\"";
    if (!solve(above(next, approach_m_), q, "the approach above " + label, qa, p) || !solve(next, qa, label, qn, p) ||
        !solve(*target, qn, "frame \"" + at + "\"", qt, p))
      return p;
    if (!move(q, qa, "approach " + label, p) || !move(qa, qn, "move to " + label, p)) return p;
    grip(true, "close the gripper on " + label, p);
    if (!move(qn, qt, "drag it onto \"" + at + "\"", p)) return p;
    grip(false, "open the gripper at \"" + at + "\"", p);
    kin::JointVector qr;
    if (!solve(above(*target, approach_m_), qt, "the retreat above \"" + at + "\"", qr, p) ||
        !move(qt, qr, "retreat from \"" + at + "\"", p))
      return p;
    p.target["pitch_mm"] = pitch * 1000.0;
    return p;
  }

  // ---- parallel robots and tool paths ------------------------------------------------------

  // The actuated joints of a closed chain as a joint list (names "leg1/j1a", the legs' types
  // and limits), so the drives, limits and joint-space trajectories treat them as any robot's.
  static kin::RobotModel actuator_model(const kin::ParallelModel& pm) {
    std::vector<kin::Joint> joints;
    for (int index : pm.actuated_indices()) {
      for (const auto& leg : pm.legs()) {
        if (index < leg.offset || index >= leg.offset + leg.chain.dof()) continue;
        kin::Joint j = leg.chain.joint(index - leg.offset);
        j.name = pm.joint_name(index);
        j.parent = int(joints.size()) - 1;
        j.origin = kin::Pose::identity();
        joints.push_back(j);
      }
    }
    return kin::RobotModel(pm.name() + " (actuators)", std::move(joints), kin::Pose::identity());
  }

  // The assembled configuration the robot starts in: home (each leg's solution farthest inside
  // its limits) unless initial_q gives the actuators, then forward kinematics from home.
  void configure_parallel(const Json& config) {
    max_condition_ = config.at("max_condition").get<double>();
    kin::ParallelOptions options;
    options.max_condition = max_condition_;
    parallel_ik_ = std::make_unique<kin::ParallelIk>(*parallel_, options);
    options.max_joint_step = 0.2;  // a path's samples are close: a bigger step is a branch change
    path_ik_ = std::make_unique<kin::ParallelIk>(*parallel_, options);
    const auto home = parallel_ik_->solve_centred(parallel_->home());
    if (!home.ok)
      throw ConfigError("/assembly", "the assembly's home pose cannot be taken: " + home.reason);
    initial_all_ = home.q;
    if (config.contains("initial_q")) {
      const auto fk = kin::forward_kinematics(*parallel_, initial_q_, home.q);
      if (!fk.converged)
        throw ConfigError("/initial_q", "the platform cannot be assembled there: " + fk.reason);
      initial_all_ = fk.q;
    } else {
      initial_q_ = parallel_->actuated(initial_all_);
    }
    last_all_ = initial_all_;
  }

  // Every joint of the closed chain for these actuator positions (forward kinematics seeded by
  // the last configuration found), or nothing when the loops do not close near it.
  std::optional<kin::JointVector> assembled(const kin::JointVector& actuated) const {
    const auto fk = kin::forward_kinematics(*parallel_, actuated, last_all_);
    if (!fk.converged) return std::nullopt;
    last_all_ = fk.q;
    return fk.q;
  }

  kin::JointVector assembled_seed(const kin::JointVector& actuated, bool initial) const {
    if (initial) return initial_all_;
    if (auto all = assembled(actuated)) return *all;
    return last_all_;
  }

  // A joint-space trajectory of the actuators keeps the platform assembled and away from
  // singularities: forward kinematics along every sample, each seeded by the one before.
  bool stays_assembled(const Segment& seg, kin::JointVector& all, Plan& plan) const {
    const auto& samples = seg.trajectory.samples;
    for (std::size_t k = 0; k < samples.size(); ++k) {
      const auto fk = kin::forward_kinematics(*parallel_, samples[k].q, all);
      const double measure = fk.converged ? kin::singularity_measure(*parallel_, fk.q) : 0;
      if (!fk.converged || fk.mode_changed || (max_condition_ > 0 && measure > max_condition_)) {
        plan.code = "path_refused";
        plan.message =
            seg.what + ": sample " + std::to_string(k) + " of " + std::to_string(samples.size()) +
            ": " +
            (!fk.converged ? fk.reason
             : fk.mode_changed
                 ? std::string("the platform would change its assembly mode")
                 : "the pose is too close to a singularity: the forward Jacobian's condition " +
                       num(measure) + " exceeds the bound " + num(max_condition_)) +
            "; nothing moved";
        return false;
      }
      all = fk.q;
    }
    return true;
  }

  void parallel_status(const kin::JointVector& q, Json& s) const {
    const auto all = assembled(q);
    if (!all) {
      s["assembly"] = "the loops do not close at the measured actuator positions";
      return;
    }
    const kin::Pose tool = parallel_->tool_pose(*all);
    s["tool"] = pose_json(base_ * tool);
    s["platform"] = pose_json(base_ * tool * parallel_->tool().inverse());
    s["singularity_measure"] = kin::singularity_measure(*parallel_, *all);
    Json joints = Json::array();
    const auto& act = parallel_->actuated_indices();
    for (int i = 0; i < parallel_->joint_count(); ++i)
      joints.push_back({{"name", parallel_->joint_name(i)},
                        {"q", (*all)[i]},
                        {"actuated", std::find(act.begin(), act.end(), i) != act.end()}});
    s["all_joints"] = joints;
  }

  // The tool pose in the cell for joints q (all joints of a parallel robot in `all`).
  kin::Pose tool_in_cell(const kin::JointVector& q, const kin::JointVector& all) const {
    return base_ * (parallel_ ? parallel_->tool_pose(all) : kin::forward_kinematics(model_, q));
  }

  // The target of move_pose and move_linear: "pose" {xyz, rpy}, or "at" a frame.
  std::optional<kin::Pose> target_pose(const std::string& name, const Json& args,
                                       Plan& plan) const {
    if (args.contains("pose")) {
      try {
        plan.target = {{"pose", args["pose"]}};
        return pose_at(args["pose"], "/pose");
      } catch (const ConfigError& e) {
        plan.code = "invalid_args";
        plan.message = name + ": " + e.what();
        return std::nullopt;
      }
    }
    if (args.contains("at") && args["at"].is_string()) {
      const std::string at = args["at"].get<std::string>();
      auto f = frame_pose(at, plan);
      if (f) plan.target = {{"at", at}, {"frame", pose_json(*f)}};
      return f;
    }
    plan.code = "invalid_args";
    plan.message = name + " takes \"pose\" {\"xyz\", \"rpy\"} or \"at\": a frame of the cell";
    return std::nullopt;
  }

  // A trajectory through tool poses (cell coordinates), one per SYNC: each solved by IK seeded
  // by the sample before (parallel robots: on the same branch, within the singularity bound),
  // the actuators' speed between samples within their limits, and every sample's actuator
  // efforts (gravity, inertia, `wrench`) within their ratings. The velocities and
  // accelerations are central differences over the samples, the robot at rest before the first
  // and after the last (paths start and end at rest). q (and all, for a parallel robot) are
  // where it starts and, on success, where it ends.
  bool follow(const std::vector<kin::Pose>& poses, const std::string& what, kin::JointVector& q,
              kin::JointVector& all, Plan& plan, const kin::Wrench& wrench = {}) const {
    const double period = 1.0 / sync_hz_;
    kin::Trajectory t;
    const auto n = poses.size();
    auto refuse = [&](std::size_t k, const std::string& why) {
      const auto& p = poses[k].p;
      plan.code = "path_refused";
      plan.message = what + ": sample " + std::to_string(k) + " of " + std::to_string(n) + " at [" +
                     num(p.x()) + ", " + num(p.y()) + ", " + num(p.z()) + "] m: " + why +
                     "; nothing moved";
      return false;
    };
    // Sample k's rates and efforts are known once sample k + 1 is solved: `held` is sample k's
    // every joint (parallel robots), `before` sample k - 1's actuators.
    kin::JointVector before = q, held = all;
    if (plan.peak_effort.size() != model_.dof()) plan.peak_effort = kin::JointVector::Zero(model_.dof());
    auto settle = [&](std::size_t k, const kin::JointVector& after) {
      kin::TrajectorySample& s = t.samples[k];
      s.qd = (after - before) / (2 * period);
      s.qdd = (after - 2 * s.q + before) / (period * period);
      before = s.q;
      return effort_problem(s.q, held, s.qd, s.qdd, wrench, plan.peak_effort);
    };
    kin::JointVector prev = q;
    for (std::size_t k = 0; k < n; ++k) {
      if (plan.abandon && k % 64 == 0 && plan.abandon->load(std::memory_order_relaxed)) {
        plan.code = "cancelled";
        plan.message = what + ": planning abandoned";
        return false;
      }
      const kin::Pose in_base = base_.inverse() * poses[k];
      kin::JointVector qk;
      if (parallel_) {
        const auto r = (k == 0 ? parallel_ik_ : path_ik_)->solve(in_base, all);
        if (!r.ok) return refuse(k, r.reason);
        all = r.q;
        qk = parallel_->actuated(r.q);
      } else {
        const auto r = ik_->solve(in_base, prev);
        if (!r.converged)
          return refuse(k, "out of reach of " + name_ + " (best " +
                               num(r.position_error * 1000) + " mm, " + num(r.orientation_error) +
                               " rad away, within the joint limits)");
        qk = r.q;
      }
      if (k > 0)
        for (int i = 0; i < model_.dof(); ++i) {
          const double speed = std::abs(qk[i] - prev[i]) / period;
          if (speed > limits_.max_velocity[i] * 1.001)
            return refuse(k, "joint " + model_.joint(i).name + " would move at " + num(speed) +
                                 " (limit " + num(limits_.max_velocity[i]) +
                                 "); lower the speed or feed");
        }
      if (k > 0) {
        if (auto why = settle(k - 1, qk); !why.empty()) return refuse(k - 1, why);
      }
      held = all;
      kin::TrajectorySample s;
      s.t = double(k) * period;
      s.q = qk;
      t.samples.push_back(std::move(s));
      prev = qk;
    }
    if (n > 0)
      if (auto why = settle(n - 1, prev); !why.empty()) return refuse(n - 1, why);
    t.ok = true;
    t.duration = t.samples.empty() ? 0 : t.samples.back().t;
    plan.program.push_back(Segment{what, std::move(t), false});
    q = prev;
    return true;
  }

  bool line_to(const kin::Pose& to, double speed, const std::string& what, kin::JointVector& q,
               kin::JointVector& all, Plan& plan) const {
    const kin::Pose from = tool_in_cell(q, all);
    const double seconds =
        std::max((to.p - from.p).norm() / speed,
                 kin::log_so3(from.R.transpose() * to.R).norm() / angular_speed_);
    if (!(seconds * sync_hz_ <= kMaxPathSamples)) {
      plan.code = "invalid_args";
      plan.message = what + ": the line would take " + num(seconds) + " s, more than " +
                     num(kMaxPathSamples) + " samples at " + num(sync_hz_) + " Hz";
      return false;
    }
    const auto poses = line_samples(from, to, speed, linear_acceleration_, angular_speed_,
                                    4 * angular_speed_, 1.0 / sync_hz_);
    return follow(poses, what, q, all, plan);
  }

  // mill_path's waypoints in the cell, from the CSV file or the dome, in the frame "at".
  std::optional<std::vector<kin::Pose>> mill_waypoints(const Json& args, Plan& plan) const {
    auto fail = [&](const std::string& why) {
      plan.code = "invalid_args";
      plan.message = "mill_path: " + why;
      return std::nullopt;
    };
    kin::Pose frame = kin::Pose::identity();
    if (args.contains("at")) {
      if (!args["at"].is_string()) return fail("\"at\" names a frame of the cell");
      auto f = frame_pose(args["at"].get<std::string>(), plan);
      if (!f) return std::nullopt;
      frame = *f;
    }
    std::vector<kin::Pose> local;
    if (args.contains("dome")) {
      const Json& d = args["dome"];
      if (!args.contains("at")) return fail("a dome needs \"at\": the frame of the cylinder's top");
      if (!d.is_object())
        return fail("\"dome\" is an object {radius_mm, height_mm, stepover_mm, stock_mm, pass}");
      const std::string pass = d.value("pass", "finish");
      if (pass != "rough" && pass != "finish") return fail("dome pass is \"rough\" or \"finish\"");
      DomeSpec spec;
      try {
        spec.radius = d.value("radius_mm", 75.0) / 1000.0;
        spec.height = d.value("height_mm", 20.0) / 1000.0;
        spec.stepover = d.value("stepover_mm", pass == "rough" ? 10.0 : 4.0) / 1000.0;
        spec.stock = d.value("stock_mm", pass == "rough" ? 1.0 : 0.0) / 1000.0;
        local = dome_path(spec);
      } catch (const std::exception& e) {
        return fail(std::string("dome: ") + e.what());
      }
      plan.target["pass"] = pass;
    } else if (args.contains("path") && args["path"].is_string()) {
      try {
        local = read_pose_csv(ctx_->resolve_path(args["path"].get<std::string>()));
      } catch (const std::exception& e) {
        return fail(e.what());
      }
    } else {
      return fail("give \"path\": a CSV of poses, or \"dome\": {...}");
    }
    for (auto& p : local) p = frame * p;
    return local;
  }

  // A tool motion's plan up to the part that takes time: true with `p` final when the motion
  // is refused or was planned before from this start (p is then that plan); false with `m`
  // ready for plan_tool_motion(m, p).
  bool tool_plan_settled(const std::string& name, const Json& args, const kin::JointVector& q,
                         bool initial, ToolMotion& m, Plan& p) {
    if (!prepare_tool_motion(name, args, q, initial, m, p)) return true;
    const auto hit = plan_cache_.find(m.cache_key);
    if (hit == plan_cache_.end()) return false;
    ctx_->logger().debug(name + ": the plan made before for this start is reused");
    p = hit->second;
    return true;
  }

  // A tool path takes thousands of IK solutions to plan; a cell repeats the same passes from
  // the same place (check() plans the first from the initial joints), so a plan is kept for the
  // next time the same instruction starts at the same drive increments.
  void keep_plan(const ToolMotion& m, const Plan& p) {
    if (!p.code.empty()) return;
    if (plan_cache_.size() >= 8) plan_cache_.clear();
    plan_cache_.emplace(m.cache_key, p);
  }

  // move_pose, move_linear and mill_path from joints q: their targets or waypoints in the cell
  // and their arguments checked, into m; false with the refusal in plan.
  bool prepare_tool_motion(const std::string& name, const Json& args, const kin::JointVector& q,
                           bool initial, ToolMotion& m, Plan& plan) {
    auto refuse = [&plan](std::string why) {
      plan.program.clear();
      plan.code = "invalid_args";
      plan.message = std::move(why);
      return false;
    };
    m.name = name;
    m.q = q;
    m.all = parallel_ ? assembled_seed(q, initial) : kin::JointVector();
    m.cache_key = name + args.dump();
    for (int i = 0; i < model_.dof(); ++i)
      m.cache_key += " " + std::to_string(std::lround(q[i] * counts_per_unit(i)));
    try {
      if (name != "mill_path") {
        const auto target = target_pose(name, args, plan);
        if (!target) return false;
        m.target = *target;
        if (name == "move_linear")
          m.feed = args.value("speed_mm_s", linear_speed_ * 1000) / 1000.0;
        return true;
      }
      auto waypoints = mill_waypoints(args, plan);
      if (!waypoints) return false;
      m.waypoints = std::move(*waypoints);
      m.feed = args.value("feed_mm_s", 50.0) / 1000.0;
      if (!(m.feed > 0)) return refuse("mill_path: feed_mm_s must be positive");
      for (std::size_t i = 1; i < m.waypoints.size(); ++i)
        m.length += (m.waypoints[i].p - m.waypoints[i - 1].p).norm();
      if (!(m.length / m.feed * sync_hz_ <= kMaxPathSamples))
        return refuse("mill_path: the path (" + num(m.length * 1000) + " mm at " +
                      num(m.feed * 1000) + " mm/s) would take more than " +
                      num(kMaxPathSamples) + " samples at " + num(sync_hz_) + " Hz");
      if (args.contains("force_n")) {
        const Json& f = args["force_n"];
        if (!f.is_array() || f.size() != 3 || !f[0].is_number() || !f[1].is_number() ||
            !f[2].is_number())
          return refuse("mill_path: force_n is [fx, fy, fz] in newtons, in the tool frame");
        m.cutting.force =
            kin::Vector3(f[0].get<double>(), f[1].get<double>(), f[2].get<double>());
        plan.target["force_n"] = f;
      }
      if (args.contains("program")) plan.target["program"] = args["program"];
      if (args.contains("at")) plan.target["at"] = args["at"];
      plan.target["length_mm"] = m.length * 1000;
      plan.target["feed_mm_s"] = m.feed * 1000;
      return true;
    } catch (const Json::exception& e) {  // an argument of the wrong type
      return refuse(name + ": " + e.what());
    }
  }

  // Plans a prepared tool motion: reads the model and the settings only (no context, no
  // drive), so it may run off the executor.
  void plan_tool_motion(const ToolMotion& m, Plan& plan) const {
    kin::JointVector q = m.q, all = m.all;
    auto refuse_all = [&plan] { plan.program.clear(); };
    if (m.name == "mill_path") {
      const auto samples = resample(m.waypoints, m.feed, linear_acceleration_, 1.0 / sync_hz_);
      // Approach and retreat along the tool axis, away from the material.
      const auto away = [this](const kin::Pose& p) {
        kin::Pose a = p;
        a.p -= p.R.col(2) * approach_m_;
        return a;
      };
      if (!line_to(away(samples.front()), linear_speed_,
                   "mill_path: the approach above the path's start", q, all, plan) ||
          !line_to(samples.front(), linear_speed_, "mill_path: the plunge to the path's start", q,
                   all, plan) ||
          !follow(samples, "mill_path", q, all, plan, m.cutting) ||
          !line_to(away(samples.back()), linear_speed_,
                   "mill_path: the retreat from the path's end", q, all, plan))
        return refuse_all();
      plan.target["samples"] = samples.size();
    } else if (m.name == "move_linear") {
      if (!line_to(m.target, m.feed, "move_linear", q, all, plan)) return refuse_all();
    } else {
      // move_pose: IK at the target, a joint-space trajectory; a parallel robot's checked for
      // staying assembled all the way.
      kin::JointVector goal;
      if (parallel_) {
        const auto r = parallel_ik_->solve(base_.inverse() * m.target, all);
        if (!r.ok) {
          plan.code = "out_of_reach";
          plan.message = "move_pose: the target at [" + num(m.target.p.x()) + ", " +
                         num(m.target.p.y()) + ", " + num(m.target.p.z()) +
                         "] m cannot be taken: " + r.reason + "; nothing moved";
          return refuse_all();
        }
        goal = parallel_->actuated(r.q);
      } else if (!solve(m.target, q, "move_pose target", goal, plan)) {
        return refuse_all();
      }
      if (!move(q, goal, "move_pose", plan)) return refuse_all();
      if (parallel_ && !stays_assembled(plan.program.back(), all, plan)) return refuse_all();
    }
    if (plan.peak_effort.size() == model_.dof()) {
      Json peak = Json::object();
      for (int i = 0; i < model_.dof(); ++i) peak[model_.joint(i).name] = plan.peak_effort[i];
      plan.target["peak_effort"] = std::move(peak);
    }
  }

  cia402::Mode mode() const override { return cia402::Mode::cyclic_sync_position; }

  std::optional<Outcome> accept(const cellvisor::Instruction& instruction, Motion&) override {
    static const char* known[] = {"move_joints", "move_to",   "pick",        "place",
                                  "shift",       "move_pose", "move_linear", "mill_path"};
    if (std::find_if(std::begin(known), std::end(known), [&](const char* k) { return instruction.name == k; }) ==
        std::end(known))
      return Outcome::failure("unknown_instruction", "modular_robot has no instruction " + instruction.name);
    if (parallel_ && instruction.name != "move_joints" && instruction.name != "move_pose" &&
        instruction.name != "move_linear" && instruction.name != "mill_path")
      return Outcome::failure("unknown_instruction",
                              "the parallel robot " + ctx_->name() + " has no " + instruction.name +
                                  " (it takes move_joints, move_pose, move_linear and mill_path)");
    return std::nullopt;
  }

  // After a restart: only move_joints names where the joints end. move_to's joint goal comes
  // from IK seeded where the motion began, which nothing recorded; pick, place and shift end
  // above their frame where their approach began, so the joints cannot tell whether the gripper
  // acted.
  Goal goal_of(const cellvisor::Instruction& instruction) const override {
    Goal g;
    if (instruction.name != "move_joints") {
      const std::string& n = instruction.name;
      if (n == "move_to")
        g.why = "the joint goal of move_to comes from IK seeded where the motion began, which "
                "is not recorded";
      else if (n == "pick" || n == "place" || n == "shift")
        g.why = n +
                " ends above its frame where its approach began: where the joints stand cannot "
                "tell whether the gripper acted";
      else
        g.why = n + " ends where its path began (a retreat), or its joint goal is not kept "
                    "across a restart: where the joints stand cannot tell how far it got";
      return g;
    }
    const Json& q = instruction.args.value("q", Json::array());
    if (!q.is_array() || int(q.size()) != model_.dof()) {
      g.why = "move_joints takes \"q\": " + std::to_string(model_.dof()) + " joint positions";
      return g;
    }
    for (int i = 0; i < model_.dof(); ++i) {
      if (!q[std::size_t(i)].is_number()) {
        g.why = "q[" + std::to_string(i) + "] is not a number";
        return g;
      }
      const double cpu = counts_per_unit(i);
      g.counts.push_back(std::int32_t(std::lround(q[std::size_t(i)].get<double>() * cpu)));
      g.window.push_back(
          std::max<std::uint32_t>(1, std::uint32_t(std::ceil(tolerance_rad_ * cpu))));
    }
    return g;
  }

  Json result_at(const cellvisor::Instruction& instruction,
                 const std::vector<cellvisor::axes::AxisReading>& axes) const override {
    kin::JointVector q(model_.dof());
    for (int i = 0; i < model_.dof(); ++i)
      q[i] = axes.at(std::size_t(i)).position / counts_per_unit(i);
    return {{"q", joints_json(q)},
            {"target", {{"q", instruction.args.value("q", Json::array())}}},
            {"tool", pose_json(base_ * kin::forward_kinematics(model_, q))}};
  }

  // Every pose the instruction passes through (approach, target, retreat) in reach and within
  // the joint limits, planned from the configured initial joint positions.
  std::optional<std::string> check(const cellvisor::Instruction& instruction) override {
    Motion unused;
    if (auto refusal = accept(instruction, unused)) return refusal->message;
    const Plan p = plan(instruction.name, instruction.args, &initial_q_);
    if (!p.code.empty()) return p.message;
    return std::nullopt;
  }

  // Plans from where the joints stand, once the drives are up and enabled: a tool motion in real
  // time on the planning thread, polled from the executor (nothing but the finished plan crosses
  // back); anything else, and everything in virtual time, at once.
  void begin(std::uint64_t gen) override {
    const std::string& name = running_->name;
    if (!is_tool_motion(name) || ctx_->clock().is_virtual())
      return start_program(plan(name, running_->args));
    abandon_planning();
    Plan p;
    ToolMotion m;
    if (tool_plan_settled(name, running_->args, start_joints(nullptr), false, m, p))
      return start_program(std::move(p));
    abandon_ = false;
    p.abandon = &abandon_;
    planning_ = std::async(std::launch::async, [this, m = std::move(m), p = std::move(p)]() mutable {
      plan_tool_motion(m, p);
      p.abandon = nullptr;
      return std::make_pair(std::move(m), std::move(p));
    });
    await_plan(gen);
  }

  void await_plan(std::uint64_t gen) {
    running_->timer = std::make_unique<cellvisor::Timer>(ctx_->clock(), ctx_->executor());
    running_->timer->start_after(std::chrono::milliseconds(2), [this, gen] {
      if (!current(gen)) return;
      if (planning_.wait_for(std::chrono::seconds(0)) != std::future_status::ready)
        return await_plan(gen);
      auto [m, p] = planning_.get();
      keep_plan(m, p);
      start_program(std::move(p));
    });
  }

  // A plan that is still being made for an instruction that has ended: told to stop, and
  // waited for (it stops within 64 path samples).
  void abandon_planning() {
    if (!planning_.valid()) return;
    abandon_ = true;
    planning_.wait();
    planning_ = {};
  }

  void start_program(Plan p) {
    if (!p.code.empty()) return finish(p.code, p.message);
    running_->program = std::move(p.program);
    running_->args = {{"target", p.target}};
    running_->segment = 0;
    begin_segment();
  }

  void begin_segment() {
    auto& r = *running_;
    if (r.segment >= r.program.size()) return complete();
    auto& seg = r.program[r.segment];
    r.sample = 0;
    r.settling = false;
    if (!seg.trajectory.samples.empty()) return;  // the SYNC handler streams it
    // A gripper action: simulated as a timed step.
    const auto gen = generation();
    r.timer = std::make_unique<cellvisor::Timer>(ctx_->clock(), ctx_->executor());
    r.timer->start_after(gripper_, [this, gen] {
      if (!current(gen)) return;
      gripper_closed_ = running_->program[running_->segment].close_gripper;
      ++running_->segment;
      begin_segment();
    });
  }

  void on_sync() {
    if (!running_ || running_->segment >= running_->program.size()) return;
    auto& r = *running_;
    auto& seg = r.program[r.segment];
    const auto& samples = seg.trajectory.samples;
    if (samples.empty()) return;
    if (r.sample < samples.size()) {
      const auto& q = samples[r.sample++].q;
      for (int i = 0; i < model_.dof(); ++i)
        group_->drive(std::size_t(i)).set_target(std::int32_t(std::lround(q[i] * counts_per_unit(i))));
      return;
    }
    const auto& goal = samples.back().q;
    if (!r.settling) {
      r.settling = true;
      const auto gen = generation();
      r.timer = std::make_unique<cellvisor::Timer>(ctx_->clock(), ctx_->executor());
      r.timer->start_after(settle_timeout_, [this, gen] {
        if (!current(gen)) return;
        const auto q = measured();
        const auto& g = running_->program[running_->segment].trajectory.samples.back().q;
        int worst = 0;
        for (int i = 1; i < model_.dof(); ++i)
          if (std::abs(q[i] - g[i]) > std::abs(q[worst] - g[worst])) worst = i;
        finish("not_settled", running_->program[running_->segment].what + ": joint " + model_.joint(worst).name +
                                  " still " + num(q[worst] - g[worst]) + " from its goal after " +
                                  num(cellvisor::to_seconds(settle_timeout_)) + " s");
      });
    }
    const auto q = measured();
    for (int i = 0; i < model_.dof(); ++i)
      if (std::abs(q[i] - goal[i]) > tolerance_rad_) return;
    r.timer.reset();
    ++r.segment;
    begin_segment();
  }

  // The joints reported are read from the drives once the motion has settled, not taken from
  // the feedback PDOs of the SYNC before.
  void complete() {
    const auto gen = generation();
    std::vector<cellvisor::canopen::Step> reads;
    for (std::size_t i = 0; i < group_->size(); ++i)
      reads.push_back([this, i](cellvisor::canopen::DoneHandler d) {
        group_->drive(i).read_position([d](const Status& s, std::int32_t) { d(s); });
      });
    cellvisor::canopen::run_parallel(std::move(reads), [this, gen](const Status& s) {
      if (!current(gen)) return;
      if (!s) return finish(s.code, s.message);
      report_completion();
    });
  }

  void report_completion() {
    const auto q = measured();
    Json result = running_->args.value("target", Json::object());
    result["q"] = joints_json(q);
    if (parallel_) {
      if (const auto all = assembled(q)) {
        result["tool"] = pose_json(base_ * parallel_->tool_pose(*all));
        result["platform"] =
            pose_json(base_ * parallel_->tool_pose(*all) * parallel_->tool().inverse());
      }
    } else {
      result["tool"] = pose_json(base_ * kin::forward_kinematics(model_, q));
    }
    result["gripper"] = gripper_closed_ ? "closed" : "open";
    result["duration_s"] = cellvisor::to_seconds(ctx_->clock().now() - running_->started_at);
    succeed(std::move(result));
  }

  std::unique_ptr<kin::ModuleCatalog> catalog_;
  std::unique_ptr<kin::AssemblyIncidenceMatrix> aim_;
  kin::RobotModel model_;
  std::unique_ptr<kin::IkSolver> ik_;  // refers to model_; serial robots only
  // Parallel robots: the closed-chain model (model_ then holds its actuated joints only), IK
  // for single targets and for paths (which may not jump branches between samples), the
  // assembled configuration (all joints) at the initial actuator positions, and the last one
  // forward kinematics found (its seed for the next).
  std::unique_ptr<kin::ParallelModel> parallel_;
  std::unique_ptr<kin::ParallelIk> parallel_ik_, path_ik_;
  kin::JointVector initial_all_;
  mutable kin::JointVector last_all_;
  std::map<std::string, Plan> plan_cache_;  // tool paths planned before, by instruction and start
  // Real time: the tool motion being planned off the executor, and its flag to stop.
  std::future<std::pair<ToolMotion, Plan>> planning_;
  std::atomic<bool> abandon_{false};
  std::string name_;  // the device's, for what the planning thread writes
  double max_condition_ = 40, linear_speed_ = 0.1, linear_acceleration_ = 0.5, angular_speed_ = 0.5;
  kin::JointLimits limits_;
  std::vector<double> rated_effort_;  // per actuated joint, N m or N; 0: not rated
  kin::Pose base_;
  kin::JointVector initial_q_;
  std::string shift_at_;
  kin::Vector3 shift_direction_ = kin::Vector3(0, -1, 0);
  double sync_hz_ = 250, bus_load_ = 0, counts_per_rad_ = 10000, counts_per_mm_ = 1000, tolerance_rad_ = 0.002;
  double approach_m_ = 0.1;
  cellvisor::Duration settle_timeout_{}, gripper_{};
  bool gripper_closed_ = false;
};

}  // namespace

CELLVISOR_PLUGIN("modular_robot", "0.1.0", CELLVISOR_DEVICE_TYPE("modular_robot", ModularRobot))
