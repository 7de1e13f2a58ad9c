#include <cellvisor/dds/participant.hpp>

#include <boost/asio/post.hpp>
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
#include <fastdds/dds/topic/TopicDataType.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>

#include <atomic>
#include <condition_variable>
#include <cstring>
#include <map>
#include <mutex>

namespace cellvisor::dds {

namespace fdds = eprosima::fastdds::dds;
using eprosima::fastrtps::rtps::InstanceHandle_t;
using eprosima::fastrtps::rtps::SerializedPayload_t;

namespace {

// Reading as a Fast DDS type, serialized by reading.cpp.
class ReadingType final : public fdds::TopicDataType {
 public:
  ReadingType() {
    setName(kReadingTypeName);
    m_typeSize = reading_max_size();
    m_isGetKeyDefined = false;
  }
  bool serialize(void* data, SerializedPayload_t* payload) override {
    std::vector<std::uint8_t> bytes;
    try {
      bytes = encode(*static_cast<Reading*>(data));
    } catch (const std::invalid_argument&) {
      return false;
    }
    if (bytes.size() > payload->max_size) return false;
    std::memcpy(payload->data, bytes.data(), bytes.size());
    payload->length = std::uint32_t(bytes.size());
    payload->encapsulation = CDR_LE;
    return true;
  }
  bool deserialize(SerializedPayload_t* payload, void* data) override {
    auto r = decode(payload->data, payload->length);
    if (!r) return false;
    *static_cast<Reading*>(data) = std::move(*r);
    return true;
  }
  std::function<std::uint32_t()> getSerializedSizeProvider(void* data) override {
    return [data] { return encoded_size(*static_cast<Reading*>(data)); };
  }
  void* createData() override { return new Reading(); }
  void deleteData(void* data) override { delete static_cast<Reading*>(data); }
  bool getKey(void*, InstanceHandle_t*, bool) override { return false; }
};

void apply(const TopicQos& q, fdds::ReliabilityQosPolicy& rel, fdds::DurabilityQosPolicy& dur,
           fdds::HistoryQosPolicy& hist) {
  rel.kind = q.reliable ? fdds::RELIABLE_RELIABILITY_QOS : fdds::BEST_EFFORT_RELIABILITY_QOS;
  dur.kind = q.transient_local ? fdds::TRANSIENT_LOCAL_DURABILITY_QOS : fdds::VOLATILE_DURABILITY_QOS;
  hist.kind = fdds::KEEP_LAST_HISTORY_QOS;
  hist.depth = q.depth;
}

}  // namespace

std::string check_topic_name(const std::string& topic) {
  if (topic.empty()) return "a topic name is not empty";
  if (topic.size() > 255) return "a topic name has at most 255 characters";
  for (char c : topic)
    if (static_cast<unsigned char>(c) <= ' ' || c == 0x7F) return "a topic name has no white space or control characters";
  return {};
}

struct Participant::Impl {
  ParticipantOptions options;
  fdds::DomainParticipant* participant = nullptr;
  fdds::Publisher* publisher = nullptr;
  fdds::Subscriber* subscriber = nullptr;
  fdds::TypeSupport type{new ReadingType()};
  std::map<std::string, fdds::Topic*> topics;

  fdds::Topic* topic(const std::string& name) {
    if (auto why = check_topic_name(name); !why.empty()) throw DdsError("topic \"" + name + "\": " + why);
    auto it = topics.find(name);
    if (it != topics.end()) return it->second;
    auto* t = participant->create_topic(name, type.get_type_name(), fdds::TOPIC_QOS_DEFAULT);
    if (!t) throw DdsError("Fast DDS could not create topic \"" + name + "\"");
    topics.emplace(name, t);
    return t;
  }
};

namespace {

class WriterImpl final : public ReadingWriter, private fdds::DataWriterListener {
 public:
  WriterImpl(fdds::Publisher* pub, fdds::Topic* topic, const TopicQos& q) : pub_(pub) {
    fdds::DataWriterQos qos = fdds::DATAWRITER_QOS_DEFAULT;
    pub->get_default_datawriter_qos(qos);
    apply(q, qos.reliability(), qos.durability(), qos.history());
    writer_ = pub->create_datawriter(topic, qos, this, fdds::StatusMask::publication_matched());
    if (!writer_) throw DdsError("Fast DDS could not create a writer on \"" + topic->get_name() + "\"");
  }
  ~WriterImpl() override {
    writer_->set_listener(nullptr);
    pub_->delete_datawriter(writer_);
  }
  bool write(const Reading& r) override {
    Reading copy = r;
    return writer_->write(&copy);
  }
  std::size_t matched() const override { return matched_.load(); }
  bool wait_for_acknowledgments(std::chrono::milliseconds timeout) override {
    const auto ms = timeout.count();
    return writer_->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(std::int32_t(ms / 1000),
                                                                         std::uint32_t(ms % 1000) * 1000000u)) ==
           ReturnCode_t::RETCODE_OK;
  }
  bool wait_for_readers(std::size_t n, std::chrono::milliseconds timeout) override {
    std::unique_lock lock(mutex_);
    return cv_.wait_for(lock, timeout, [&] { return matched_.load() >= n; });
  }

