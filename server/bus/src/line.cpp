#include <cellvisor/server/bus/line.hpp>

#include <spdlog/spdlog.h>

#include <CellBus.h>
#include <CellBusPubSubTypes.h>
#include "stamp.hpp"
#include <boost/asio/post.hpp>
#include <boost/asio/steady_timer.hpp>
#include <cellvisor/files.hpp>
#include <cellvisor/server/devhost/link.hpp>
#include <cellvisor/server/supervisor.hpp>
#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/DataReaderListener.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/topic/Topic.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>
#include <map>

namespace cellvisor::server::bus {

namespace fdds = eprosima::fastdds::dds;
using ReturnCode_t = eprosima::fastrtps::types::ReturnCode_t;

std::string handover_topic(const std::string& name) { return "rt/" + name; }

namespace {

constexpr const char* kHandoverType = "cellvisor::msg::dds_::Handover_";
constexpr const char* kAckType = "cellvisor::msg::dds_::HandoverAck_";

// What a workpiece carries, read from another process: JSON text of bounded nesting, or an
// empty object (the workpiece is still taken: refusing it would only make the sender repeat it).
Json workpiece_data(const std::string& text, const std::string& id) {
  if (text.empty()) return Json::object();
  if (json_nesting_depth(text) <= kMaxJsonNesting) {
    Json j = Json::parse(text, nullptr, false);
    if (!j.is_discarded() && j.is_object()) return j;
  }
  spdlog::warn("line: the data of handover {} is not a JSON object; it is left out", id);
  return Json::object();
}

}  // namespace

struct LineLink::Impl : std::enable_shared_from_this<Impl> {
  Impl(boost::asio::io_context& io, Supervisor& sup, LineOptions o)
      : io(io), sup(sup), options(o), timer(io) {}

  // One reader's listener: it copies what arrives and posts it to the supervisor's thread.
  struct Listener : fdds::DataReaderListener {
    std::weak_ptr<Impl> impl;
    std::string name;  // the handover
    bool acks = false;  // reads acknowledgements (an outgoing handover) or workpieces
    void on_data_available(fdds::DataReader* r) override {
      fdds::SampleInfo info;
      if (acks) {
        cellvisor::msg::HandoverAck a;
        while (r->take_next_sample(&a, &info) == ReturnCode_t::RETCODE_OK)
          if (info.valid_data) post([name = name, a](Impl& im) { im.on_ack(name, a); });
      } else {
        cellvisor::msg::Handover h;
        while (r->take_next_sample(&h, &info) == ReturnCode_t::RETCODE_OK)
          if (info.valid_data) post([name = name, h](Impl& im) { im.on_handover(name, h); });
      }
    }
    template <class F>
    void post(F f) {
      auto self = impl.lock();
      if (!self) return;
      boost::asio::post(self->io, [weak = impl, f = std::move(f)] {
        if (auto im = weak.lock(); im && !im->stopped) f(*im);
      });
    }
  };

  struct Endpoint {
    std::string name;
    bool outgoing = false;
    fdds::Topic* data_topic = nullptr;
    fdds::Topic* ack_topic = nullptr;
    fdds::DataWriter* writer = nullptr;  // workpieces (outgoing) or acknowledgements (incoming)
    fdds::DataReader* reader = nullptr;
    std::unique_ptr<Listener> listener;
  };

  boost::asio::io_context& io;
  Supervisor& sup;
  LineOptions options;
  boost::asio::steady_timer timer;
  std::uint64_t subscription = 0;
  bool stopped = false;
  bool send_posted = false;
  fdds::DomainParticipant* participant = nullptr;
  fdds::Publisher* publisher = nullptr;
  fdds::Subscriber* subscriber = nullptr;
  fdds::TypeSupport handover_type{new cellvisor::msg::HandoverPubSubType()};
  fdds::TypeSupport ack_type{new cellvisor::msg::HandoverAckPubSubType()};
  std::vector<Endpoint> endpoints;
  // When each pending workpiece was last written (by id).
  std::map<std::string, std::chrono::steady_clock::time_point> sent;

  ~Impl() { tear_down(); }

  void tear_down() {
    if (!participant) return;
    participant->delete_contained_entities();
    fdds::DomainParticipantFactory::get_instance()->delete_participant(participant);
    participant = nullptr;
    endpoints.clear();
  }

