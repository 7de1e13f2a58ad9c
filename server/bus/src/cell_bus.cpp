#include <cellvisor/server/bus/cell_bus.hpp>

#include <spdlog/spdlog.h>

#include <CellBus.h>
#include <CellBusPubSubTypes.h>
#include "stamp.hpp"
#include <boost/asio/steady_timer.hpp>
#include <cellvisor/server/supervisor.hpp>
#include <chrono>
#include <cmath>
#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/topic/Topic.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>
#include <map>
#include <set>

namespace cellvisor::server::bus {

namespace fdds = eprosima::fastdds::dds;
using ReturnCode_t = eprosima::fastrtps::types::ReturnCode_t;

std::string ros_token(const std::string& name) {
  std::string out;
  for (char c : name) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9');
    if (ok)
      out += c;
    else if (!out.empty() && out.back() != '_')
      out += '_';
  }
  while (!out.empty() && out.back() == '_') out.pop_back();
  if (out.empty()) throw BusError("\"" + name + "\" has no letter or digit for a ROS 2 topic name");
  if (out.front() >= '0' && out.front() <= '9') out.insert(out.begin(), '_');
  return out;
}

namespace {

std::string text(const Json& j, const char* key) {
  auto it = j.find(key);
  if (it == j.end() || it->is_null()) return {};
  return it->is_string() ? it->get<std::string>() : it->dump();
}

// The numbers of a JSON array, or nothing if it is not one of numbers only.
std::optional<std::vector<double>> numbers(const Json& j) {
  if (!j.is_array()) return std::nullopt;
  std::vector<double> v;
  v.reserve(j.size());
  for (const auto& x : j) {
    if (!x.is_number()) return std::nullopt;
    v.push_back(x.get<double>());
  }
  return v;
}

struct Qos {
  bool transient_local = false;
  int depth = 10;
};

}  // namespace

struct CellBus::Impl : std::enable_shared_from_this<Impl> {
  Impl(boost::asio::io_context& io, Supervisor& sup, CellBusOptions o)
      : sup(sup), options(o), joint_timer(io), status_timer(io) {}

  Supervisor& sup;
  CellBusOptions options;
  boost::asio::steady_timer joint_timer;
  boost::asio::steady_timer status_timer;
  std::uint64_t subscription = 0;

  fdds::DomainParticipant* participant = nullptr;
  fdds::Publisher* publisher = nullptr;
  struct Writer {
    fdds::Topic* topic = nullptr;
    fdds::DataWriter* writer = nullptr;
  };
  std::map<std::string, Writer> writers;  // by topic name
  std::map<std::string, fdds::TypeSupport> types;
  std::string cell;  // the cell's name as a topic token

  // Devices whose status has joint names and positions (robots, stages), learnt from status.
  std::set<std::string> jointed;
  std::set<std::string> asking;  // a device_status() of the joint poll not yet answered
  std::map<std::string, std::string> last_status;  // JSON text, by device

  ~Impl() {
    if (!participant) return;
    participant->delete_contained_entities();
    fdds::DomainParticipantFactory::get_instance()->delete_participant(participant);
  }

  void start() {
    auto* factory = fdds::DomainParticipantFactory::get_instance();
    factory->load_profiles();  // else an XML default profile would be ignored
    fdds::DomainParticipantQos pq;
    factory->get_default_participant_qos(pq);
    pq.name("cellvisord " + sup.cell().name);
    participant = factory->create_participant(static_cast<fdds::DomainId_t>(options.domain), pq);
    if (!participant)
      throw BusError("Fast DDS could not join DDS domain " + std::to_string(options.domain));
    publisher = participant->create_publisher(publisher_qos());
    if (!publisher) throw BusError("Fast DDS could not create a publisher");
    add_type(new cellvisor::msg::CellStatePubSubType());
    add_type(new cellvisor::msg::StepEventPubSubType());
    add_type(new cellvisor::msg::DeviceStatePubSubType());
    add_type(new sensor_msgs::msg::JointStatePubSubType());
    cell = ros_token(sup.cell().name);
    // The topics of the cell are there from the start, so a subscriber matches before anything
    // happens; a robot's joint states come with its first status.
    writer(state_topic(), "cellvisor::msg::dds_::CellState_", {true, 1});
    writer(steps_topic(), "cellvisor::msg::dds_::StepEvent_", {false, 100});
    writer(devices_topic(), "cellvisor::msg::dds_::DeviceState_", {true, 1});

    std::weak_ptr<Impl> weak = weak_from_this();
    subscription = sup.subscribe([weak](const Event& e) {
      if (auto self = weak.lock()) self->on_event(e);
    });
    publish_state(sup.last_seq(), "");
    for (const auto& d : sup.devices_json()) publish_device(d.value("name", ""));
    poll_status();
    poll_joints();
  }

  void stop() {
    if (subscription) sup.unsubscribe(subscription);
    subscription = 0;
    joint_timer.cancel();
    status_timer.cancel();
  }

