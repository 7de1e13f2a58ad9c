// Limits and the daemon's start-up: connection count, idle time, a busy port, TLS, IPv6.
#include <gtest/gtest.h>

#include <cellvisor/server/api/errors.hpp>

#include "api_harness.hpp"

using namespace apitest;
namespace code = cellvisor::server::api::code;

TEST(ApiLimits, ConnectionsOverTheLimitAreToldAndClosed) {
  Daemon d({"--virtual-time", "--max-connections", "2", "--allow-anonymous-observer"});
  RawConnection a(d.port()), b(d.port());
  a.send(rpc(1, "cell.state").dump() + "\n");
  ASSERT_EQ(a.message()["id"], 1);
  b.send(rpc(1, "cell.state").dump() + "\n");
  ASSERT_EQ(b.message()["id"], 1);
  RawConnection c(d.port());
  json r = c.message();
  EXPECT_EQ(r["error"]["code"], code::kServerBusy);
  EXPECT_TRUE(c.closed_by_peer());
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
