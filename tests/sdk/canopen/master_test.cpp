#include "cell.hpp"

#include <cellvisor/canopen/pdo.hpp>

using namespace cotest;
using cia402::State;

namespace {

bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

}  // namespace

TEST(CanopenMaster, BootUpAndIdentity) {
  VirtualCell cell;
  auto& drive = cell.add_drive({.node = 3, .serial = 4711});
  std::optional<NodeEvent> boot;
  cell.master->on_event([&](const NodeEvent& e) {
    if (e.kind == NodeEvent::Kind::boot_up) boot = e;
  });
  auto s = cell.await([&](DoneHandler d) {
    cell.master->wait_boot(3, d, 1s);
    drive.power_on();
  });
  ASSERT_TRUE(s) << s.message;
  ASSERT_TRUE(boot);
  EXPECT_EQ(boot->node, 3);
  EXPECT_EQ(cell.master->node_state(3), NmtState::boot_up);

  std::uint64_t vendor = 0, serial = 0;
  std::vector<std::uint8_t> name;
  s = cell.await([&](DoneHandler d) {
    cell.master->sdo_read(3, 0x1018, 1, [&](const Status& st, std::uint64_t v) { vendor = v; if (!st) d(st); });
    cell.master->sdo_read(3, 0x1018, 4, [&](const Status& st, std::uint64_t v) { serial = v; if (!st) d(st); });
    cell.master->sdo_upload(3, 0x1008, 0, [&, d](const Status& st, std::vector<std::uint8_t> v) {
      name = std::move(v);
      d(st);
    });
  });
  ASSERT_TRUE(s) << s.message;
  EXPECT_EQ(vendor, 0x00000CE1u);
  EXPECT_EQ(serial, 4711u);
  EXPECT_EQ(std::string(name.begin(), name.end()), "cellvisor drive-sim");  // segmented upload
}

TEST(CanopenMaster, BootTimeoutNamesTheNode) {
  VirtualCell cell;
  const auto start = cell.clock.now();
  auto s = cell.await([&](DoneHandler d) { cell.master->wait_boot(5, d, 2s); });
  EXPECT_EQ(s.code, "boot_timeout");
  EXPECT_EQ(s.message, "node 5: no boot-up within 2000 ms");
  EXPECT_EQ(cell.clock.now() - start, Duration(2s));
}

TEST(CanopenMaster, ResetNodeWaitsForBootUp) {
  VirtualCell cell;
  auto& drive = cell.add_drive({.node = 2});
  drive.power_on();
  cell.run_for(10ms);
  ASSERT_TRUE(cell.await([&](DoneHandler d) { cell.master->sdo_write(2, 0x1017, 0, 250, 2, d); }));
  auto s = cell.await([&](DoneHandler d) { cell.master->reset_node(2, d); });
  ASSERT_TRUE(s) << s.message;
  std::uint64_t hb = 1;
  ASSERT_TRUE(cell.await([&](DoneHandler d) {
    cell.master->sdo_read(2, 0x1017, 0, [&, d](const Status& st, std::uint64_t v) { hb = v; d(st); });
  }));
  EXPECT_EQ(hb, 0u);  // reset node restores the default
}

