// The cell bus's documented types built by hand with Fast DDS's dynamic types (from
// docs/distributed.md, not from cellvisor's IDL or code), a subscriber of them, and readers of
// the sequences in their samples: for the tests that read the bus as an independent program.
#pragma once

#include <gtest/gtest.h>

#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/topic/Topic.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>
#include <fastrtps/types/DynamicDataFactory.h>
#include <fastrtps/types/DynamicPubSubType.h>
#include <fastrtps/types/DynamicTypeBuilderFactory.h>
#include <fastrtps/types/DynamicTypeBuilderPtr.h>

#include <algorithm>
#include <chrono>
#include <map>
#include <thread>
#include <stdexcept>
#include <string>
#include <vector>

namespace bustest {

namespace fdds = eprosima::fastdds::dds;
namespace types = eprosima::fastrtps::types;

inline types::DynamicTypeBuilderFactory& factory() {
  return *types::DynamicTypeBuilderFactory::get_instance();
}
inline types::DynamicType_ptr string_type() { return factory().create_string_type(types::BOUND_UNLIMITED); }
inline types::DynamicType_ptr sequence_of(types::DynamicType_ptr element) {
  types::DynamicTypeBuilder_ptr b(factory().create_sequence_builder(element, types::BOUND_UNLIMITED));
  return b->build();
}

struct Member {
  std::string name;
  types::DynamicType_ptr type;
};
inline types::DynamicType_ptr structure(const std::string& name, const std::vector<Member>& members) {
  types::DynamicTypeBuilder_ptr b(factory().create_struct_builder());
  types::MemberId id = 0;
  for (const auto& m : members) EXPECT_EQ(b->add_member(id++, m.name, m.type), types::ReturnCode_t::RETCODE_OK);
  b->set_name(name);
  return b->build();
}

inline types::DynamicType_ptr time_type() {
  return structure("builtin_interfaces::msg::dds_::Time_",
                   {{"sec", factory().create_int32_type()}, {"nanosec", factory().create_uint32_type()}});
}

// sensor_msgs/msg/JointState: header (stamp, frame_id), name[], position[], velocity[], effort[].
inline types::DynamicType_ptr joint_state_type() {
  auto header = structure("std_msgs::msg::dds_::Header_", {{"stamp", time_type()}, {"frame_id", string_type()}});
  auto doubles = sequence_of(factory().create_float64_type());
  return structure("sensor_msgs::msg::dds_::JointState_", {{"header", header},
                                                           {"name", sequence_of(string_type())},
                                                           {"position", doubles},
                                                           {"velocity", doubles},
                                                           {"effort", doubles}});
}

inline types::DynamicType_ptr cell_state_type() {
  return structure("cellvisor::msg::dds_::CellState_", {{"stamp", time_type()},
                                                        {"time", factory().create_float64_type()},
                                                        {"seq", factory().create_uint64_type()},
                                                        {"cell", string_type()},
                                                        {"run", factory().create_int64_type()},
                                                        {"state", string_type()},
                                                        {"mode", string_type()},
                                                        {"reason", string_type()},
                                                        {"commands", sequence_of(string_type())}});
}

inline types::DynamicType_ptr step_event_type() {
  return structure("cellvisor::msg::dds_::StepEvent_", {{"stamp", time_type()},
                                                        {"time", factory().create_float64_type()},
                                                        {"seq", factory().create_uint64_type()},
                                                        {"cell", string_type()},
                                                        {"kind", string_type()},
                                                        {"step", factory().create_uint64_type()},
                                                        {"transition", string_type()},
                                                        {"device", string_type()},
                                                        {"instruction", string_type()},
                                                        {"workpiece", factory().create_int32_type()},
                                                        {"error_code", string_type()},
                                                        {"error_message", string_type()}});
}

// --- reading them -------------------------------------------------------------------------------
inline std::vector<std::string> strings(types::DynamicData& d, types::MemberId id) {
  std::vector<std::string> out;
  types::DynamicData* seq = d.loan_value(id);
  for (std::uint32_t i = 0; i < seq->get_item_count(); ++i) out.push_back(seq->get_string_value(i));
  d.return_loaned_value(seq);
  return out;
}
inline std::vector<double> doubles(types::DynamicData& d, types::MemberId id) {
  std::vector<double> out;
  types::DynamicData* seq = d.loan_value(id);
  for (std::uint32_t i = 0; i < seq->get_item_count(); ++i) out.push_back(seq->get_float64_value(i));
  d.return_loaned_value(seq);
  return out;
}

struct JointSample {
  std::string frame_id;
  std::int32_t sec = 0;
  std::vector<std::string> names;
  std::vector<double> position;
};

// One participant with a reader per topic, each taking its samples into JSON-like records.
class Subscriber {
 public:
  // A participant on `domain` with the factory's default QoS (an XML default profile, if one
  // was loaded), or with `qos`; its readers in `partition` ("": the default partition).
  explicit Subscriber(int domain, const fdds::DomainParticipantQos& qos = fdds::PARTICIPANT_QOS_DEFAULT,
                      const std::string& partition = "") {
    participant_ = fdds::DomainParticipantFactory::get_instance()->create_participant(domain, qos);
    if (!participant_) throw std::runtime_error("no participant");
    fdds::SubscriberQos sq = fdds::SUBSCRIBER_QOS_DEFAULT;
    if (!partition.empty()) sq.partition().push_back(partition.c_str());
    subscriber_ = participant_->create_subscriber(sq);
  }
  ~Subscriber() {
    participant_->delete_contained_entities();
    fdds::DomainParticipantFactory::get_instance()->delete_participant(participant_);
  }

