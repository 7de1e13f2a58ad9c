#include "cell.hpp"

#include <algorithm>
#include <fstream>
#include <sstream>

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

TEST(Cia402Drive, PositionReportedWithTargetReachedIsTheDrivesOwn) {
  // Slow feedback PDOs: the last one before "target reached" is well behind the motor.
  DriveCell cell({.feedback_ms = 100});
  ASSERT_TRUE(cell.await([&](DoneHandler d) { cell.drive->enable(d); }));
  for (std::int32_t target : {20'000, 55'555, -3'000}) {
    auto s = cell.await([&](DoneHandler d) { cell.drive->move_pp(target, 100'000, d); });
    ASSERT_TRUE(s) << s.message;
    // Right at completion, before any later PDO: the value the drive stands at.
    EXPECT_EQ(cell.drive->position(), cell.sim->position());
    EXPECT_NEAR(cell.drive->position(), target, 10);
  }
  std::optional<std::int32_t> read;
  auto s = cell.await([&](DoneHandler d) {
    cell.drive->read_position([&, d](const Status& st, std::int32_t p) {
      read = p;
      d(st);
    });
  });
  ASSERT_TRUE(s) << s.message;
  EXPECT_EQ(read, cell.sim->position());
}

namespace {

// The frames of one bus, seen by one more node on it.
struct Spy {
  explicit Spy(VirtualCell& cell) : bus(can::open_bus(cell.uri, cell.io.get_executor(), cell.clock)) {
    bus->on_receive([this](const can::Frame& f) { frames.push_back(f); });
  }
  // SDO requests to node 4 that write index:sub.
  std::size_t writes(std::uint16_t index, std::uint8_t sub) const {
    std::size_t n = 0;
    for (const auto& f : frames)
      if (f.id == 0x604 && (f.data[0] & 0xE0) == 0x20 && f.data[1] == (index & 0xFF) && f.data[2] == (index >> 8) &&
          f.data[3] == sub)
        ++n;
    return n;
  }
  std::size_t count(std::uint32_t id) const {
    return std::size_t(std::count_if(frames.begin(), frames.end(), [id](const can::Frame& f) { return f.id == id; }));
  }
  std::unique_ptr<can::Bus> bus;
  std::vector<can::Frame> frames;
};

}  // namespace

TEST(Cia402Drive, FullPdoSetKeepsTheStandardLayout) {
  DriveCell cell;
  EXPECT_EQ(cell.drive->feedback_plan(),
            "TPDO1 statusword 0x6041 on change; TPDO2 position actual 0x6064, velocity actual 0x606C every 10 ms; "
            "TPDO3 following error actual 0x60F4, mode display 0x6061 every 50 ms (the drive has 4 TPDOs); RPDO1 "
            "target position 0x607A at each SYNC");
}

TEST(Cia402Drive, DriveWithTwoTpdosGetsWhatFitsAndThePollingOfTheRest) {
  SimulatedDriveOptions so;
  so.tpdo_count = 2;
  DriveCell cell({}, so);
  EXPECT_EQ(cell.drive->feedback_plan(),
            "TPDO1 statusword 0x6041, mode display 0x6061 on change; TPDO2 position actual 0x6064, velocity actual "
            "0x606C every 10 ms; by SDO every 50 ms: following error actual 0x60F4 (the drive has 2 TPDOs); RPDO1 "
            "target position 0x607A at each SYNC");
  Spy spy(cell);
  ASSERT_TRUE(cell.await([&](DoneHandler d) { cell.drive->enable(d); }));
  auto s = cell.await([&](DoneHandler d) { cell.drive->move_pp(80'000, 100'000, d); });
  ASSERT_TRUE(s) << s.message;
  EXPECT_EQ(cell.drive->position(), cell.sim->position());
  EXPECT_EQ(cell.drive->mode(), Mode::profile_position);  // from TPDO1 now
  // CSP on the drive's RPDO1, the following error polled while the axis follows a ramp.
  cell.master->start_sync(4ms);
  ASSERT_TRUE(cell.await([&](DoneHandler d) { cell.drive->start_csp(d); }));
  std::int32_t worst = 0;
  for (int i = 0; i < 250; ++i) {
    cell.drive->set_target(80'000 + i * 200);
    cell.run_for(4ms);
    worst = std::max(worst, std::abs(cell.drive->following_error()));
  }
  cell.run_for(200ms);
  EXPECT_NEAR(cell.sim->position(), 80'000 + 249 * 200, 10);
  EXPECT_GT(worst, 0) << "the polled following error never arrived";
  EXPECT_LE(cell.sim->missed_setpoints(), 1u);  // only the SYNC right after CSP started
  // No TPDO3 frames, and the reads went to 0x60F4.
  EXPECT_EQ(spy.count(0x384), 0u);
  EXPECT_TRUE(cell.faults.empty());
}

TEST(Cia402Drive, DriveWithoutTpdosIsPolledAndStillMoves) {
  SimulatedDriveOptions so;
  so.tpdo_count = 0;
  DriveCell cell({}, so);
  EXPECT_EQ(cell.drive->feedback_plan(),
            "by SDO every 50 ms: statusword 0x6041, position actual 0x6064, velocity actual 0x606C, following error "
            "actual 0x60F4, mode display 0x6061 (the drive has 0 TPDOs); RPDO1 target position 0x607A at each SYNC");
  ASSERT_TRUE(cell.await([&](DoneHandler d) { cell.drive->enable(d); }));
  auto s = cell.await([&](DoneHandler d) { cell.drive->move_pp(30'000, 100'000, d); });
  ASSERT_TRUE(s) << s.message;
  EXPECT_EQ(cell.drive->position(), cell.sim->position());
  EXPECT_NEAR(cell.drive->position(), 30'000, 10);
}

TEST(Cia402Drive, TheEdsDecidesWhatMapsAndWhatIsThere) {
  auto text = [] {
    std::ifstream in(CELLVISOR_SOURCE_DIR "/sdk/canopen/data/cellvisor-drive-sim.eds");
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
  }();
  ASSERT_FALSE(text.empty());
  // The following error is not mappable, and the EDS lists no TPDO4.
  auto section = [&](const std::string& name) { return text.find("[" + name + "]"); };
  const auto fe = section("60F4");
  ASSERT_NE(fe, std::string::npos);
  const auto map = text.find("PDOMapping=1", fe);
  ASSERT_NE(map, std::string::npos);
  text.replace(map, 12, "PDOMapping=0");
  auto eds = std::make_shared<Eds>(parse_eds(text, "drive.eds"));
  eds->objects.erase(0x1803);
  eds->objects.erase(0x1A03);
  DriveCell cell({.eds = eds});
  EXPECT_EQ(cell.drive->feedback_plan(),
            "TPDO1 statusword 0x6041 on change; TPDO2 position actual 0x6064, velocity actual 0x606C every 10 ms; "
            "TPDO3 mode display 0x6061 every 50 ms; by SDO every 50 ms: following error actual 0x60F4 (the drive has 3 "
            "TPDOs; not PDO-mappable in the EDS: following error actual 0x60F4); RPDO1 target position 0x607A at "
            "each SYNC");
  ASSERT_TRUE(cell.await([&](DoneHandler d) { cell.drive->enable(d); }));
  ASSERT_TRUE(cell.await([&](DoneHandler d) { cell.drive->move_pp(10'000, 100'000, d); }));
}

TEST(Cia402Drive, NoRpdoMeansNoCspInWords) {
  auto eds = std::make_shared<Eds>(read_eds(CELLVISOR_SOURCE_DIR "/sdk/canopen/data/cellvisor-drive-sim.eds"));
  for (std::uint16_t i = 0x1400; i <= 0x1403; ++i) eds->objects.erase(i);
  DriveCell cell({.eds = eds});
  EXPECT_TRUE(contains(cell.drive->feedback_plan(), "; no CSP: the drive has no RPDO")) << cell.drive->feedback_plan();
  ASSERT_TRUE(cell.await([&](DoneHandler d) { cell.drive->enable(d); }));
  auto s = cell.await([&](DoneHandler d) { cell.drive->start_csp(d); });
  EXPECT_EQ(s.code, "refused");
  EXPECT_TRUE(contains(s.message, "drive stage (node 4): cannot stream CSP set-points: the drive has no RPDO")) << s.message;
  // Profile Position needs no PDO from the master.
  ASSERT_TRUE(cell.await([&](DoneHandler d) { cell.drive->move_pp(5'000, 100'000, d); }));
}
