// The line protocol byte by byte, as socat or a hand-written client sees it: partial lines,
// several requests in one packet, batches, notifications, malformed and oversize input.
#include <gtest/gtest.h>

#include <cellvisor/server/api/errors.hpp>

#include "api_harness.hpp"

using namespace apitest;
namespace code = cellvisor::server::api::code;

namespace {

class ApiWire : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    daemon_ = new Daemon({"--virtual-time", "--allow-anonymous-observer", "--max-line-bytes", "4096"});
  }
  static void TearDownTestSuite() {
    delete daemon_;
    daemon_ = nullptr;
  }
  static Daemon* daemon_;
};
Daemon* ApiWire::daemon_ = nullptr;

}  // namespace

TEST_F(ApiWire, PartialLinesAndTwoRequestsInOnePacket) {
  RawConnection c(daemon_->port());
  ASSERT_TRUE(c.send(R"({"jsonrpc":"2.0","id":1,"met)"));
  EXPECT_FALSE(c.line(std::chrono::milliseconds(100)));  // nothing until the line is complete
  ASSERT_TRUE(c.send(R"(hod":"cell.state"})"
                     "\n"));
  json r = c.message();
  EXPECT_EQ(r["jsonrpc"], "2.0");
  EXPECT_EQ(r["id"], 1);
  EXPECT_EQ(r["result"]["state"], "Idle");
  ASSERT_TRUE(c.send(R"({"jsonrpc":"2.0","id":"a","method":"server.info"})"
                     "\r\n"
                     R"({"jsonrpc":"2.0","id":"b","method":"cell.state"})"
                     "\n"));
  EXPECT_EQ(c.message()["id"], "a");
  EXPECT_EQ(c.message()["id"], "b");
}

TEST_F(ApiWire, IdsAreEchoedAndNotificationsNeverAnswered) {
  RawConnection c(daemon_->port());
  // A notification, even of an unknown method or with bad params, gets no reply.
  ASSERT_TRUE(c.send(R"({"jsonrpc":"2.0","method":"cell.state"})"
                     "\n"
                     R"({"jsonrpc":"2.0","method":"no.such"})"
                     "\n"
                     R"({"jsonrpc":"2.0","method":"cell.state","params":{"x":1}})"
                     "\n"
                     R"({"jsonrpc":"2.0","id":null,"method":"cell.state"})"
                     "\n"
                     R"({"jsonrpc":"2.0","id":-7.5,"method":"cell.state"})"
                     "\n"));
  json r = c.message();
  EXPECT_TRUE(r.contains("id"));
  EXPECT_TRUE(r["id"].is_null());
  EXPECT_TRUE(r.contains("result"));
  EXPECT_EQ(c.message()["id"], -7.5);
  EXPECT_FALSE(c.line(std::chrono::milliseconds(100)));
}

TEST_F(ApiWire, Batches) {
  RawConnection c(daemon_->port());
  ASSERT_TRUE(c.send(R"([{"jsonrpc":"2.0","id":1,"method":"cell.state"},)"
                     R"({"jsonrpc":"2.0","method":"cell.state"},)"
                     R"({"jsonrpc":"2.0","id":2,"method":"no.such"},)"
                     R"(42])"
                     "\n"));
  json r = c.message();
  ASSERT_TRUE(r.is_array());
  ASSERT_EQ(r.size(), 3u);
  EXPECT_EQ(r[0]["id"], 1);
  EXPECT_EQ(r[0]["result"]["state"], "Idle");
  EXPECT_EQ(r[1]["id"], 2);
  EXPECT_EQ(r[1]["error"]["code"], code::kMethodNotFound);
  EXPECT_TRUE(r[2]["id"].is_null());
  EXPECT_EQ(r[2]["error"]["code"], code::kInvalidRequest);
  // A batch of notifications only: no reply at all. An empty batch: one error.
  ASSERT_TRUE(c.send(R"([{"jsonrpc":"2.0","method":"cell.state"}])"
                     "\n[]\n"));
  r = c.message();
  EXPECT_TRUE(r.is_object());
  EXPECT_EQ(r["error"]["code"], code::kInvalidRequest);
}

TEST_F(ApiWire, MalformedInputKeepsTheConnectionUsable) {
  RawConnection c(daemon_->port());
  const std::vector<std::pair<std::string, int>> cases = {
      {"{not json", code::kParseError},
      {"\xff\xfe{}", code::kParseError},
      {"{\"jsonrpc\":\"2.0\",\"id\":1,\"method\":\"cell.state\"", code::kParseError},
      {std::string(200, '[') + std::string(200, ']'), code::kParseError},
      {"42", code::kInvalidRequest},
      {R"({"jsonrpc":"1.0","id":1,"method":"cell.state"})", code::kInvalidRequest},
      {R"({"jsonrpc":"2.0","id":1,"method":7})", code::kInvalidRequest},
      {R"({"jsonrpc":"2.0","id":{"x":1},"method":"cell.state"})", code::kInvalidRequest},
      {R"({"jsonrpc":"2.0","id":1,"method":"cell.state","extra":1})", code::kInvalidRequest},
      {R"({"jsonrpc":"2.0","id":1,"method":"cell.state","params":"x"})", code::kInvalidRequest},
      {R"({"jsonrpc":"2.0","id":1,"method":"cell.state","params":[]})", code::kInvalidParams},
  };
  for (const auto& [text, expected] : cases) {
    ASSERT_TRUE(c.send(text + "\n"));
    json r = c.message();
    EXPECT_EQ(r["jsonrpc"], "2.0") << text;
    ASSERT_TRUE(r.contains("error")) << text;
    EXPECT_EQ(r["error"]["code"], expected) << text;
    EXPECT_TRUE(r.contains("id")) << text;
  }
  ASSERT_TRUE(c.send(R"({"jsonrpc":"2.0","id":99,"method":"cell.state"})"
                     "\n"));
  EXPECT_EQ(c.message()["id"], 99);
}

TEST_F(ApiWire, OversizeLineIsRefusedAndTheConnectionClosed) {
  RawConnection c(daemon_->port());
  // Over the limit without a newline: refused as soon as the limit is passed.
  ASSERT_TRUE(c.send(R"({"jsonrpc":"2.0","id":1,"method":"cell.state","params":{"x":")" + std::string(5000, 'a')));
  json r = c.message();
  EXPECT_EQ(r["error"]["code"], code::kLineTooLong);
  EXPECT_EQ(r["error"]["data"]["limit"], 4096);
  EXPECT_TRUE(c.closed_by_peer());
  // The server goes on serving others.
  RawConnection d(daemon_->port());
  ASSERT_TRUE(d.send(R"({"jsonrpc":"2.0","id":2,"method":"cell.state"})"
                     "\n"));
  EXPECT_EQ(d.message()["id"], 2);
}

TEST_F(ApiWire, ClientThatVanishesMidRequestDoesNotHurt) {
  for (int i = 0; i < 20; ++i) {
    RawConnection c(daemon_->port());
    c.send(R"({"jsonrpc":"2.0","id":1,"method":"cell.describe"})"
           "\n{\"jsonrpc\":");
  }
  RawConnection d(daemon_->port());
  ASSERT_TRUE(d.send(R"({"jsonrpc":"2.0","id":3,"method":"cell.state"})"
                     "\n"));
  EXPECT_EQ(d.message()["id"], 3);
}