TEST(CanopenMaster, SdoAbortsInWords) {
  VirtualCell cell;
  cell.add_drive({.node = 1}).power_on();
  cell.run_for(10ms);
  struct Case {
    std::uint16_t index;
    std::uint8_t sub;
    std::uint64_t value;
    std::size_t size;
    std::uint32_t abort;
    const char* words;
  };
  const Case cases[] = {
      {0x6041, 0, 6, 2, 0x06010002, "attempt to write a read only object"},
      {0x2345, 0, 1, 1, 0x06020000, "object does not exist"},
      {0x1018, 9, 1, 4, 0x06090011, "sub-index does not exist"},
      {0x6040, 0, 6, 4, 0x06070010, "length of service parameter does not match"},
      {0x6081, 0, 10'000'000, 4, 0x06090031, "value of parameter written too high"},
      {0x6060, 0, 5, 1, 0x06090030, "invalid value for parameter"},
  };
  for (const auto& c : cases) {
    auto s = cell.await([&](DoneHandler d) { cell.master->sdo_write(1, c.index, c.sub, c.value, c.size, d); });
    EXPECT_EQ(s.code, "sdo_abort") << object_name(c.index, c.sub);
    EXPECT_EQ(s.abort_code, c.abort) << object_name(c.index, c.sub);
    EXPECT_TRUE(contains(s.message, "node 1: SDO download " + object_name(c.index, c.sub))) << s.message;
    EXPECT_TRUE(contains(s.message, c.words)) << s.message;
  }
  auto s = cell.await([&](DoneHandler d) {
    cell.master->sdo_upload(1, 0x7000, 0, [d](const Status& st, std::vector<std::uint8_t>) { d(st); });
  });
  EXPECT_EQ(s.message, "node 1: SDO upload 0x7000:00 aborted by the node: object does not exist in the object "
                       "dictionary (0x06020000)");
}

TEST(CanopenMaster, SdoTimeoutsPerNodeAndOneTransferAtATime) {
  VirtualCell cell({.sdo_upload_retries = 0});
  std::vector<std::string> lines;
  cell.master_bus->on_receive([](const can::Frame&) {});
  cell.master->set_sdo_timeout(9, 200ms);
  EXPECT_EQ(cell.master->sdo_timeout(9), Duration(200ms));
  EXPECT_EQ(cell.master->sdo_timeout(8), Duration(500ms));
  std::vector<std::pair<Status, Duration>> results;
  const auto start = cell.clock.now();
  for (std::uint16_t idx : {0x1000, 0x1001, 0x1017})
    cell.master->sdo_read(9, idx, 0, [&](const Status& s, std::uint64_t) {
      results.emplace_back(s, cell.clock.now() - start);
    });
  EXPECT_EQ(cell.master->sdo_queue_length(9), 3u);
  ASSERT_TRUE(cell.run_until([&] { return results.size() == 3; }));
  // Queued, not in parallel: each waits for the one before it.
  EXPECT_EQ(results[0].second, Duration(200ms));
  EXPECT_EQ(results[1].second, Duration(400ms));
  EXPECT_EQ(results[2].second, Duration(600ms));
  EXPECT_EQ(results[0].first.code, "timeout");
  EXPECT_EQ(results[0].first.message, "node 9: SDO upload 0x1000:00 timed out after 200 ms (no response)");
  EXPECT_EQ(results[2].first.abort_code, 0x05040000u);
}

// A bus end that loses the first `drop` frames its owner sends which `match` picks, as a busy
// socket's receive queue or a gateway under load once did with a drive's SDO answer.
class LossyBus final : public can::Bus {
 public:
  LossyBus(std::unique_ptr<can::Bus> inner, std::function<bool(const can::Frame&)> match, int drop)
      : inner_(std::move(inner)), match_(std::move(match)), drop_(drop) {}
  const std::string& uri() const override { return inner_->uri(); }
  void send(const can::Frame& f) override {
    if (drop_ > 0 && match_(f)) {
      --drop_;
      ++dropped;
      return;
    }
    inner_->send(f);
  }
  void on_receive(ReceiveHandler h) override { inner_->on_receive(std::move(h)); }
  void on_state(StateHandler h) override { inner_->on_state(std::move(h)); }
  can::BusState state() const override { return inner_->state(); }
  can::BusStatistics statistics() const override { return inner_->statistics(); }
  void close() override { inner_->close(); }
  int dropped = 0;

 private:
  std::unique_ptr<can::Bus> inner_;
  std::function<bool(const can::Frame&)> match_;
  int drop_;
};

