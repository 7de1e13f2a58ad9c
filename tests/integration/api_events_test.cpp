// Event subscriptions under load: many subscribers see one gap-free sequence, and a subscriber
// that never reads neither slows the cell nor the others.
#include <gtest/gtest.h>
#include <sys/resource.h>

#include "api_harness.hpp"

using namespace apitest;

namespace {

// Reads event notifications from a raw connection until the cell reports `state`.
std::vector<json> events_until(RawConnection& c, const std::string& state) {
  std::vector<json> out;
  for (;;) {
    auto l = c.line(std::chrono::milliseconds(20000));
    if (!l) throw std::runtime_error("no event before " + state);
    json m = json::parse(*l);
    if (m.value("method", "") != "event") continue;
    out.push_back(m["params"]);
    if (m["params"]["kind"] == "state" && m["params"]["state"] == state) return out;
  }
}

void login(RawConnection& c, const std::string& token) {
  c.send(rpc(0, "session.login", {{"token", token}}).dump() + "\n");
  json r = c.message();
  if (!r.contains("result")) throw std::runtime_error("login failed: " + r.dump());
}

}  // namespace

TEST(ApiEvents, TwoHundredSubscribersSeeTheSameSequenceWithoutGaps) {
  rlimit rl{};
  getrlimit(RLIMIT_NOFILE, &rl);
  if (rl.rlim_cur < 1024) {
    rl.rlim_cur = std::min<rlim_t>(1024, rl.rlim_max);
    setrlimit(RLIMIT_NOFILE, &rl);
  }
  Daemon d({"--virtual-time", "--param", "workpieces=5"});
  constexpr int kClients = 200;
  std::vector<std::unique_ptr<RawConnection>> clients;
  for (int i = 0; i < kClients; ++i) {
    clients.push_back(std::make_unique<RawConnection>(d.port()));
    login(*clients.back(), kObserverToken);
    clients.back()->send(rpc(1, "events.subscribe").dump() + "\n");
    json r = clients.back()->message();
    ASSERT_EQ(r["result"]["subscribed"], true) << r.dump();
  }
  auto op = d.client(kOperatorToken);
  op.call("cell.command", {{"command", "start"}});

  std::vector<json> reference;
  for (int i = 0; i < kClients; ++i) {
    auto events = events_until(*clients[i], "Complete");
    ASSERT_FALSE(events.empty());
    for (std::size_t k = 1; k < events.size(); ++k)
      ASSERT_EQ(events[k]["seq"].get<std::uint64_t>(), events[k - 1]["seq"].get<std::uint64_t>() + 1)
          << "client " << i << " saw a gap";
    if (i == 0) {
      reference = events;
      std::size_t completes = 0;
      for (const auto& e : events) completes += e["kind"] == "step.complete";
      EXPECT_EQ(completes, 15u);  // 3 steps per workpiece
    } else {
      ASSERT_EQ(events, reference) << "client " << i << " saw another sequence";
    }
  }
  EXPECT_EQ(op.call("cell.state")["state"], "Complete");
}

TEST(ApiEvents, FiltersSelectKindsAndDevices) {
  Daemon d({"--virtual-time"});
  auto steps = d.client(kObserverToken);
  steps.call("events.subscribe", {{"kinds", {"step.complete", "state"}}, {"devices", {"press"}}});
  auto op = d.client(kOperatorToken);
  op.call("cell.command", {{"command", "start"}});
  int press = 0;
  for (;;) {
    auto n = steps.next_notification(std::chrono::milliseconds(10000));
    ASSERT_TRUE(n);
    const json& e = (*n)["params"];
    ASSERT_EQ(e["kind"], "step.complete") << e.dump();  // state events carry no device
    EXPECT_EQ(e["device"], "press");
    if (++press == 3) break;
  }
}

TEST(ApiEvents, SubscriberThatNeverReadsDoesNotStallTheCell) {
  Daemon d({"--virtual-time", "--param", "workpieces=100", "--event-queue", "8"});
  // A tiny receive buffer, so the server's writes back up quickly.
  RawConnection sleeper(d.port(), 4096);
  login(sleeper, kObserverToken);
  sleeper.send(rpc(1, "events.subscribe").dump() + "\n");
  ASSERT_TRUE(sleeper.message().contains("result"));

  auto watcher = d.client(kObserverToken);
  watcher.call("events.subscribe", {{"kinds", {"state"}}});
  auto op = d.client(kOperatorToken);
  // Several runs, so the events far outgrow the socket buffers and the queue limit.
  for (int run = 0; run < 3; ++run) {
    if (run > 0) op.call("cell.command", {{"command", "reset"}});
    bool idle = run == 0;
    while (!idle) {
      auto n = watcher.next_notification(std::chrono::milliseconds(20000));
      ASSERT_TRUE(n) << "the cell did not reset";
      idle = (*n)["params"]["state"] == "Idle";
    }
    op.call("cell.command", {{"command", "start"}});
    bool complete = false;
    while (!complete) {
      auto n = watcher.next_notification(std::chrono::milliseconds(20000));
      ASSERT_TRUE(n) << "the cell did not reach Complete";
      complete = (*n)["params"]["state"] == "Complete";
    }
    EXPECT_EQ(op.call("net.marking")["places"]["done"], 100);
  }

  // Now the sleeper reads: gap-free events, then one lagged notice naming the first missed seq.
  std::uint64_t last = 0, first_missed = 0;
  int lagged = 0;
  for (;;) {
    auto l = sleeper.line(std::chrono::milliseconds(500));
    if (!l) break;
    json m = json::parse(*l);
    if (m["method"] == "lagged") {
      ++lagged;
      first_missed = m["params"]["first_missed"];
      EXPECT_GT(first_missed, last);
      continue;
    }
    ASSERT_EQ(m["method"], "event");
    const std::uint64_t seq = m["params"]["seq"];
    if (last != 0 && lagged == 0) {
      EXPECT_EQ(seq, last + 1);
    }
    if (lagged > 0 && first_missed != 0) {
      EXPECT_GT(seq, first_missed);  // events resume after the gap
    }
    last = seq;
  }
  // Whether the kernel's socket buffers absorbed everything or the queue limit was reached
  // depends on the machine: either every event arrived, or a lagged notice explains the gap.
  EXPECT_GT(last, 0u);
  if (lagged == 0) {
    EXPECT_GE(last, 3u * 100u * 6u) << "a silent gap: events missing without a lagged notice";
  }
}
