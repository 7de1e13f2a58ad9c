#include <spdlog/spdlog.h>

#include <atomic>
#include <cellvisor/server/devhost/link.hpp>
#include <condition_variable>
#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/DataWriterListener.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/DataReaderListener.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/topic/Topic.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>
#include <fastdds/rtps/transport/UDPv4TransportDescriptor.h>
#include <filesystem>
#include <mutex>
#include <random>

#include "HostMessagePubSubTypes.h"

namespace cellvisor::server::devhost {

namespace fdds = eprosima::fastdds::dds;
using eprosima::fastrtps::Duration_t;

namespace {

Duration_t duration(std::chrono::milliseconds d) {
  return Duration_t(std::int32_t(d.count() / 1000), std::uint32_t(d.count() % 1000) * 1000000u);
}

std::uint64_t new_instance() {
  std::random_device rd;
  std::uint64_t v = 0;
  while (v == 0) v = (std::uint64_t(rd()) << 32) ^ rd();
  return v;
}

}  // namespace

std::string check_host_name(const std::string& name) {
  if (name.empty() || name.size() > 64) return "a host name has 1 to 64 characters";
  for (char c : name)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-' || c == '.'))
      return "a host name has only letters, digits, '_', '-' and '.'";
  return {};
}

std::string request_topic(const std::string& host) { return "cellvisor/devhost/" + host + "/request"; }
std::string reply_topic(const std::string& host) { return "cellvisor/devhost/" + host + "/reply"; }

struct Link::Impl : fdds::DataReaderListener, fdds::DataWriterListener {
  LinkOptions options;
  std::uint64_t instance = new_instance();
  std::function<void(Message)> on_message;
  std::function<void(bool)> on_peer;
  fdds::DomainParticipant* participant = nullptr;
  fdds::TypeSupport type{new cellvisor::devhost::HostMessagePubSubType()};
  fdds::Publisher* publisher = nullptr;
  fdds::Subscriber* subscriber = nullptr;
  fdds::Topic* out_topic = nullptr;
  fdds::Topic* in_topic = nullptr;
  fdds::DataWriter* writer = nullptr;
  fdds::DataReader* reader = nullptr;
  std::mutex send_mutex;

  std::mutex mutex;
  std::condition_variable cv;
  int alive_writers = 0;   // the peer's writers whose liveliness holds
  int matched_readers = 0; // the peer's readers our writer reaches
  bool told_alive = false;

  bool alive_locked() const { return alive_writers > 0 && matched_readers > 0; }

  void changed() {
    bool now;
    bool tell;
    {
      std::lock_guard lock(mutex);
      now = alive_locked();
      tell = now != told_alive;
      told_alive = now;
    }
    cv.notify_all();
    if (tell && on_peer) on_peer(now);
  }

  void on_liveliness_changed(fdds::DataReader*, const fdds::LivelinessChangedStatus& s) override {
    {
      std::lock_guard lock(mutex);
      alive_writers = std::max(0, s.alive_count);
    }
    changed();
  }
  void on_subscription_matched(fdds::DataReader*, const fdds::SubscriptionMatchedStatus& s) override {
    if (s.current_count == 0) {
      std::lock_guard lock(mutex);
      alive_writers = 0;
    }
    changed();
  }
  void on_publication_matched(fdds::DataWriter*, const fdds::PublicationMatchedStatus& s) override {
    {
      std::lock_guard lock(mutex);
      matched_readers = std::max(0, s.current_count);
    }
    changed();
  }
  void on_data_available(fdds::DataReader* r) override {
    cellvisor::devhost::HostMessage sample;
    fdds::SampleInfo info;
    while (r->take_next_sample(&sample, &info) == ReturnCode_t::RETCODE_OK) {
      if (!info.valid_data) continue;
      Message m;
      m.sender = sample.sender();
      m.seq = sample.seq();
      m.kind = sample.kind().to_string();
      if (sample.body().size() > kMaxBody) {
        spdlog::warn("devhost {}: a {} message of {} bytes is over the limit; dropped",
                     options.host, m.kind, sample.body().size());
        continue;
      }
      try {
        m.body = Json::parse(sample.body());
      } catch (const std::exception& e) {
        spdlog::warn("devhost {}: a {} message whose body is not JSON ({}); dropped", options.host,
                     m.kind, e.what());
        continue;
      }
      if (!m.body.is_object()) {
        spdlog::warn("devhost {}: a {} message whose body is not an object; dropped", options.host,
                     m.kind);
        continue;
      }
      if (on_message) on_message(std::move(m));
    }
  }