// The drive answers every upload, but its first answer (or first two) never reach the master.
TEST(CanopenMaster, AnUploadWhoseAnswerIsLostIsAskedAgain) {
  for (int lost : {1, 2, 3}) {
    SCOPED_TRACE("answers lost: " + std::to_string(lost));
    VirtualCell cell;
    auto spy = can::open_bus(cell.uri, cell.io.get_executor(), cell.clock);
    std::vector<std::string> seen;
    spy->on_receive([&](const can::Frame& f) { seen.push_back(can::to_string(f)); });
    auto lossy = std::make_unique<LossyBus>(
        can::open_bus(cell.uri, cell.io.get_executor(), cell.clock),
        [](const can::Frame& f) { return f.id == 0x585; }, lost);
    auto& wire = *lossy;
    SimulatedDrive drive(wire, cell.clock, cell.io.get_executor(), {.node = 5, .serial = 77});
    drive.power_on();
    cell.run_for(10ms);
    cell.master->set_sdo_timeout(5, 100ms);
    seen.clear();
    const auto start = cell.clock.now();
    std::optional<Status> result;
    std::uint64_t serial = 0;
    cell.master->sdo_read(5, 0x1018, 4, [&](const Status& s, std::uint64_t v) {
      result = s;
      serial = v;
    });
    ASSERT_TRUE(cell.run_until([&] { return result.has_value(); }));
    const Duration took = cell.clock.now() - start;
    cell.run_for(10ms);  // the spy's copy of the last frame
    // Each lost answer costs one timeout: the request is aborted (05040000) and sent again.
    std::vector<std::string> requests;
    for (const auto& f : seen)
      if (f.rfind("605#", 0) == 0) requests.push_back(f);
    if (lost <= 2) {
      ASSERT_TRUE(*result) << result->message;
      EXPECT_EQ(serial, 77u);
      EXPECT_GE(took, Duration(lost * 100ms));
      EXPECT_LT(took, Duration(lost * 100ms + 50ms));
      ASSERT_EQ(requests.size(), std::size_t(2 * lost + 1));
      for (int i = 0; i < lost; ++i) {
        EXPECT_EQ(requests[std::size_t(2 * i)], "605#4018100400000000");
        EXPECT_EQ(requests[std::size_t(2 * i + 1)], "605#8018100400000405");
      }
      EXPECT_EQ(requests.back(), "605#4018100400000000");
    } else {
      // Two repeats are the most: the third loss fails the read, in words.
      EXPECT_EQ(result->code, "timeout");
      EXPECT_EQ(result->message,
                "node 5: SDO upload 0x1018:04 timed out after 100 ms (no response, 3 attempts)");
      EXPECT_EQ(took, Duration(300ms));
      EXPECT_EQ(requests.size(), 6u);
    }
    EXPECT_EQ(wire.dropped, lost);
    // The channel is free again: the next read is answered at once.
    result.reset();
    cell.master->sdo_read(5, 0x1000, 0, [&](const Status& s, std::uint64_t) { result = s; });
    ASSERT_TRUE(cell.run_until([&] { return result.has_value(); }));
    EXPECT_TRUE(*result) << result->message;
  }
}

// An answer that was only late, not lost, comes twice (to the request and to its repeat): the
// second one is not taken for the answer of the next transfer.
TEST(CanopenMaster, ALateAnswerToARepeatedUploadIsNotTakenForTheNextOne) {
  VirtualCell cell;
  cell.master->set_sdo_timeout(6, 100ms);
  auto node = can::open_bus(cell.uri, cell.io.get_executor(), cell.clock);
  // A node that answers each upload request 120 ms late (after the master's 100 ms timeout) and
  // each download 80 ms late (within it).
  node->on_receive([&](const can::Frame& f) {
    if (f.id != 0x606) return;
    const bool upload = f.data[0] == 0x40, download = (f.data[0] >> 5) == 1;
    if (!upload && !download) return;
    cell.clock.schedule(
        cell.clock.now() + (upload ? 120ms : 80ms), cell.io.get_executor(), [&node, upload] {
          node->send(can::parse_frame(upload ? "586#4318100478563412" : "586#6017100000000000"));
        });
  });
  std::optional<Status> read, write;
  std::uint64_t value = 0;
  cell.master->sdo_read(6, 0x1018, 4, [&](const Status& s, std::uint64_t v) {
    read = s;
    value = v;
  });
  // Asked at 0 and again at 100 ms; the first answer comes at 120 ms, its twin at 220 ms.
  ASSERT_TRUE(cell.run_until([&] { return read.has_value(); }));
  ASSERT_TRUE(*read) << read->message;
  EXPECT_EQ(value, 0x12345678u);
  // A write under way from 170 to 250 ms, when the twin arrives.
  cell.run_for(50ms);
  cell.master->sdo_write(6, 0x1017, 0, 100, 2, [&](const Status& s) { write = s; });
  ASSERT_TRUE(cell.run_until([&] { return write.has_value(); }));
  EXPECT_TRUE(*write) << write->message;
}

