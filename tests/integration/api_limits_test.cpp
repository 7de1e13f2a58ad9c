// Limits and the daemon's start-up: connection count, idle time, a busy port, TLS, IPv6.
#include <gtest/gtest.h>

#include <cellvisor/server/api/errors.hpp>

#include "api_harness.hpp"

using namespace apitest;
namespace code = cellvisor::server::api::code;

TEST(ApiLimits, ConnectionsOverTheLimitAreToldAndClosed) {
  Daemon d({"--virtual-time", "--max-connections", "2", "--allow-anonymous-observer",
            "--reserved-connections", "1"});
  RawConnection a(d.port()), b(d.port());
  a.send(rpc(1, "cell.state").dump() + "\n");
  ASSERT_EQ(a.message()["id"], 1);
  b.send(rpc(1, "cell.state").dump() + "\n");
  ASSERT_EQ(b.message()["id"], 1);
  // The third takes the reserved slot on probation: its first line is not a login, so it is
  // told the server is busy and closed without the request being carried out.
  RawConnection c(d.port());
  c.send(rpc(1, "cell.state").dump() + "\n");
  json r = c.message();
  EXPECT_EQ(r["error"]["code"], code::kServerBusy);
  EXPECT_TRUE(r["id"].is_null());
  EXPECT_TRUE(c.closed_by_peer());
  // A login with an unknown token is told so, then closed.
  RawConnection g(d.port());
  g.send(rpc(1, "session.login", {{"token", "guess"}}).dump() + "\n");
  EXPECT_EQ(g.message()["error"]["code"], code::kLoginFailed);
  EXPECT_EQ(g.message()["error"]["code"], code::kServerBusy);
  EXPECT_TRUE(g.closed_by_peer());
  // The reserved slot is taken by a login that succeeds; past it, a fourth is refused at once.
  RawConnection o(d.port());
  o.send(rpc(1, "session.login", {{"token", kOperatorToken}}).dump() + "\n");
  EXPECT_EQ(o.message()["result"]["role"], "operator");
  RawConnection e(d.port());
  EXPECT_EQ(e.message()["error"]["code"], code::kServerBusy);
  EXPECT_TRUE(e.closed_by_peer());
  o.send(rpc(2, "cell.state").dump() + "\n");
  EXPECT_EQ(o.message()["result"]["state"], "Idle");
}

TEST(ApiLimits, HalfLinesAndSilentConnectionsAreDroppedByTheirDeadlines) {
  Daemon d({"--virtual-time", "--line-timeout", "1", "--login-timeout", "2"});
  RawConnection half(d.port()), silent(d.port()), slow_login(d.port());
  const auto t0 = std::chrono::steady_clock::now();
  ASSERT_TRUE(half.send("{\"json"));
  // A client that logs in keeps its connection past the login deadline.
  auto op = d.client(kOperatorToken);
  json r = half.message(std::chrono::seconds(5));
  EXPECT_EQ(r["error"]["code"], code::kTooSlow) << r.dump();
  EXPECT_NE(r["error"]["message"].get<std::string>().find("not finished within 1 s"),
            std::string::npos)
      << r.dump();
  EXPECT_TRUE(half.closed_by_peer());
  EXPECT_GE(std::chrono::steady_clock::now() - t0, std::chrono::milliseconds(900));
  // A line finished in pieces within the deadline is fine, but no login within 2 s ends it.
  ASSERT_TRUE(slow_login.send(R"({"jsonrpc":"2.0","id":1,)"));
  std::this_thread::sleep_for(std::chrono::milliseconds(400));
  ASSERT_TRUE(slow_login.send(R"("method":"server.info"})"
                              "\n"));
  EXPECT_EQ(slow_login.message()["id"], 1);
  r = silent.message(std::chrono::seconds(5));
  EXPECT_EQ(r["error"]["code"], code::kTooSlow) << r.dump();
  EXPECT_NE(r["error"]["message"].get<std::string>().find("no session.login within 2 s"),
            std::string::npos)
      << r.dump();
  EXPECT_TRUE(silent.closed_by_peer());
  EXPECT_EQ(slow_login.message(std::chrono::seconds(3))["error"]["code"], code::kTooSlow);
  EXPECT_TRUE(slow_login.closed_by_peer());
  EXPECT_EQ(op.call("cell.state")["state"], "Idle");
}