  void start() {
    auto* factory = fdds::DomainParticipantFactory::get_instance();
    factory->load_profiles();
    fdds::DomainParticipantQos pq;
    factory->get_default_participant_qos(pq);
    pq.name("cellvisord line " + sup.cell().name);
    devhost::use_restart_safe_transports(pq);
    participant = factory->create_participant(static_cast<fdds::DomainId_t>(options.domain), pq);
    if (!participant)
      throw BusError("Fast DDS could not join DDS domain " + std::to_string(options.domain));
    if (handover_type.register_type(participant) != ReturnCode_t::RETCODE_OK ||
        ack_type.register_type(participant) != ReturnCode_t::RETCODE_OK)
      throw BusError("Fast DDS could not register the handover types");
    open_endpoints();
    std::weak_ptr<Impl> weak = weak_from_this();
    subscription = sup.subscribe([weak](const Event& e) {
      if (auto self = weak.lock()) self->on_event(e);
    });
    tick();
  }

  void stop() {
    stopped = true;
    if (subscription) sup.unsubscribe(subscription);
    subscription = 0;
    timer.cancel();
  }

  // The publisher and subscriber in the cell's partition, and the topics of its handovers.
  void open_endpoints() {
    fdds::PublisherQos pub = fdds::PUBLISHER_QOS_DEFAULT;
    fdds::SubscriberQos sub = fdds::SUBSCRIBER_QOS_DEFAULT;
    if (const auto& p = sup.cell().dds.partition; !p.empty()) {
      pub.partition().push_back(p.c_str());
      sub.partition().push_back(p.c_str());
    }
    publisher = participant->create_publisher(pub);
    subscriber = participant->create_subscriber(sub);
    if (!publisher || !subscriber) throw BusError("Fast DDS could not create a publisher");
    // Reliable and volatile: what is sent while both cells live arrives; what was sent before
    // a cell came is sent again, since it is still pending.
    fdds::DataWriterQos wq;
    publisher->get_default_datawriter_qos(wq);
    wq.reliability().kind = fdds::RELIABLE_RELIABILITY_QOS;
    wq.durability().kind = fdds::VOLATILE_DURABILITY_QOS;
    wq.history().kind = fdds::KEEP_LAST_HISTORY_QOS;
    wq.history().depth = 1000;
    wq.reliable_writer_qos().times.heartbeatPeriod = eprosima::fastrtps::Duration_t(0, 100'000'000);
    fdds::DataReaderQos rq;
    subscriber->get_default_datareader_qos(rq);
    rq.reliability().kind = fdds::RELIABLE_RELIABILITY_QOS;
    rq.durability().kind = fdds::VOLATILE_DURABILITY_QOS;
    rq.history().kind = fdds::KEEP_LAST_HISTORY_QOS;
    rq.history().depth = 1000;
    for (const auto& h : sup.cell().handovers) {
      Endpoint ep;
      ep.name = h.name;
      ep.outgoing = h.outgoing;
      const std::string data = handover_topic(h.name), ack = data + "/ack";
      ep.data_topic = participant->create_topic(data, kHandoverType, fdds::TOPIC_QOS_DEFAULT);
      ep.ack_topic = participant->create_topic(ack, kAckType, fdds::TOPIC_QOS_DEFAULT);
      if (!ep.data_topic || !ep.ack_topic)
        throw BusError("Fast DDS could not create the topics of handover " + h.name);
      ep.listener = std::make_unique<Listener>();
      ep.listener->impl = weak_from_this();
      ep.listener->name = h.name;
      ep.listener->acks = h.outgoing;
      ep.writer = publisher->create_datawriter(h.outgoing ? ep.data_topic : ep.ack_topic, wq);
      ep.reader = subscriber->create_datareader(h.outgoing ? ep.ack_topic : ep.data_topic, rq,
                                                ep.listener.get(),
                                                fdds::StatusMask::data_available());
      if (!ep.writer || !ep.reader)
        throw BusError("Fast DDS could not create the writer and reader of handover " + h.name);
      spdlog::info("line: {} {} on {}", h.outgoing ? "hands workpieces over to" : "receives",
                   h.name, data);
      endpoints.push_back(std::move(ep));
    }
  }

  void close_endpoints() {
    for (auto& ep : endpoints) {
      if (ep.reader) subscriber->delete_datareader(ep.reader);
      if (ep.writer) publisher->delete_datawriter(ep.writer);
      participant->delete_topic(ep.data_topic);
      participant->delete_topic(ep.ack_topic);
    }
    endpoints.clear();
    if (subscriber) participant->delete_subscriber(subscriber);
    if (publisher) participant->delete_publisher(publisher);
    subscriber = nullptr;
    publisher = nullptr;
    sent.clear();
  }

  Endpoint* endpoint(const std::string& name) {
    for (auto& ep : endpoints)
      if (ep.name == name) return &ep;
    return nullptr;
  }

