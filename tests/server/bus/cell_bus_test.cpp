// The cell on the data bus: the real cellvisord with --dds in its own process, Robot A (the
// modular_robot on simulated drives) moving in real time, and a subscriber written here against
// Fast DDS's own API. Its types are built field by field with Fast DDS's dynamic types from the
// layout docs/distributed.md gives (ROS 2's for JointState), not from cellvisor's IDL or code: a
// sample that reads proves the documented topic names, type names and layout.
#include <gtest/gtest.h>

#include <chrono>
#include <map>
#include <set>
#include <thread>

#include <api_harness.hpp>
#include <support/devhost.hpp>

#include "bus_types.hpp"

namespace {

using namespace bustest;
using apitest::Daemon;
using apitest::json;
using namespace std::chrono_literals;

constexpr int kDomain = 151;  // this test's own DDS domain

std::filesystem::path cell_file() {
  return std::filesystem::path(CELLVISOR_SOURCE_DIR) / "tests/server/bus/bus_cell.json";
}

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

  Subscriber sub(kDomain);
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
  // Transient local: a late joiner gets the last state at once; one that joined while the
  // cell came up reads its way to Idle.
  const auto until_idle = std::chrono::steady_clock::now() + 20s;
  while (std::find(states.begin(), states.end(), "Idle") == states.end() &&
         std::chrono::steady_clock::now() < until_idle) {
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

// The cell file's "dds": its domain when the command line gives none, and a partition the bus
// writes in: a subscriber in that partition reads the cell, one in the default partition of the
// same domain does not.
TEST(CellBus, TheCellFilesDomainAndPartitionPlaceTheBus) {
  struct CleanShm {
    ~CleanShm() { cellvisor::test::clean_dds_shm(); }
  } clean_at_end;
  constexpr int kCellDomain = 153;
  Daemon d({"--dds", "--set", "/dds={\"domain\": 153, \"partition\": \"line-1\"}"}, true, true,
           cell_file());
  const auto cell_type = cell_state_type();
  Subscriber inside(kCellDomain, fdds::PARTICIPANT_QOS_DEFAULT, "line-1");
  auto* in_reader = inside.read("rt/bus_test_cell/state", cell_type, true);
  ASSERT_TRUE(in_reader);
  const auto seen = states(inside, in_reader, cell_type, 20s, "Idle");
  ASSERT_FALSE(seen.empty()) << "nothing in partition line-1 of domain 153\n" << d.stderr_text();
  EXPECT_EQ(seen.back(), "Idle") << json(seen).dump();
  Subscriber outside(kCellDomain);
  auto* out_reader = outside.read("rt/bus_test_cell/state", cell_type, true);
  ASSERT_TRUE(out_reader);
  EXPECT_TRUE(states(outside, out_reader, cell_type, 3s).empty())
      << "a reader in the default partition read the cell's state";
}

}  // namespace
