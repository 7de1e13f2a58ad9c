// run_steps and run_parallel on real SDO transfers: one after the other stops at the first
// failure; all at once runs the nodes in parallel and reports the first failure in step order.
#include "cell.hpp"

#include <cellvisor/canopen/sequence.hpp>

using namespace cotest;

namespace {

Step read_step(Master& m, NodeId node, std::vector<NodeId>& order) {
  return [&m, node, &order](DoneHandler d) {
    m.sdo_read(node, 0x1000, 0, [node, &order, d](const Status& s, std::uint64_t) {
      order.push_back(node);
      d(s);
    });
  };
}

}  // namespace

TEST(CanopenSequence, StepsRunInOrderAndStopAtTheFirstFailure) {
  VirtualCell cell;
  cell.add_drive({.node = 1}).power_on();
  cell.run_for(10ms);
  cell.master->set_sdo_timeout(9, 200ms);
  std::vector<NodeId> order;
  auto s = cell.await([&](DoneHandler d) {
    run_steps({read_step(*cell.master, 1, order), read_step(*cell.master, 9, order), read_step(*cell.master, 1, order)},
              d);
  });
  EXPECT_EQ(s.code, "timeout");
  EXPECT_EQ(order, (std::vector<NodeId>{1, 9}));  // the third step never ran
}

TEST(CanopenSequence, ParallelStepsOverlapAndReportTheFirstFailureInStepOrder) {
  VirtualCell cell;
  cell.add_drive({.node = 1}).power_on();
  cell.run_for(10ms);
  for (NodeId n : {8, 9}) cell.master->set_sdo_timeout(n, 200ms);
  std::vector<NodeId> order;
  const auto start = cell.clock.now();
  auto s = cell.await([&](DoneHandler d) {
    run_parallel({read_step(*cell.master, 1, order), read_step(*cell.master, 9, order), read_step(*cell.master, 8, order)},
                 d);
  });
  // Both missing nodes time out together (after a read and its two repeats), not one after the
  // other.
  EXPECT_EQ(cell.clock.now() - start, Duration(600ms));
  EXPECT_EQ(order.size(), 3u);
  EXPECT_EQ(s.code, "timeout");
  EXPECT_EQ(s.message,
            "node 9: SDO upload 0x1000:00 timed out after 200 ms (no response, 3 attempts)");
  EXPECT_TRUE(cell.await([&](DoneHandler d) { run_parallel({}, d); }));
}