  void tear_down() {
    if (!participant) return;
    if (reader) reader->set_listener(nullptr);
    if (writer) writer->set_listener(nullptr);
    participant->delete_contained_entities();
    fdds::DomainParticipantFactory::get_instance()->delete_participant(participant);
    participant = nullptr;
  }
};

Link::Link(End end, LinkOptions options, std::function<void(Message)> on_message,
           std::function<void(bool alive)> on_peer)
    : impl_(std::make_unique<Impl>()) {
  if (auto why = check_host_name(options.host); !why.empty())
    throw LinkError("host name \"" + options.host + "\": " + why);
  if (options.domain < 0 || options.domain > 232)
    throw LinkError("DDS domain " + std::to_string(options.domain) + " is outside 0 to 232");
  if (options.lease < std::chrono::milliseconds(100))
    throw LinkError("a liveliness lease is at least 100 ms");
  auto& im = *impl_;
  im.options = options;
  im.on_message = std::move(on_message);
  im.on_peer = std::move(on_peer);

  auto* factory = fdds::DomainParticipantFactory::get_instance();
  factory->load_profiles();
  fdds::DomainParticipantQos pqos;
  factory->get_default_participant_qos(pqos);
  pqos.name(std::string(end == End::host ? "cellvisor-devhost " : "cellvisor proxy ") +
            options.host);
  use_restart_safe_transports(pqos);
  // A participant that vanished is forgotten after a few leases, not the default 20 s.
  auto& disc = pqos.wire_protocol().builtin.discovery_config;
  disc.leaseDuration = duration(std::max(options.lease * 3, std::chrono::milliseconds(2000)));
  disc.leaseDuration_announcementperiod = duration(std::chrono::milliseconds(500));
  im.participant = factory->create_participant(fdds::DomainId_t(options.domain), pqos);
  if (!im.participant)
    throw LinkError("Fast DDS could not create a participant in domain " +
                    std::to_string(options.domain));
  try {
    if (im.type.register_type(im.participant) != ReturnCode_t::RETCODE_OK)
      throw LinkError("Fast DDS could not register the HostMessage type");
    const std::string out_name =
        end == End::host ? reply_topic(options.host) : request_topic(options.host);
    const std::string in_name =
        end == End::host ? request_topic(options.host) : reply_topic(options.host);
    im.out_topic = im.participant->create_topic(out_name, im.type.get_type_name(),
                                                fdds::TOPIC_QOS_DEFAULT);
    im.in_topic = im.participant->create_topic(in_name, im.type.get_type_name(),
                                               fdds::TOPIC_QOS_DEFAULT);
    fdds::PublisherQos pub_qos = fdds::PUBLISHER_QOS_DEFAULT;
    fdds::SubscriberQos sub_qos = fdds::SUBSCRIBER_QOS_DEFAULT;
    if (!options.partition.empty()) {
      pub_qos.partition().push_back(options.partition.c_str());
      sub_qos.partition().push_back(options.partition.c_str());
    }
    im.publisher = im.participant->create_publisher(pub_qos);
    im.subscriber = im.participant->create_subscriber(sub_qos);
    if (!im.out_topic || !im.in_topic || !im.publisher || !im.subscriber)
      throw LinkError("Fast DDS could not create the topics of host " + options.host);

    // Reliable, volatile, a deep history: nothing sent while both ends live is lost; what was
    // sent before a peer came is not wanted (a re-attaching proxy asks again).
    fdds::DataWriterQos wqos = fdds::DATAWRITER_QOS_DEFAULT;
    im.publisher->get_default_datawriter_qos(wqos);
    wqos.reliability().kind = fdds::RELIABLE_RELIABILITY_QOS;
    wqos.durability().kind = fdds::VOLATILE_DURABILITY_QOS;
    wqos.history().kind = fdds::KEEP_LAST_HISTORY_QOS;
    wqos.history().depth = 1000;
    wqos.liveliness().kind = fdds::AUTOMATIC_LIVELINESS_QOS;
    wqos.liveliness().lease_duration = duration(options.lease);
    wqos.liveliness().announcement_period = duration(options.lease / 4);
    wqos.reliable_writer_qos().times.heartbeatPeriod = duration(std::chrono::milliseconds(50));
    wqos.endpoint().history_memory_policy =
        eprosima::fastrtps::rtps::DYNAMIC_REUSABLE_MEMORY_MODE;
    im.writer = im.publisher->create_datawriter(im.out_topic, wqos, &im,
                                                fdds::StatusMask::publication_matched());
    fdds::DataReaderQos rqos = fdds::DATAREADER_QOS_DEFAULT;
    im.subscriber->get_default_datareader_qos(rqos);
    rqos.reliability().kind = fdds::RELIABLE_RELIABILITY_QOS;
    rqos.durability().kind = fdds::VOLATILE_DURABILITY_QOS;
    rqos.history().kind = fdds::KEEP_LAST_HISTORY_QOS;
    rqos.history().depth = 1000;
    rqos.liveliness().kind = fdds::AUTOMATIC_LIVELINESS_QOS;
    rqos.liveliness().lease_duration = duration(options.lease);
    rqos.endpoint().history_memory_policy = eprosima::fastrtps::rtps::DYNAMIC_REUSABLE_MEMORY_MODE;
    im.reader = im.subscriber->create_datareader(
        im.in_topic, rqos, &im,
        fdds::StatusMask::data_available() << fdds::StatusMask::subscription_matched()
                                           << fdds::StatusMask::liveliness_changed());
    if (!im.writer || !im.reader)
      throw LinkError("Fast DDS could not create the writer and reader of host " + options.host);
  } catch (...) {
    im.tear_down();
    throw;
  }
}

Link::~Link() { impl_->tear_down(); }

void use_restart_safe_transports(fdds::DomainParticipantQos& qos) {
  if (qos.transport().use_builtin_transports && qos.transport().user_transports.empty()) {
    qos.transport().use_builtin_transports = false;
    qos.transport().user_transports.push_back(
        std::make_shared<eprosima::fastdds::rtps::UDPv4TransportDescriptor>());
  }
}

std::uint64_t Link::instance() const { return impl_->instance; }

void use_dds_profile(const std::string& file) {
  std::error_code ec;
  const auto status = std::filesystem::status(file, ec);
  if (ec || !std::filesystem::exists(status))
    throw LinkError("the DDS profile " + file + " does not exist");
  if (!std::filesystem::is_regular_file(status))
    throw LinkError("the DDS profile " + file + " is not a regular file");
  const std::string absolute = std::filesystem::absolute(file).string();
  if (fdds::DomainParticipantFactory::get_instance()->load_XML_profiles_file(absolute) !=
      ReturnCode_t::RETCODE_OK)
    throw LinkError("Fast DDS does not accept the DDS profile " + file +
                    " (its XML parser says why above)");
  ::setenv("FASTRTPS_DEFAULT_PROFILES_FILE", absolute.c_str(), 1);
}

bool Link::send(const std::string& kind, std::uint64_t seq, const Json& body) {
  cellvisor::devhost::HostMessage m;
  m.sender(impl_->instance);
  m.seq(seq);
  if (kind.size() > 31) return false;
  m.kind(kind);
  // Invalid UTF-8 in a device's strings becomes U+FFFD rather than an exception here.
  m.body(body.dump(-1, ' ', false, Json::error_handler_t::replace));
  if (m.body().size() > kMaxBody) {
    spdlog::warn("devhost {}: a {} message of {} bytes is over the limit; not sent",
                 impl_->options.host, kind, m.body().size());
    return false;
  }
  std::lock_guard lock(impl_->send_mutex);
  return impl_->writer->write(&m);
}

bool Link::peer_alive() const {
  std::lock_guard lock(impl_->mutex);
  return impl_->alive_locked();
}

bool Link::wait_for_peer(std::chrono::milliseconds timeout) {
  std::unique_lock lock(impl_->mutex);
  return impl_->cv.wait_for(lock, timeout, [&] { return impl_->alive_locked(); });
}

bool Link::flush(std::chrono::milliseconds timeout) {
  return impl_->writer->wait_for_acknowledgments(duration(timeout)) == ReturnCode_t::RETCODE_OK;
}

}  // namespace cellvisor::server::devhost