  // The cell's partition ("dds": {"partition"} in the cell file), or the default one.
  fdds::PublisherQos publisher_qos() const {
    fdds::PublisherQos q = fdds::PUBLISHER_QOS_DEFAULT;
    if (!sup.cell().dds.partition.empty()) q.partition().push_back(sup.cell().dds.partition.c_str());
    return q;
  }

  std::string state_topic() const { return "rt/" + cell + "/state"; }
  std::string steps_topic() const { return "rt/" + cell + "/steps"; }
  std::string devices_topic() const { return "rt/" + cell + "/devices"; }
  std::string joints_topic(const std::string& device) const {
    return "rt/" + cell + "/" + ros_token(device) + "/joint_states";
  }

  void add_type(fdds::TopicDataType* t) {
    fdds::TypeSupport ts(t);
    if (ts.register_type(participant) != ReturnCode_t::RETCODE_OK)
      throw BusError("Fast DDS could not register type " + ts.get_type_name());
    types.emplace(ts.get_type_name(), ts);
  }

  // The writer of a topic, created on first use. Reliable; transient local topics keep their
  // last sample (per instance) for late joiners.
  fdds::DataWriter* writer(const std::string& topic, const std::string& type, Qos q) {
    if (auto it = writers.find(topic); it != writers.end()) return it->second.writer;
    Writer w;
    w.topic = participant->create_topic(topic, type, fdds::TOPIC_QOS_DEFAULT);
    if (!w.topic) throw BusError("Fast DDS could not create topic " + topic);
    fdds::DataWriterQos wq;
    publisher->get_default_datawriter_qos(wq);
    wq.reliability().kind = fdds::RELIABLE_RELIABILITY_QOS;
    wq.durability().kind =
        q.transient_local ? fdds::TRANSIENT_LOCAL_DURABILITY_QOS : fdds::VOLATILE_DURABILITY_QOS;
    wq.history().kind = fdds::KEEP_LAST_HISTORY_QOS;
    wq.history().depth = q.depth;
    wq.reliable_writer_qos().times.heartbeatPeriod = eprosima::fastrtps::Duration_t(0, 100'000'000);
    w.writer = publisher->create_datawriter(w.topic, wq);
    if (!w.writer) {
      participant->delete_topic(w.topic);
      throw BusError("Fast DDS could not create a writer for " + topic);
    }
    writers.emplace(topic, w);
    return w.writer;
  }

  template <class T>
  void write(fdds::DataWriter* w, T& sample, const std::string& what) {
    if (!w->write(&sample)) spdlog::warn("dds: {} was not written (Fast DDS refused it)", what);
  }

  // --- what the supervisor says ----------------------------------------------------------------
  void on_event(const Event& e) {
    try {
      if (e.kind == "state" || e.kind == "mode" || e.kind == "run") {
        publish_state(e.seq, e.kind == "state" ? e.data.value("reason", "") : sup.state_reason(),
                      e.time);
      } else if (e.kind == "step.start" || e.kind == "step.complete" || e.kind == "step.fail") {
        publish_step(e);
      } else if (e.kind == "device.state" || e.kind == "device.fault") {
        publish_device(e.data.value("device", ""));
      } else if (e.kind == "cell.reloaded") {
        // The cell may have another name, partition and devices: the topics follow.
        if (publisher->set_qos(publisher_qos()) != ReturnCode_t::RETCODE_OK)
          spdlog::warn("dds: the reloaded cell's partition could not be applied");
        cell = ros_token(sup.cell().name);
        writer(state_topic(), "cellvisor::msg::dds_::CellState_", {true, 1});
        writer(steps_topic(), "cellvisor::msg::dds_::StepEvent_", {false, 100});
        writer(devices_topic(), "cellvisor::msg::dds_::DeviceState_", {true, 1});
        jointed.clear();
        last_status.clear();
        publish_state(e.seq, "", e.time);
        for (const auto& d : sup.devices_json()) publish_device(d.value("name", ""));
      }
    } catch (const std::exception& ex) {
      spdlog::warn("dds: the {} event was not published: {}", e.kind, ex.what());
    }
  }

  void publish_state(std::uint64_t seq, const std::string& reason,
                     std::optional<TimePoint> at = std::nullopt) {
    cellvisor::msg::CellState m;
    m.stamp(wall_now());
    m.time(to_seconds(at ? *at : sup.clock().now()));
    m.seq(seq);
    m.cell(sup.cell().name);
    m.run(sup.run());
    m.state(packml::to_string(sup.state()));
    m.mode(packml::to_string(sup.mode()));
    m.reason(reason);
    std::vector<std::string> commands;
    for (auto c : packml::available_commands(sup.state()))
      commands.emplace_back(packml::to_string(c));
    m.commands(std::move(commands));
    write(writer(state_topic(), "cellvisor::msg::dds_::CellState_", {true, 1}), m, "cell state");
  }