 private:
  void on_publication_matched(fdds::DataWriter*, const fdds::PublicationMatchedStatus& s) override {
    {
      std::lock_guard lock(mutex_);
      matched_ = std::size_t(std::max(0, s.current_count));
    }
    cv_.notify_all();
  }

  fdds::Publisher* pub_;
  fdds::DataWriter* writer_ = nullptr;
  std::atomic<std::size_t> matched_{0};
  std::mutex mutex_;
  std::condition_variable cv_;
};

// What a posted sample needs after the reader may be gone.
struct ReaderShared {
  std::function<void(Reading)> on_sample;
  std::atomic<bool> alive{true};
};

class ReaderImpl final : public ReadingReader, private fdds::DataReaderListener {
 public:
  ReaderImpl(fdds::Subscriber* sub, fdds::Topic* topic, boost::asio::any_io_executor ex,
             std::function<void(Reading)> on_sample, const TopicQos& q)
      : sub_(sub), ex_(std::move(ex)), shared_(std::make_shared<ReaderShared>()) {
    shared_->on_sample = std::move(on_sample);
    fdds::DataReaderQos qos = fdds::DATAREADER_QOS_DEFAULT;
    sub->get_default_datareader_qos(qos);
    apply(q, qos.reliability(), qos.durability(), qos.history());
    reader_ = sub->create_datareader(topic, qos, this,
                                     fdds::StatusMask::data_available() << fdds::StatusMask::subscription_matched());
    if (!reader_) throw DdsError("Fast DDS could not create a reader on \"" + topic->get_name() + "\"");
  }
  ~ReaderImpl() override {
    shared_->alive = false;
    reader_->set_listener(nullptr);
    sub_->delete_datareader(reader_);
  }
  std::size_t matched() const override { return matched_.load(); }

 private:
  void on_data_available(fdds::DataReader* reader) override {
    Reading r;
    fdds::SampleInfo info;
    while (reader->take_next_sample(&r, &info) == ReturnCode_t::RETCODE_OK) {
      if (!info.valid_data) continue;
      boost::asio::post(ex_, [shared = shared_, r = std::move(r)]() mutable {
        if (shared->alive) shared->on_sample(std::move(r));
      });
      r = Reading{};
    }
  }
  void on_subscription_matched(fdds::DataReader*, const fdds::SubscriptionMatchedStatus& s) override {
    matched_ = std::size_t(std::max(0, s.current_count));
  }

  fdds::Subscriber* sub_;
  boost::asio::any_io_executor ex_;
  std::shared_ptr<ReaderShared> shared_;
  fdds::DataReader* reader_ = nullptr;
  std::atomic<std::size_t> matched_{0};
};

}  // namespace

Participant::Participant(ParticipantOptions options) : impl_(std::make_unique<Impl>()) {
  if (options.domain < 0 || options.domain > 232)
    throw DdsError("DDS domain " + std::to_string(options.domain) + " is outside 0 to 232");
  impl_->options = options;
  auto* factory = fdds::DomainParticipantFactory::get_instance();
  // An XML default profile (FASTRTPS_DEFAULT_PROFILES_FILE) applies only once profiles are loaded.
  factory->load_profiles();
  fdds::DomainParticipantQos qos;
  factory->get_default_participant_qos(qos);
  qos.name(options.name);
  impl_->participant = factory->create_participant(fdds::DomainId_t(options.domain), qos);
  if (!impl_->participant) throw DdsError("Fast DDS could not create a participant in domain " + std::to_string(options.domain));
  if (impl_->type.register_type(impl_->participant) != ReturnCode_t::RETCODE_OK ||
      !(impl_->publisher = impl_->participant->create_publisher(fdds::PUBLISHER_QOS_DEFAULT)) ||
      !(impl_->subscriber = impl_->participant->create_subscriber(fdds::SUBSCRIBER_QOS_DEFAULT))) {
    impl_->participant->delete_contained_entities();
    factory->delete_participant(impl_->participant);
    throw DdsError("Fast DDS could not set up the participant in domain " + std::to_string(options.domain));
  }
}

Participant::~Participant() {
  impl_->participant->delete_contained_entities();
  fdds::DomainParticipantFactory::get_instance()->delete_participant(impl_->participant);
}

const ParticipantOptions& Participant::options() const { return impl_->options; }

std::unique_ptr<ReadingWriter> Participant::writer(const std::string& topic, const TopicQos& qos) {
  return std::make_unique<WriterImpl>(impl_->publisher, impl_->topic(topic), qos);
}

std::unique_ptr<ReadingReader> Participant::reader(const std::string& topic, boost::asio::any_io_executor executor,
                                                   std::function<void(Reading)> on_sample, const TopicQos& qos) {
  return std::make_unique<ReaderImpl>(impl_->subscriber, impl_->topic(topic), std::move(executor),
                                      std::move(on_sample), qos);
}

}  // namespace cellvisor::dds
