#include "cell.hpp"

using namespace cotest;
using cia402::Mode;
using cia402::State;

namespace {

bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

struct DriveCell : VirtualCell {
  SimulatedDrive* sim = nullptr;
  std::unique_ptr<Cia402Drive> drive;
  std::vector<Status> faults;

  explicit DriveCell(Cia402Options o = {}, SimulatedDriveOptions so = {}) {
    so.node = 4;
    sim = &add_drive(so);
    if (o.name.empty()) o.name = "stage";
    drive = std::make_unique<Cia402Drive>(*master, 4, o);
    drive->on_fault([this](const Status& s) { faults.push_back(s); });
    master->produce_heartbeat(100ms);
    auto s = await([&](DoneHandler d) {
      master->wait_boot(4, d, 1s);
      sim->power_on();
    });
    EXPECT_TRUE(s) << s.message;
    s = await([&](DoneHandler d) { drive->configure(d); });
    EXPECT_TRUE(s) << s.message;
  }
};

}  // namespace

TEST(Cia402Drive, ConfigureStartsTheNodeAndReportsState) {
  DriveCell cell;
  EXPECT_EQ(cell.sim->nmt_state(), NmtState::operational);
  EXPECT_EQ(cell.drive->state(), State::switch_on_disabled);
  EXPECT_EQ(cell.drive->name(), "stage");
  // The drive now produces heartbeats and the master watches them.
  cell.run_for(1s);
  EXPECT_FALSE(cell.drive->heartbeat_lost());
  EXPECT_EQ(cell.master->node_state(4), NmtState::operational);
  EXPECT_TRUE(cell.faults.empty());
}

TEST(Cia402Drive, EnableAndDisable) {
  DriveCell cell;
  auto s = cell.await([&](DoneHandler d) { cell.drive->enable(d); });
  ASSERT_TRUE(s) << s.message;
  EXPECT_EQ(cell.drive->state(), State::operation_enabled);
  EXPECT_EQ(cell.sim->state(), State::operation_enabled);
  s = cell.await([&](DoneHandler d) { cell.drive->disable(d); });
  ASSERT_TRUE(s) << s.message;
  EXPECT_EQ(cell.sim->state(), State::ready_to_switch_on);
}

