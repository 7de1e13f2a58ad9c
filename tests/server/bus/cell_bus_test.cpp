// The cell on the data bus: the real cellvisord with --dds in its own process, Robot A (the
// modular_robot on simulated drives) moving in real time, and a subscriber written here against
// Fast DDS's own API. Its types are built field by field with Fast DDS's dynamic types from the
// layout docs/distributed.md gives (ROS 2's for JointState), not from cellvisor's IDL or code: a
// sample that reads proves the documented topic names, type names and layout.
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

#include <chrono>
#include <map>
#include <set>
#include <thread>

#include <api_harness.hpp>
#include <support/devhost.hpp>

namespace {

namespace fdds = eprosima::fastdds::dds;
namespace types = eprosima::fastrtps::types;
using apitest::Daemon;
using apitest::json;
using namespace std::chrono_literals;

constexpr int kDomain = 151;  // this test's own DDS domain

std::filesystem::path cell_file() {
  return std::filesystem::path(CELLVISOR_SOURCE_DIR) / "tests/server/bus/bus_cell.json";
}

// --- the documented types, by hand ------------------------------------------------------------
types::DynamicTypeBuilderFactory& factory() {
  return *types::DynamicTypeBuilderFactory::get_instance();
}
types::DynamicType_ptr string_type() { return factory().create_string_type(types::BOUND_UNLIMITED); }
types::DynamicType_ptr sequence_of(types::DynamicType_ptr element) {
  types::DynamicTypeBuilder_ptr b(factory().create_sequence_builder(element, types::BOUND_UNLIMITED));
  return b->build();
}

struct Member {
  std::string name;
  types::DynamicType_ptr type;
};
types::DynamicType_ptr structure(const std::string& name, const std::vector<Member>& members) {
  types::DynamicTypeBuilder_ptr b(factory().create_struct_builder());
  types::MemberId id = 0;
  for (const auto& m : members) EXPECT_EQ(b->add_member(id++, m.name, m.type), types::ReturnCode_t::RETCODE_OK);
  b->set_name(name);
  return b->build();
}

types::DynamicType_ptr time_type() {
  return structure("builtin_interfaces::msg::dds_::Time_",
                   {{"sec", factory().create_int32_type()}, {"nanosec", factory().create_uint32_type()}});
}

// sensor_msgs/msg/JointState: header (stamp, frame_id), name[], position[], velocity[], effort[].
types::DynamicType_ptr joint_state_type() {
  auto header = structure("std_msgs::msg::dds_::Header_", {{"stamp", time_type()}, {"frame_id", string_type()}});
  auto doubles = sequence_of(factory().create_float64_type());
  return structure("sensor_msgs::msg::dds_::JointState_", {{"header", header},
                                                           {"name", sequence_of(string_type())},
                                                           {"position", doubles},
                                                           {"velocity", doubles},
                                                           {"effort", doubles}});
}

types::DynamicType_ptr cell_state_type() {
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

types::DynamicType_ptr step_event_type() {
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
std::vector<std::string> strings(types::DynamicData& d, types::MemberId id) {
  std::vector<std::string> out;
  types::DynamicData* seq = d.loan_value(id);
  for (std::uint32_t i = 0; i < seq->get_item_count(); ++i) out.push_back(seq->get_string_value(i));
  d.return_loaned_value(seq);
  return out;
}
std::vector<double> doubles(types::DynamicData& d, types::MemberId id) {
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
  Subscriber() {
    participant_ = fdds::DomainParticipantFactory::get_instance()->create_participant(
        kDomain, fdds::PARTICIPANT_QOS_DEFAULT);
    if (!participant_) throw std::runtime_error("no participant");
    subscriber_ = participant_->create_subscriber(fdds::SUBSCRIBER_QOS_DEFAULT);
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

TEST(CellBus, AnIndependentSubscriberFollowsTheCellByItsDocumentedTopicsAndTypes) {
  struct CleanShm {
    ~CleanShm() { cellvisor::test::clean_dds_shm(); }
  } clean_at_end;
  Daemon d({"--dds", "--dds-domain", std::to_string(kDomain), "--dds-joint-rate", "50"}, true, true, cell_file());
  auto api = d.client(apitest::kOperatorToken);
  // The joint names the robot reports, to compare with the topic's.
  const json status = api.call("device.status", {{"device", "robotA"}});
  const json joint_names = status["status"]["joints"];
  ASSERT_EQ(joint_names.size(), 7u) << status.dump();

  Subscriber sub;
  // "bus-test.cell" as a ROS 2 name token.
  const auto cell_type = cell_state_type();
  const auto step_type = step_event_type();
  const auto joint_type = joint_state_type();
  auto* state_reader = sub.read("rt/bus_test_cell/state", cell_type, true);
  auto* step_reader = sub.read("rt/bus_test_cell/steps", step_type, false);
  auto* joint_reader = sub.read("rt/bus_test_cell/robotA/joint_states", joint_type, false);
  ASSERT_TRUE(state_reader && step_reader && joint_reader);

  std::vector<std::string> states;
  std::string cell_name;
  std::vector<std::string> idle_commands;
  auto take_states = [&] {
    sub.take(state_reader, cell_type, [&](types::DynamicData& m) {
      states.push_back(m.get_string_value(5));
      cell_name = m.get_string_value(3);
      if (states.back() == "Idle") idle_commands = strings(m, 8);
      EXPECT_EQ(m.get_string_value(6), "Production");
    });
  };
  // A late joiner gets the last state at once (transient local): the cell is Idle.
  const auto until_idle = std::chrono::steady_clock::now() + 20s;
  while (states.empty() && std::chrono::steady_clock::now() < until_idle) {
    std::this_thread::sleep_for(20ms);
    take_states();
  }
  ASSERT_FALSE(states.empty()) << "no cell state on rt/bus_test_cell/state\n" << d.stderr_text();
  EXPECT_EQ(states.back(), "Idle");
  EXPECT_EQ(cell_name, "bus-test.cell");
  EXPECT_NE(std::find(idle_commands.begin(), idle_commands.end(), "Start"), idle_commands.end());

  // Joint states flow before anything moves; the subscriber waits to be matched with the steps
  // writer too before the cell starts (volatile: what comes before the match is not for it).
  std::vector<JointSample> joints;
  auto take_joints = [&] {
    sub.take(joint_reader, joint_type, [&](types::DynamicData& m) {
      JointSample s;
      types::DynamicData* header = m.loan_value(0);
      types::DynamicData* stamp = header->loan_value(0);
      s.sec = stamp->get_int32_value(0);
      header->return_loaned_value(stamp);
      s.frame_id = header->get_string_value(1);
      m.return_loaned_value(header);
      s.names = strings(m, 1);
      s.position = doubles(m, 2);
      joints.push_back(std::move(s));
    });
  };
  const auto until_flow = std::chrono::steady_clock::now() + 20s;
  fdds::SubscriptionMatchedStatus matched;
  while ((joints.empty() || (step_reader->get_subscription_matched_status(matched), matched.current_count == 0)) &&
         std::chrono::steady_clock::now() < until_flow) {
    std::this_thread::sleep_for(20ms);
    take_joints();
  }
  ASSERT_FALSE(joints.empty()) << "no joint states on rt/bus_test_cell/robotA/joint_states\n" << d.stderr_text();
  ASSERT_GT(matched.current_count, 0) << "the steps topic was never matched";
  const std::size_t before = joints.size();

  api.call("cell.command", {{"command", "start"}});
  std::vector<std::pair<std::string, std::string>> steps;  // kind, transition
  std::set<std::string> step_devices;
  const auto until_done = std::chrono::steady_clock::now() + 60s;
  while (std::find(states.begin(), states.end(), "Complete") == states.end() &&
         std::chrono::steady_clock::now() < until_done) {
    std::this_thread::sleep_for(20ms);
    take_states();
    take_joints();
    sub.take(step_reader, step_type, [&](types::DynamicData& m) {
      steps.emplace_back(m.get_string_value(4), m.get_string_value(6));
      step_devices.insert(m.get_string_value(7));
      EXPECT_EQ(m.get_string_value(3), "bus-test.cell");
      EXPECT_GT(m.get_uint64_value(5), 0u);  // the instruction id
    });
  }
  ASSERT_NE(std::find(states.begin(), states.end(), "Complete"), states.end())
      << "the cell did not complete; states seen: " << json(states).dump() << "\n" << d.stderr_text();
  std::this_thread::sleep_for(300ms);
  sub.take(step_reader, step_type, [&](types::DynamicData& m) {
    steps.emplace_back(m.get_string_value(4), m.get_string_value(6));
    step_devices.insert(m.get_string_value(7));
  });

  // Every state on the way, in order.
  const std::vector<std::string> want = {"Idle", "Starting", "Execute", "Completing", "Complete"};
  std::vector<std::string> seen_order;
  for (const auto& s : states)
    if (std::find(want.begin(), want.end(), s) != want.end() && (seen_order.empty() || seen_order.back() != s))
      seen_order.push_back(s);
  EXPECT_EQ(seen_order, want) << json(states).dump();

  // Two workpieces: each transition started and completed twice, nothing failed.
  std::map<std::pair<std::string, std::string>, int> count;
  for (const auto& s : steps) ++count[s];
  for (const char* t : {"reach", "wait", "back"}) {
    EXPECT_EQ((count[{"start", t}]), 2) << t;
    EXPECT_EQ((count[{"complete", t}]), 2) << t;
  }
  EXPECT_EQ(step_devices, (std::set<std::string>{"robotA", "timer"}));

  // The joint states name the robot's joints, and the robot moved while they were watched.
  ASSERT_GT(joints.size(), before);
  double travel = 0;
  for (const auto& s : joints) {
    ASSERT_EQ(s.names.size(), joint_names.size());
    for (std::size_t i = 0; i < s.names.size(); ++i) EXPECT_EQ(s.names[i], joint_names[i]);
    ASSERT_EQ(s.position.size(), 7u);
    EXPECT_EQ(s.frame_id, "robotA");
    EXPECT_GT(s.sec, 1'700'000'000);  // a wall-clock stamp
  }
  for (std::size_t k = 1; k < joints.size(); ++k)
    for (std::size_t i = 0; i < 7; ++i) travel += std::abs(joints[k].position[i] - joints[k - 1].position[i]);
  EXPECT_GT(travel, 0.5) << "the published joints did not move";
  // It ends where it began (move_joints back to the initial configuration).
  const std::vector<double> initial = {0, 0.6, 0, 1.2, 0, 0.6, 0};
  for (std::size_t i = 0; i < 7; ++i) EXPECT_NEAR(joints.back().position[i], initial[i], 1e-3) << i;
}

}  // namespace