TEST(CanopenMaster, SdoTimeoutSendsAbortAndDoesNotRetransmit) {
  VirtualCell cell;
  auto spy_bus = can::open_bus(cell.uri, cell.io.get_executor(), cell.clock);
  std::vector<std::string> seen;
  spy_bus->on_receive([&](const can::Frame& f) { seen.push_back(can::to_string(f)); });
  cell.master->set_sdo_timeout(4, 100ms);
  auto s = cell.await([&](DoneHandler d) { cell.master->sdo_write(4, 0x6040, 0, 0x0F, 2, d); });
  EXPECT_EQ(s.code, "timeout");
  cell.run_for(300ms);
  ASSERT_EQ(seen.size(), 2u);
  EXPECT_EQ(seen[0], "604#2B4060000F000000");
  EXPECT_EQ(seen[1], "604#8040600000000405");
}

TEST(CanopenMaster, ConfigurePdoAndReadItBack) {
  VirtualCell cell;
  cell.add_drive({.node = 6}).power_on();
  cell.run_for(10ms);
  PdoConfig c;
  c.transmit = true;
  c.number = 2;
  c.transmission_type = 1;
  c.mapping = PdoMapping{{{0x6064, 0, 32}, {0x606C, 0, 32}}};
  auto s = cell.await([&](DoneHandler d) { cell.master->configure_pdo(6, c, d); });
  ASSERT_TRUE(s) << s.message;
  PdoConfig back;
  s = cell.await([&](DoneHandler d) {
    cell.master->read_pdo(6, true, 2, [&, d](const Status& st, PdoConfig p) {
      back = p;
      d(st);
    });
  });
  ASSERT_TRUE(s) << s.message;
  EXPECT_EQ(back.cob_id, 0x286u);
  EXPECT_TRUE(back.enabled);
  EXPECT_EQ(back.transmission_type, 1);
  EXPECT_EQ(back.mapping.entries, c.mapping.entries);

  // Mapping an object that cannot be mapped is refused with the drive's abort, in context.
  PdoConfig bad = c;
  bad.number = 3;
  bad.mapping = PdoMapping{{{0x1018, 1, 32}}};
  s = cell.await([&](DoneHandler d) { cell.master->configure_pdo(6, bad, d); });
  EXPECT_EQ(s.abort_code, 0x06040041u);
  EXPECT_TRUE(contains(s.message, "node 6: configuring TPDO3")) << s.message;
  EXPECT_TRUE(contains(s.message, "0x1A02:01")) << s.message;
}

TEST(CanopenMaster, SyncProducerOnAFixedGridWithHandlersAfterEachSync) {
  VirtualCell cell;
  auto& drive = cell.add_drive({.node = 1, .record_sync = true});
  drive.power_on();
  cell.run_for(5ms);
  cell.master->nmt(NmtCommand::start, 1);
  std::vector<std::uint64_t> counts;
  cell.master->on_sync([&](std::uint64_t n) { counts.push_back(n); });
  cell.master->start_sync(2ms);
  cell.run_for(21ms);
  cell.master->stop_sync();
  cell.run_for(10ms);
  EXPECT_EQ(counts.size(), 10u);
  EXPECT_EQ(drive.sync_count(), 10u);
  ASSERT_GE(drive.sync_times().size(), 2u);
  for (std::size_t i = 1; i < drive.sync_times().size(); ++i)
    EXPECT_EQ(drive.sync_times()[i] - drive.sync_times()[i - 1], Duration(2ms));
}