// 5,000 connections that send `{"json` and never log in must not keep an operator from the
// e-stop: here the same at a smaller scale, from three client addresses (127.0.0.x).
TEST(ApiLimits, OperatorEstopGetsThroughWhileIdleConnectionsHoldEverySlot) {
  Daemon d({"--virtual-time", "--max-connections", "24", "--max-connections-per-address", "12",
            "--reserved-connections", "4", "--line-timeout", "3", "--login-timeout", "4"});
  std::vector<std::unique_ptr<RawConnection>> idle;
  auto open_from = [&](const char* source) {
    try {
      idle.push_back(std::make_unique<RawConnection>(d.port(), 0, source));
    } catch (const std::runtime_error&) {
      return false;
    }
    return idle.back()->send("{\"json");
  };
  for (int i = 0; i < 12; ++i) ASSERT_TRUE(open_from("127.0.0.1"));
  if (!open_from("127.0.0.2")) GTEST_SKIP() << "cannot connect from 127.0.0.2 here";
  for (int i = 1; i < 12; ++i) ASSERT_TRUE(open_from("127.0.0.2"));
  // Every normal slot is taken. More half-lines from a third address sit on probation and push
  // each other out of the four reserved slots.
  for (int i = 0; i < 10; ++i) ASSERT_TRUE(open_from("127.0.0.3"));
  // Past the per-address limit, a request that is not a login is refused.
  RawConnection nosy(d.port());
  nosy.send(rpc(1, "server.info").dump() + "\n");
  EXPECT_EQ(nosy.message()["error"]["code"], code::kServerBusy);
  EXPECT_TRUE(nosy.closed_by_peer());
  // The operator logs in as the first line and presses e-stop.
  RawConnection op(d.port());
  op.send(rpc(1, "session.login", {{"token", kOperatorToken}}).dump() + "\n" +
          rpc(2, "cell.estop", {{"reason", "guard door open"}}).dump() + "\n");
  json login = op.message(), estop = op.message();
  EXPECT_EQ(login["result"]["role"], "operator") << login.dump();
  EXPECT_EQ(estop["id"], 2) << estop.dump();
  ASSERT_TRUE(estop.contains("result")) << estop.dump();
  EXPECT_NE(estop["result"]["reason"].get<std::string>().find("guard door open"),
            std::string::npos);
  // The half-lines are dropped by the line deadline (the ones on probation earlier, told busy),
  // and the slots are free again.
  int too_slow = 0, busy = 0;
  for (auto& c : idle) {
    auto line = c->line(std::chrono::seconds(6));
    ASSERT_TRUE(line);
    const int code = json::parse(*line)["error"]["code"];
    too_slow += code == code::kTooSlow;
    busy += code == code::kServerBusy;
    EXPECT_TRUE(c->closed_by_peer());
  }
  EXPECT_EQ(too_slow, 24);
  EXPECT_EQ(busy, 10);
  RawConnection fresh(d.port());
  fresh.send(rpc(1, "session.login", {{"token", kObserverToken}}).dump() + "\n" +
             rpc(2, "cell.state").dump() + "\n");
  EXPECT_EQ(fresh.message()["result"]["role"], "observer");
  EXPECT_EQ(fresh.message()["result"]["state"], "Aborted");
}

TEST(ApiLimits, PerAddressLimitLeavesOtherAddressesIn) {
  Daemon d({"--virtual-time", "--max-connections-per-address", "3", "--reserved-connections", "0",
            "--allow-anonymous-observer"});
  std::vector<std::unique_ptr<RawConnection>> mine;
  for (int i = 0; i < 3; ++i) mine.push_back(std::make_unique<RawConnection>(d.port()));
  RawConnection fourth(d.port());
  EXPECT_EQ(fourth.message()["error"]["code"], code::kServerBusy);
  EXPECT_TRUE(fourth.closed_by_peer());
  std::unique_ptr<RawConnection> other;
  try {
    other = std::make_unique<RawConnection>(d.port(), 0, "127.0.0.2");
  } catch (const std::runtime_error&) {
    GTEST_SKIP() << "cannot connect from 127.0.0.2 here";
  }
  other->send(rpc(1, "cell.state").dump() + "\n");
  EXPECT_EQ(other->message()["result"]["state"], "Idle");
  // One of the three goes; its address may connect again.
  mine.pop_back();
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  RawConnection again(d.port());
  again.send(rpc(1, "cell.state").dump() + "\n");
  EXPECT_EQ(again.message()["result"]["state"], "Idle");
}