  void publish_step(const Event& e) {
    cellvisor::msg::StepEvent m;
    m.stamp(wall_now());
    m.time(to_seconds(e.time));
    m.seq(e.seq);
    m.cell(sup.cell().name);
    m.kind(e.kind.substr(5));  // start, complete, fail
    m.step(e.data.value("id", std::uint64_t{0}));
    m.transition(text(e.data, "transition"));
    m.device(text(e.data, "device"));
    m.instruction(text(e.data, "instruction"));
    m.workpiece(e.data.value("workpiece", 0));
    if (auto it = e.data.find("error"); it != e.data.end() && it->is_object()) {
      m.error_code(text(*it, "code"));
      m.error_message(text(*it, "message"));
    }
    write(writer(steps_topic(), "cellvisor::msg::dds_::StepEvent_", {false, 100}), m, "step");
  }

  void publish_device(const std::string& name) {
    for (const auto& d : sup.devices_json()) {
      if (d.value("name", "") != name) continue;
      cellvisor::msg::DeviceState m;
      m.stamp(wall_now());
      m.cell(sup.cell().name);
      m.device(name);
      m.type(d.value("type", ""));
      m.lifecycle(d.value("state", ""));
      m.fault(d.value("fault", ""));
      if (auto it = last_status.find(name); it != last_status.end()) m.status(it->second);
      write(writer(devices_topic(), "cellvisor::msg::dds_::DeviceState_", {true, 1}), m,
            "device state of " + name);
      return;
    }
  }

  void publish_joints(const std::string& device, const Json& status) {
    const auto& names = status.find("joints");
    const auto& q = status.find("q");
    if (names == status.end() || q == status.end() || !names->is_array()) return;
    auto position = numbers(*q);
    if (!position || position->size() != names->size()) return;
    sensor_msgs::msg::JointState m;
    m.header().stamp(wall_now());
    m.header().frame_id(device);
    std::vector<std::string> n;
    for (const auto& x : *names) n.push_back(x.is_string() ? x.get<std::string>() : x.dump());
    m.name(std::move(n));
    m.position(std::move(*position));
    if (auto v = status.find("qd"); v != status.end())
      if (auto qd = numbers(*v); qd && qd->size() == names->size()) m.velocity(std::move(*qd));
    write(writer(joints_topic(device), "sensor_msgs::msg::dds_::JointState_", {false, 10}), m,
          "joint states of " + device);
  }

  // --- polls -------------------------------------------------------------------------------
  static std::chrono::nanoseconds period(double hz) {
    return std::chrono::nanoseconds(static_cast<std::int64_t>(1e9 / hz));
  }

  // Every device's status at status_rate_hz: published with its lifecycle, and what tells which
  // devices have joints.
  void poll_status() {
    std::weak_ptr<Impl> weak = weak_from_this();
    for (const auto& d : sup.devices_json()) {
      const std::string name = d.value("name", "");
      try {
        sup.device_status(name, [weak, name](Json s) {
          auto self = weak.lock();
          if (!self) return;
          const Json& status = s.contains("status") ? s["status"] : s;
          self->last_status[name] = status.dump(-1, ' ', false, Json::error_handler_t::replace);
          if (status.is_object() && status.contains("joints") && status.contains("q"))
            self->jointed.insert(name);
          self->publish_device(name);
        });
      } catch (const std::out_of_range&) {
        // gone with a reload
      }
    }
    status_timer.expires_after(period(options.status_rate_hz));
    status_timer.async_wait([weak](const boost::system::error_code& ec) {
      if (auto self = weak.lock(); self && !ec) self->poll_status();
    });
  }

  // The jointed devices' status at joint_rate_hz, one request at a time per device.
  void poll_joints() {
    std::weak_ptr<Impl> weak = weak_from_this();
    for (const auto& name : jointed) {
      if (!asking.insert(name).second) continue;
      try {
        sup.device_status(name, [weak, name](Json s) {
          auto self = weak.lock();
          if (!self) return;
          self->asking.erase(name);
          const Json& status = s.contains("status") ? s["status"] : s;
          if (status.is_object()) self->publish_joints(name, status);
        });
      } catch (const std::out_of_range&) {
        asking.erase(name);
      }
    }
    joint_timer.expires_after(period(options.joint_rate_hz));
    joint_timer.async_wait([weak](const boost::system::error_code& ec) {
      if (auto self = weak.lock(); self && !ec) self->poll_joints();
    });
  }
};

CellBus::CellBus(boost::asio::io_context& io, Supervisor& sup, CellBusOptions options)
    : impl_(std::make_shared<Impl>(io, sup, options)) {
  if (options.domain < 0 || options.domain > 232)
    throw BusError("a DDS domain id is from 0 to 232, not " + std::to_string(options.domain));
  if (!(options.joint_rate_hz > 0 && options.joint_rate_hz <= 1000) ||
      !(options.status_rate_hz > 0 && options.status_rate_hz <= 1000))
    throw BusError("publishing rates are above 0 and at most 1000 per second");
  impl_->start();
}

CellBus::~CellBus() { impl_->stop(); }

std::vector<std::string> CellBus::topics() const {
  std::vector<std::string> out;
  for (const auto& [name, w] : impl_->writers) out.push_back(name);
  return out;
}

}  // namespace cellvisor::server::bus