TEST(Cia402Drive, ProfilePositionMoveReachesTarget) {
  DriveCell cell;
  ASSERT_TRUE(cell.await([&](DoneHandler d) { cell.drive->enable(d); }));
  const auto start = cell.clock.now();
  auto s = cell.await([&](DoneHandler d) { cell.drive->move_pp(100'000, 50'000, d); });
  ASSERT_TRUE(s) << s.message;
  EXPECT_EQ(cell.drive->mode(), Mode::profile_position);
  EXPECT_NEAR(cell.sim->position(), 100'000, 10);
  const double took = to_seconds(cell.clock.now() - start);
  // 100000 increments at 50000/s with 400000/s^2 ramps: 2 s cruise plus 0.125 s of ramps.
  EXPECT_GT(took, 2.0);
  EXPECT_LT(took, 2.4);
  cell.run_for(50ms);
  EXPECT_NEAR(cell.drive->position(), 100'000, 10);
  // And back, negative.
  s = cell.await([&](DoneHandler d) { cell.drive->move_pp(-20'000, 0, d); });
  ASSERT_TRUE(s) << s.message;
  EXPECT_NEAR(cell.sim->position(), -20'000, 10);
}

TEST(Cia402Drive, MoveRefusedWhenNotEnabled) {
  DriveCell cell;
  auto s = cell.await([&](DoneHandler d) { cell.drive->move_pp(1000, 0, d); });
  EXPECT_EQ(s.code, "refused");
  EXPECT_EQ(s.message, "drive stage (node 4): cannot move: not in 'operation enabled' (state switch on disabled, "
                       "statusword 0x0240; object 0x6041)");
}

TEST(Cia402Drive, SoftwareLimitsClampTheTarget) {
  DriveCell cell({}, {.max_position = 30'000});
  ASSERT_TRUE(cell.await([&](DoneHandler d) { cell.drive->enable(d); }));
  auto s = cell.await([&](DoneHandler d) { cell.drive->move_pp(80'000, 100'000, d); });
  ASSERT_TRUE(s) << s.message;
  EXPECT_NEAR(cell.sim->position(), 30'000, 10);
  EXPECT_TRUE(cell.drive->statusword() & cia402::sw::internal_limit);
}

TEST(Cia402Drive, CyclicSynchronousPositionFollowsTheStream) {
  DriveCell cell({.sync_tpdo = true});
  ASSERT_TRUE(cell.await([&](DoneHandler d) { cell.drive->enable(d); }));
  cell.master->start_sync(1ms);
  ASSERT_TRUE(cell.await([&](DoneHandler d) { cell.drive->start_csp(d); }));
  EXPECT_EQ(cell.sim->mode(), Mode::cyclic_sync_position);
  // A ramp of 40000 increments over 1 s, one set-point per SYNC.
  const std::int32_t from = cell.drive->position();
  const std::int32_t to = 40'000;
  int step = 0;
  std::int32_t worst_error = 0;
  cell.master->on_sync([&](std::uint64_t) {
    if (step <= 1000) cell.drive->set_target(from + (to - from) * step / 1000);
    ++step;
    worst_error = std::max(worst_error, std::abs(cell.sim->following_error()));
  });
  cell.run_until([&] { return step > 1100; }, 3s);
  EXPECT_NEAR(cell.sim->position(), to, 5);
  EXPECT_NEAR(cell.drive->position(), to, 5);  // from the SYNC TPDO
  EXPECT_LE(worst_error, 100);  // 40 increments per cycle, one cycle of lag at most twice over
  EXPECT_EQ(cell.sim->state(), State::operation_enabled);
  EXPECT_GE(cell.sim->rpdo_count(), 1000u);
  EXPECT_LE(cell.sim->missed_setpoints(), 1u);  // only the SYNC right after CSP started
}

TEST(Cia402Drive, CspJumpBeyondTheMotorFaultsWithFollowingError) {
  DriveCell cell({.sync_tpdo = true});
  ASSERT_TRUE(cell.await([&](DoneHandler d) { cell.drive->enable(d); }));
  cell.master->start_sync(1ms);
  ASSERT_TRUE(cell.await([&](DoneHandler d) { cell.drive->start_csp(d); }));
  cell.drive->set_target(500'000);
  ASSERT_TRUE(cell.run_until([&] { return cell.sim->state() == State::fault; }, 2s));
  EXPECT_EQ(cell.sim->error_code(), 0x8611);
  ASSERT_TRUE(cell.run_until([&] { return cell.faults.size() >= 2; }, 1s));
  EXPECT_TRUE(contains(cell.faults[0].message, "following error")) << cell.faults[0].message;
}

TEST(Cia402Drive, OvercurrentFaultAndReset) {
  DriveCell cell;
  ASSERT_TRUE(cell.await([&](DoneHandler d) { cell.drive->enable(d); }));
  cell.sim->inject_overcurrent();
  ASSERT_TRUE(cell.run_until([&] { return cell.drive->state() == State::fault; }, 1s));
  ASSERT_FALSE(cell.faults.empty());
  EXPECT_EQ(cell.faults[0].code, "emergency");
  EXPECT_EQ(cell.faults[0].message, "drive stage (node 4): EMCY 0x2310 over-current");
  ASSERT_TRUE(cell.drive->last_emergency());
  EXPECT_EQ(cell.drive->last_emergency()->code, 0x2310);

  auto s = cell.await([&](DoneHandler d) { cell.drive->enable(d); });
  EXPECT_EQ(s.code, "fault");
  EXPECT_TRUE(contains(s.message, "reset the fault first")) << s.message;
  EXPECT_TRUE(contains(s.message, "0x2310 over-current")) << s.message;

  s = cell.await([&](DoneHandler d) { cell.drive->fault_reset(d); });
  ASSERT_TRUE(s) << s.message;
  EXPECT_EQ(cell.sim->state(), State::switch_on_disabled);
  EXPECT_EQ(cell.sim->error_code(), 0);
  s = cell.await([&](DoneHandler d) { cell.drive->enable(d); });
  ASSERT_TRUE(s) << s.message;
  s = cell.await([&](DoneHandler d) { cell.drive->move_pp(5'000, 0, d); });
  ASSERT_TRUE(s) << s.message;
}

TEST(Cia402Drive, RefusedEnableIsATimeoutWithDetail) {
  DriveCell cell({.state_timeout = 300ms});
  cell.sim->set_refuse_enable(true);
  const auto start = cell.clock.now();
  auto s = cell.await([&](DoneHandler d) { cell.drive->enable(d); });
  EXPECT_EQ(s.code, "timeout");
  EXPECT_TRUE(contains(s.message, "drive stage (node 4): no 'operation enabled' within 300 ms after controlword "
                                  "0x000F (enable operation)"))
      << s.message;
  EXPECT_TRUE(contains(s.message, "state switched on")) << s.message;
  EXPECT_TRUE(contains(s.message, "object 0x6040/0x6041")) << s.message;
  EXPECT_LT(cell.clock.now() - start, Duration(400ms));
}

TEST(Cia402Drive, HeartbeatLossDetectedWithinItsTimeout) {
  DriveCell cell({.heartbeat_ms = 100, .heartbeat_timeout_ms = 250});
  cell.run_for(1s);
  ASSERT_FALSE(cell.drive->heartbeat_lost());
  std::optional<TimePoint> lost_at;
  cell.master->on_event([&](const NodeEvent& e) {
    if (e.kind == NodeEvent::Kind::heartbeat_lost && e.node == 4) lost_at = cell.clock.now();
  });
  const auto silent_at = cell.clock.now();
  cell.sim->set_heartbeat_silent(true);
  ASSERT_TRUE(cell.run_until([&] { return lost_at.has_value(); }, 2s));
  EXPECT_LE(*lost_at - silent_at, Duration(250ms));
  EXPECT_GT(*lost_at - silent_at, Duration(150ms));  // not before the timeout after the last heartbeat
  EXPECT_TRUE(cell.drive->heartbeat_lost());
  ASSERT_FALSE(cell.faults.empty());
  EXPECT_EQ(cell.faults.back().message, "drive stage (node 4): heartbeat lost (none within 250 ms)");
  cell.sim->set_heartbeat_silent(false);
  ASSERT_TRUE(cell.run_until([&] { return !cell.drive->heartbeat_lost(); }, 1s));
}

TEST(Cia402Drive, DriveStopsWhenTheMastersHeartbeatStops) {
  DriveCell cell({.master_heartbeat_timeout_ms = 300});
  ASSERT_TRUE(cell.await([&](DoneHandler d) { cell.drive->enable(d); }));
  std::optional<Status> move;
  cell.drive->move_pp(5'000'000, 100'000, [&](const Status& s) { move = s; });
  cell.run_for(500ms);
  ASSERT_GT(cell.sim->velocity(), 90'000);
  cell.master->produce_heartbeat(Duration::zero());  // the supervisor "dies"
  const auto stopped_at = cell.clock.now();
  ASSERT_TRUE(cell.run_until([&] { return cell.sim->state() == State::fault; }, 2s));
  // Detected within the consumer time (plus one heartbeat period of phase), then the quick-stop ramp.
  EXPECT_LE(cell.clock.now() - stopped_at, Duration(300ms + 100ms + 100ms));
  EXPECT_EQ(cell.sim->error_code(), 0x8130);
  const auto pos = cell.sim->position();
  cell.run_for(500ms);
  EXPECT_EQ(cell.sim->position(), pos);
  EXPECT_EQ(cell.sim->velocity(), 0);
  ASSERT_TRUE(move);
  EXPECT_FALSE(move->ok());
  EXPECT_TRUE(contains(move->message, "0x8130")) << move->message;
}