TEST(ApiLimits, IdleConnectionsAreClosedButSubscribersStay) {
  Daemon d({"--virtual-time", "--idle-timeout", "1", "--allow-anonymous-observer"});
  RawConnection idle(d.port()), watching(d.port());
  watching.send(rpc(1, "events.subscribe").dump() + "\n");
  ASSERT_TRUE(watching.message().contains("result"));
  EXPECT_TRUE(idle.closed_by_peer(std::chrono::milliseconds(4000)));
  watching.send(rpc(2, "cell.state").dump() + "\n");
  EXPECT_EQ(watching.message()["id"], 2);
}

TEST(ApiLimits, BusyPortIsOneClearLineAndANonZeroExit) {
  Daemon first({"--virtual-time"});
  const std::string addr = "127.0.0.1:" + std::to_string(first.port());
  Daemon second({"--virtual-time", "--listen", addr}, true, false);
  auto code = second.wait_exit(std::chrono::seconds(10));
  ASSERT_TRUE(code);
  EXPECT_NE(*code, 0);
  const std::string err = second.stderr_text();
  EXPECT_NE(err.find("cannot listen on " + addr + ": Address already in use"), std::string::npos) << err;
}

TEST(ApiLimits, BadTokensFileIsRefusedWithItsLine) {
  auto dir = fs::temp_directory_path() / ("cellvisor-api-tokens-" + std::to_string(::getpid()));
  fs::create_directories(dir);
  std::ofstream(dir / "tokens") << "# comment\nobserver 1234\n";
  Daemon d({"--virtual-time", "--tokens", (dir / "tokens").string()}, false, false);
  auto code = d.wait_exit(std::chrono::seconds(10));
  ASSERT_TRUE(code);
  EXPECT_NE(*code, 0);
  EXPECT_NE(d.stderr_text().find((dir / "tokens").string() + ":2:"), std::string::npos) << d.stderr_text();
  fs::remove_all(dir);
}

TEST(ApiLimits, IPv6Loopback) {
  Daemon d({"--virtual-time", "--listen", "127.0.0.1:0", "--listen", "[::1]:0", "--allow-anonymous-observer"});
  static const std::regex re("api listening on \\[::1\\]:([0-9]+)");
  std::smatch m;
  const std::string err = d.stderr_text();
  if (!std::regex_search(err, m, re)) GTEST_SKIP() << "no IPv6 loopback here: " << err;
  cellvisor::server::api::ClientOptions o;
  o.host = "::1";
  o.port = static_cast<std::uint16_t>(std::stoi(m[1]));
  cellvisor::server::api::ApiClient c(o);
  EXPECT_EQ(c.call("cell.state")["state"], "Idle");
}

TEST(ApiLimits, TlsSession) {
  auto dir = fs::temp_directory_path() / ("cellvisor-api-tls-" + std::to_string(::getpid()));
  fs::create_directories(dir);
  ASSERT_TRUE(make_test_certificate(dir));
  Daemon d({"--virtual-time", "--tls-cert", (dir / "cert.pem").string(), "--tls-key", (dir / "key.pem").string()});
  EXPECT_NE(d.stderr_text().find("(tls)"), std::string::npos);
  cellvisor::server::api::ClientOptions o;
  o.port = static_cast<std::uint16_t>(d.port());
  o.tls = true;
  o.tls_ca = (dir / "cert.pem").string();
  cellvisor::server::api::ApiClient c(o);
  c.call("session.login", {{"token", kOperatorToken}});
  EXPECT_EQ(c.call("server.info")["tls"], true);
  EXPECT_EQ(c.call("cell.state")["state"], "Idle");
  // Plain text to a TLS port gets nowhere, and the server survives it.
  {
    RawConnection raw(d.port());
    raw.send(rpc(1, "cell.state").dump() + "\n");
    EXPECT_TRUE(raw.closed_by_peer());
  }
  EXPECT_EQ(c.call("cell.state")["state"], "Idle");
  fs::remove_all(dir);
}
