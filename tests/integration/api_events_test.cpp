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
    if (m.value("method", "") == "lagged") throw std::runtime_error("lagged before " + state + ": " + m.dump());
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
  // All from loopback, one address: past the default per-address limit of 64.
  Daemon d({"--virtual-time", "--param", "workpieces=5", "--max-connections-per-address", "256"});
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

// The kernel's socket buffers take events before the per-connection queue does: the server's
// send buffer (autotuned up to net.ipv4.tcp_wmem's maximum) and the client's receive buffer.
// A run that publishes several times that many bytes fills them, and then the queue.
std::size_t kernel_send_buffer_max() {
  std::ifstream in("/proc/sys/net/ipv4/tcp_wmem");
  std::size_t min = 0, def = 0, max = 0;
  in >> min >> def >> max;
  return max > 0 ? max : 4u << 20;
}

TEST(ApiEvents, ASubscriberThatStopsReadingLagsOnceAndResumesWithoutStallingAnyone) {
  constexpr int kQueue = 16;
  // An event of this cell's notification is 150 to 220 bytes, six events a workpiece.
  const int workpieces = static_cast<int>(std::min<std::size_t>(100000, 3 * kernel_send_buffer_max() / 800));
  Daemon d({"--virtual-time", "--param", "workpieces=" + std::to_string(workpieces), "--event-queue",
            std::to_string(kQueue), "--analysis-max-states", "1000"});
  // A tiny receive buffer, so that the kernel holds little on the reading side.
  RawConnection sleeper(d.port(), 4096);
  login(sleeper, kObserverToken);
  sleeper.send(rpc(1, "events.subscribe").dump() + "\n");
  json sub = sleeper.message();
  ASSERT_TRUE(sub.contains("result")) << sub.dump();
  const std::uint64_t first = sub["result"]["seq"].get<std::uint64_t>() + 1;

  // The watcher's kernel buffer holds the whole run (about 20 MB), so it never lags even when
  // this process is descheduled for a while on a busy machine; its queue is 16 events too.
  RawConnection watcher(d.port(), 48 << 20);
  login(watcher, kObserverToken);
  watcher.send(rpc(1, "events.subscribe").dump() + "\n");
  ASSERT_EQ(watcher.message()["result"]["seq"].get<std::uint64_t>() + 1, first);
  auto op = d.client(kOperatorToken);
  op.call("cell.command", {{"command", "start"}});

  // The watcher reads as it goes and sees every event of the run, in order, without a gap.
  std::vector<json> all = events_until(watcher, "Complete");
  ASSERT_EQ(all.front()["seq"], first);
  std::size_t completes = 0;
  for (std::size_t i = 0; i < all.size(); ++i) {
    ASSERT_EQ(all[i]["seq"].get<std::uint64_t>(), first + i) << "the watcher saw a gap";
    completes += all[i]["kind"] == "step.complete";
  }
  EXPECT_EQ(completes, 3u * static_cast<std::size_t>(workpieces));
  EXPECT_EQ(op.call("net.marking")["places"]["done"], workpieces);
  EXPECT_NE(d.stderr_text().find("event queue full (16); events from seq"), std::string::npos);

  // Now the sleeper reads: the events from its subscription on, gap-free, then one notice.
  std::uint64_t last = first - 1;
  json notice;
  for (;;) {
    auto l = sleeper.line(std::chrono::milliseconds(10000));
    ASSERT_TRUE(l) << "no lagged notice after seq " << last;
    json m = json::parse(*l);
    if (m["method"] == "lagged") {
      notice = m;
      break;
    }
    ASSERT_EQ(m["method"], "event") << *l;
    ASSERT_EQ(m["params"]["seq"].get<std::uint64_t>(), last + 1) << "a gap before the notice";
    ASSERT_EQ(m["params"], all[last + 1 - first]) << "not the event the watcher saw";
    last = m["params"]["seq"];
  }
  EXPECT_FALSE(notice.contains("id"));
  EXPECT_EQ(notice["jsonrpc"], "2.0");
  EXPECT_EQ(notice["params"]["first_missed"].get<std::uint64_t>(), last + 1);
  EXPECT_EQ(notice["params"]["queue_limit"], kQueue);
  RecordProperty("events_before_notice", std::to_string(last + 1 - first));
  RecordProperty("events_of_the_run", std::to_string(all.size()));
  // At least a full queue arrived before the notice, and the run went on far past it.
  EXPECT_GE(last + 1 - first, static_cast<std::uint64_t>(kQueue));
  EXPECT_LT(last, all.back()["seq"].get<std::uint64_t>());

  // The connection still answers requests; nothing else was queued for it meanwhile.
  sleeper.send(rpc(7, "cell.state").dump() + "\n");
  json st = sleeper.message();
  EXPECT_EQ(st["id"], 7) << st.dump();
  EXPECT_EQ(st["result"]["state"], "Complete");

  // Its queue has drained: the next events reach it again, the same as the watcher's.
  op.call("cell.command", {{"command", "reset"}});
  std::vector<json> after = events_until(watcher, "Idle");
  ASSERT_GT(after.front()["seq"].get<std::uint64_t>(), notice["params"]["first_missed"].get<std::uint64_t>());
  for (const auto& expected : after) {
    json m = sleeper.message(std::chrono::milliseconds(10000));
    ASSERT_EQ(m["method"], "event") << m.dump();
    EXPECT_EQ(m["params"], expected);
  }
  EXPECT_FALSE(sleeper.line(std::chrono::milliseconds(200))) << "a second notice or a stray line";
}