  void on_event(const Event& e) {
    if (e.kind == "cell.reloaded") {
      try {
        close_endpoints();
        open_endpoints();
      } catch (const std::exception& ex) {
        spdlog::error("line: the reloaded cell's handovers could not be opened: {}", ex.what());
      }
    }
    // A workpiece reaches an outgoing place when a step completes or a transition fires.
    if (e.kind == "step.complete" || e.kind == "step.fail" || e.kind == "fire" ||
        e.kind == "run.resumed")
      send_soon();
  }

  // Once the handler that moved the workpieces is done: a pump that fires a thousand
  // transitions in one go asks for the pending workpieces once, not a thousand times.
  void send_soon() {
    if (send_posted) return;
    send_posted = true;
    boost::asio::post(io, [weak = weak_from_this()] {
      auto self = weak.lock();
      if (!self || self->stopped) return;
      self->send_posted = false;
      self->send(false);
    });
  }

  // Writes the pending workpieces not written yet, or (stale) not within `resend`.
  void send(bool stale) {
    const auto now = std::chrono::steady_clock::now();
    std::map<std::string, std::chrono::steady_clock::time_point> still;
    for (const auto& p : sup.pending_handovers()) {
      auto it = sent.find(p.id);
      const bool due = it == sent.end() || (stale && now - it->second >= options.resend);
      still[p.id] = due ? now : it->second;
      if (!due) continue;
      Endpoint* ep = endpoint(p.name);
      if (!ep || !ep->writer) continue;
      cellvisor::msg::Handover m;
      m.stamp(wall_now());
      m.id(p.id);
      m.handover(p.name);
      m.cell(p.cell);
      m.run(p.run);
      m.workpiece(p.workpiece);
      m.data(p.data.dump());
      if (!ep->writer->write(&m)) spdlog::warn("line: handover {} was not written", p.id);
    }
    sent = std::move(still);
  }

  void tick() {
    timer.expires_after(options.resend / 2);
    timer.async_wait([weak = weak_from_this()](const boost::system::error_code& ec) {
      auto self = weak.lock();
      if (ec || !self || self->stopped) return;
      self->send(true);
      self->tick();
    });
  }

  void on_ack(const std::string& name, const cellvisor::msg::HandoverAck& a) {
    if (sup.handover_acknowledged(name, a.id(), a.cell()))
      spdlog::info("line: {} acknowledged by {} (workpiece {} there{})", a.id(), a.cell(),
                   a.workpiece(), a.duplicate() ? ", sent again" : "");
    sent.erase(a.id());
  }

  void on_handover(const std::string& name, const cellvisor::msg::Handover& h) {
    IncomingHandover in{name, h.id(), h.cell(), h.run(), static_cast<int>(h.workpiece()),
                        workpiece_data(h.data(), h.id())};
    const HandInResult r = sup.hand_in(in);
    if (r.kind == HandInResult::Kind::refused) {
      spdlog::warn("line: handover {} from {} refused: {}", h.id(), h.cell(), r.reason);
      return;
    }
    Endpoint* ep = endpoint(name);
    if (!ep || !ep->writer) return;
    cellvisor::msg::HandoverAck a;
    a.stamp(wall_now());
    a.id(h.id());
    a.cell(sup.cell().name);
    a.workpiece(r.workpiece);
    a.duplicate(r.kind == HandInResult::Kind::duplicate);
    if (!ep->writer->write(&a)) spdlog::warn("line: the acknowledgement of {} was not written", h.id());
  }
};

LineLink::LineLink(boost::asio::io_context& io, Supervisor& sup, LineOptions options)
    : impl_(std::make_shared<Impl>(io, sup, options)) {
  if (options.domain < 0 || options.domain > 232)
    throw BusError("DDS domain " + std::to_string(options.domain) + " is outside 0 to 232");
  if (options.resend < std::chrono::milliseconds(10))
    throw BusError("handovers are sent again after 10 ms at the soonest");
  impl_->start();
}

LineLink::~LineLink() {
  impl_->stop();
  // A receiving cell that stops (a batch complete under --exit-when-complete) first lets its
  // last acknowledgements reach the sender: written is not yet delivered.
  for (auto& ep : impl_->endpoints)
    if (!ep.outgoing && ep.writer &&
        ep.writer->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(2, 0)) !=
            ReturnCode_t::RETCODE_OK)
      spdlog::warn("line: acknowledgements on {} may not have reached their sender", ep.name);
  impl_->tear_down();
}

}  // namespace cellvisor::server::bus