  // A reader of `topic` with `type`: reliable; transient local to get the last sample of a
  // topic that keeps it.
  fdds::DataReader* read(const std::string& topic, types::DynamicType_ptr type, bool transient_local) {
    fdds::TypeSupport ts(new types::DynamicPubSubType(type));
    if (!types_.count(ts.get_type_name())) {
      EXPECT_EQ(ts.register_type(participant_), types::ReturnCode_t::RETCODE_OK);
      types_.emplace(ts.get_type_name(), type);
    }
    fdds::Topic* t = participant_->create_topic(topic, ts.get_type_name(), fdds::TOPIC_QOS_DEFAULT);
    fdds::DataReaderQos q = fdds::DATAREADER_QOS_DEFAULT;
    q.reliability().kind = fdds::RELIABLE_RELIABILITY_QOS;
    q.durability().kind = transient_local ? fdds::TRANSIENT_LOCAL_DURABILITY_QOS : fdds::VOLATILE_DURABILITY_QOS;
    q.history().kind = fdds::KEEP_LAST_HISTORY_QOS;
    q.history().depth = 200;
    return subscriber_->create_datareader(t, q);
  }

  // Every sample waiting on `r`, each handed to `f` as dynamic data of `type`.
  template <class F>
  void take(fdds::DataReader* r, types::DynamicType_ptr type, F f) {
    types::DynamicData_ptr data(types::DynamicDataFactory::get_instance()->create_data(type));
    fdds::SampleInfo info;
    while (r->take_next_sample(data.get(), &info) == types::ReturnCode_t::RETCODE_OK)
      if (info.valid_data) f(*data);
  }

 private:
  fdds::DomainParticipant* participant_ = nullptr;
  fdds::Subscriber* subscriber_ = nullptr;
  std::map<std::string, types::DynamicType_ptr> types_;
};

// The PackML states of the cell-state samples read on `reader` within `limit`, up to the first
// one that is `until_state` ("": up to the first at all). A subscriber that joins while the cell
// comes up reads its bring-up (Stopped, Resetting) before Idle.
inline std::vector<std::string> states(Subscriber& sub, fdds::DataReader* reader,
                                       const types::DynamicType_ptr& type,
                                       std::chrono::milliseconds limit,
                                       const std::string& until_state = "") {
  std::vector<std::string> out;
  const auto until = std::chrono::steady_clock::now() + limit;
  auto done = [&] {
    return !out.empty() && (until_state.empty() ||
                            std::find(out.begin(), out.end(), until_state) != out.end());
  };
  while (std::chrono::steady_clock::now() < until && !done()) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    sub.take(reader, type, [&](types::DynamicData& m) { out.push_back(m.get_string_value(5)); });
  }
  return out;
}

}  // namespace bustest
