// Every state x every command of the PackML table, against the state model written out here
// independently of the implementation's table.
#include <cellvisor/server/packml.hpp>
#include <gtest/gtest.h>

#include <map>

using namespace cellvisor::server::packml;

namespace {

// Expected target per (state, command); missing entries are refusals.
std::map<std::pair<std::string, std::string>, std::string> expected() {
  std::map<std::pair<std::string, std::string>, std::string> m;
  const char* stoppable[] = {"Starting", "Idle", "Suspending", "Suspended", "Unsuspending", "Execute",
                             "Holding", "Held", "Unholding", "Completing", "Complete", "Resetting"};
  for (auto s : stoppable) m[{s, "Stop"}] = "Stopping";
  const char* abortable[] = {"Stopped", "Starting", "Idle", "Suspending", "Suspended", "Unsuspending",
                             "Execute", "Stopping", "Holding", "Held", "Unholding", "Completing",
                             "Complete", "Resetting", "Clearing"};
  for (auto s : abortable) m[{s, "Abort"}] = "Aborting";
  m[{"Idle", "Start"}] = "Starting";
  m[{"Stopped", "Reset"}] = "Resetting";
  m[{"Complete", "Reset"}] = "Resetting";
  m[{"Execute", "Hold"}] = "Holding";
  m[{"Suspended", "Hold"}] = "Holding";
  m[{"Held", "Unhold"}] = "Unholding";
  m[{"Execute", "Suspend"}] = "Suspending";
  m[{"Suspended", "Unsuspend"}] = "Unsuspending";
  m[{"Aborted", "Clear"}] = "Clearing";
  return m;
}

}  // namespace

TEST(PackML, EveryStateTimesEveryCommand) {
  const auto table = expected();
  int accepted = 0;
  for (State s : all_states()) {
    for (Command c : all_commands()) {
      auto it = table.find({to_string(s), to_string(c)});
      auto got = on_command(s, c);
      if (it == table.end()) {
        EXPECT_FALSE(got.has_value()) << to_string(c) << " in " << to_string(s) << " should be refused";
      } else {
        ASSERT_TRUE(got.has_value()) << to_string(c) << " in " << to_string(s) << " should be accepted";
        EXPECT_STREQ(to_string(*got), it->second.c_str()) << to_string(c) << " in " << to_string(s);
        ++accepted;
      }
    }
  }
  EXPECT_EQ(accepted, static_cast<int>(table.size()));
  EXPECT_EQ(all_states().size() * all_commands().size(), 17u * 9u);
}

TEST(PackML, StateCompleteLeadsOnFromEveryActingState) {
  const std::map<std::string, std::string> sc = {
      {"Starting", "Execute"},   {"Completing", "Complete"}, {"Resetting", "Idle"},
      {"Holding", "Held"},       {"Unholding", "Execute"},   {"Suspending", "Suspended"},
      {"Unsuspending", "Execute"}, {"Stopping", "Stopped"},  {"Aborting", "Aborted"},
      {"Clearing", "Stopped"},   {"Execute", "Completing"}};
  for (State s : all_states()) {
    auto it = sc.find(to_string(s));
    auto got = on_state_complete(s);
    if (it == sc.end()) {
      EXPECT_FALSE(got) << to_string(s) << " is a wait state";
      EXPECT_FALSE(is_acting(s));
    } else {
      ASSERT_TRUE(got) << to_string(s);
      EXPECT_STREQ(to_string(*got), it->second.c_str());
      EXPECT_EQ(is_acting(s), s != State::Execute);
    }
  }
}

TEST(PackML, AvailableCommandsMatchTheTable) {
  for (State s : all_states()) {
    auto avail = available_commands(s);
    for (Command c : all_commands()) {
      const bool listed = std::find(avail.begin(), avail.end(), c) != avail.end();
      EXPECT_EQ(listed, on_command(s, c).has_value()) << to_string(c) << " in " << to_string(s);
    }
  }
}

TEST(PackML, NamesParseBothWaysCaseInsensitively) {
  for (State s : all_states()) EXPECT_EQ(parse_state(to_string(s)), s);
  for (Command c : all_commands()) EXPECT_EQ(parse_command(to_string(c)), c);
  EXPECT_EQ(parse_command("unhold"), Command::Unhold);
  EXPECT_EQ(parse_command("UNSUSPEND"), Command::Unsuspend);
  EXPECT_FALSE(parse_command("restart"));
  EXPECT_EQ(parse_mode("manual"), Mode::Manual);
  EXPECT_EQ(parse_mode("Production"), Mode::Production);
  EXPECT_FALSE(parse_mode("maintenance"));
}

TEST(PackML, ModeChangesOnlyWhileNotProducing) {
  EXPECT_TRUE(mode_change_allowed(State::Idle));
  EXPECT_TRUE(mode_change_allowed(State::Held));
  EXPECT_FALSE(mode_change_allowed(State::Execute));
  EXPECT_FALSE(mode_change_allowed(State::Starting));
  EXPECT_FALSE(mode_change_allowed(State::Aborting));
}
