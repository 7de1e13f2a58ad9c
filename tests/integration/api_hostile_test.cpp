// Hostile and careless input on the TCP port of the real cellvisord: numbers out of range,
// ids that a double cannot hold, replies in request order.
#include <gtest/gtest.h>

#include <cellvisor/server/api/errors.hpp>

#include "api_harness.hpp"

using namespace apitest;
namespace code = cellvisor::server::api::code;

namespace {

// The requests that ended cellvisord with out_of_range.406 before login, and their kin.
const std::vector<std::string> kOverflowingLines = {
    R"({"jsonrpc":"2.0","id":1e400,"method":"server.info"})",
    R"({"jsonrpc":"2.0","id":-1e999,"method":"server.info"})",
    R"({"jsonrpc":"2.0","id":1,"method":"server.info","params":{"x":1e400}})",
    R"({"jsonrpc":"2.0","id":1,"method":"session.login","params":{"token":"t","n":-1e999}})",
    R"({"jsonrpc":"2.0","id":1,"method":"server.info","params":{"a":[1,2,1e400]}})",
    R"({"jsonrpc":"2.0","id":1,"method":"server.info","params":{"a":{"b":[{"c":-1e999}]}}})",
    R"([{"jsonrpc":"2.0","id":1,"method":"server.info"},{"jsonrpc":"2.0","id":2e400,"method":"server.info"}])",
    R"(1e400)",
    R"({"jsonrpc":"2.0","id":1,"method":"server.info","params":{"x":123456789e999999999999}})",
};

int error_code(const json& reply) {
  return reply.at("error").at("code").get<int>();
}

}  // namespace

TEST(ApiHostile, NumbersOutOfRangeAreParseErrorsAndTheDaemonGoesOn) {
  Daemon d;
  RawConnection c(d.port());
  for (const auto& line : kOverflowingLines) {
    ASSERT_TRUE(c.send(line + "\n")) << line;
    json r = c.message();
    EXPECT_EQ(error_code(r), code::kParseError) << line << " -> " << r.dump();
    EXPECT_TRUE(r["id"].is_null()) << r.dump();
    EXPECT_NE(r["error"]["message"].get<std::string>().find("parse error"), std::string::npos)
        << r.dump();
  }
  // The same connection and the daemon still answer.
  ASSERT_TRUE(c.send(rpc(7, "server.info").dump() + "\n"));
  json r = c.message();
  EXPECT_EQ(r["id"], 7);
  EXPECT_EQ(r["result"]["server"], "cellvisord");
  EXPECT_TRUE(d.running());
  auto op = d.client(kOperatorToken);
  EXPECT_EQ(op.call("cell.state")["state"], "Idle");
}

TEST(ApiHostile, IntegersTheHandlersCannotHoldAreInvalidParams) {
  const fs::path journal =
      fs::temp_directory_path() / ("cellvisor-hostile-" + std::to_string(::getpid()) + ".db");
  Daemon j({"--virtual-time", "--journal", journal.string()});
  RawConnection c(j.port());
  c.send(rpc(1, "session.login", {{"token", kObserverToken}}).dump() + "\n");
  ASSERT_TRUE(c.message().contains("result"));
  const std::vector<std::pair<std::string, std::string>> cases = {
      {R"({"since":1e300})", "/params/since"},
      {R"({"since":6.0})", "/params/since"},
      {R"({"until":18446744073709551615})", "/params/until"},
      {R"({"run":9223372036854775808})", "/params/run"},
      {R"({"run":123456789012345678901234567890})", "/params/run"},
      {R"({"limit":1e19})", "/params/limit"},
      {R"({"from_time":1e300})", "/params/from_time"},
      {R"({"to_time":1.7976931348623157e308})", "/params/to_time"},
  };
  int id = 2;
  for (const auto& [params, pointer] : cases) {
    c.send(R"({"jsonrpc":"2.0","id":)" + std::to_string(id) +
           R"(,"method":"journal.query","params":)" + params + "}\n");
    json r = c.message();
    EXPECT_EQ(r["id"], id) << params;
    ASSERT_TRUE(r.contains("error")) << params << " -> " << r.dump();
    EXPECT_EQ(error_code(r), code::kInvalidParams) << params << " -> " << r.dump();
    EXPECT_EQ(r["error"]["data"]["pointer"], pointer) << params << " -> " << r.dump();
    ++id;
  }
  c.send(rpc(id, "journal.query", {{"since", 0}, {"limit", 1}}).dump() + "\n");
  json r = c.message();
  EXPECT_TRUE(r.contains("result")) << r.dump();
  EXPECT_TRUE(j.running());
  std::error_code ec;
  fs::remove(journal, ec);
}

TEST(ApiHostile, NumericIdsComeBackExactlyAsSent) {
  Daemon d;
  RawConnection c(d.port());
  const std::vector<std::string> ids = {"123456789012345678901234567890",
                                        "18446744073709551616",
                                        "18446744073709551615",
                                        "-9223372036854775809",
                                        "-123456789012345678901234567890",
                                        "-0",
                                        "1.50",
                                        "1E2",
                                        "0.1e-3",
                                        "7"};
  for (const auto& id : ids) {
    // A result, an error from the method, and an invalid request all echo it.
    c.send(R"({"jsonrpc":"2.0","id":)" + id + R"(,"method":"server.info"})" + "\n");
    auto line = c.line();
    ASSERT_TRUE(line) << id;
    EXPECT_TRUE(line->starts_with(R"({"jsonrpc":"2.0","id":)" + id + R"(,"result":)"))
        << id << " -> " << *line;
    c.send(R"({"id" : )" + id + R"( ,"jsonrpc":"2.0","method":"cell.state"})" + "\n");
    line = c.line();
    ASSERT_TRUE(line) << id;
    EXPECT_TRUE(line->starts_with(R"({"jsonrpc":"2.0","id":)" + id + R"(,"error":{"code":-32001)"))
        << *line;
    c.send(R"({"jsonrpc":"1.0","id":)" + id + R"(,"method":"server.info"})" + "\n");
    line = c.line();
    ASSERT_TRUE(line) << id;
    EXPECT_TRUE(line->starts_with(R"({"jsonrpc":"2.0","id":)" + id + R"(,"error":{"code":-32600)"))
        << *line;
  }
  // In a batch, each reply carries its own request's id; a repeated member counts as the
  // parser takes it (the last), and an escaped key is still "id".
  c.send(
      R"([{"jsonrpc":"2.0","id":1.50,"method":"server.info"},{"jsonrpc":"2.0","method":"server.info"},)"
      R"({"jsonrpc":"2.0","id":"x","method":"nope"},{"jsonrpc":"2.0","id":3,"id":-0,"method":"server.info"},)"
      R"({"jsonrpc":"2.0","\u0069d":2e0,"method":"server.info"}])"
      "\n");
  auto line = c.line();
  ASSERT_TRUE(line);
  EXPECT_NE(line->find(R"({"jsonrpc":"2.0","id":1.50,"result":)"), std::string::npos) << *line;
  EXPECT_NE(line->find(R"({"jsonrpc":"2.0","id":"x","error":)"), std::string::npos) << *line;
  EXPECT_NE(line->find(R"({"jsonrpc":"2.0","id":-0,"result":)"), std::string::npos) << *line;
  EXPECT_NE(line->find(R"({"jsonrpc":"2.0","id":2e0,"result":)"), std::string::npos) << *line;
  EXPECT_EQ(json::parse(*line).size(), 4u);
}

TEST(ApiHostile, RepliesKeepRequestOrderEvenBehindAReload) {
  Daemon d;
  RawConnection c(d.port());
  c.send(rpc(1, "session.login", {{"token", kAdminToken}}).dump() + "\n");
  ASSERT_TRUE(c.message().contains("result"));
  // All in one packet: the reload is checked on a thread of its own and answers later; the
  // second reload is refused at once (-32031) but must not overtake the first one's reply, nor
  // may the cheap requests after it.
  std::string packet;
  packet += rpc(2, "cell.reload").dump() + "\n";
  packet += rpc(3, "cell.reload").dump() + "\n";
  packet += rpc(4, "cell.state").dump() + "\n";
  packet += R"({"jsonrpc":"2.0","method":"cell.state"})"
            "\n";  // a notification: no reply
  packet += "{oops\n";
  packet += R"([{"jsonrpc":"2.0","id":6,"method":"server.info"}])"
            "\n";
  packet += rpc(7, "cell.describe").dump() + "\n";
  ASSERT_TRUE(c.send(packet));
  std::vector<json> replies;
  for (int i = 0; i < 6; ++i) replies.push_back(c.message(std::chrono::seconds(20)));
  EXPECT_EQ(replies[0]["id"], 2);
  EXPECT_TRUE(replies[0].contains("result")) << replies[0].dump();
  EXPECT_EQ(replies[1]["id"], 3);
  EXPECT_EQ(error_code(replies[1]), code::kReloadInProgress) << replies[1].dump();
  EXPECT_EQ(replies[2]["id"], 4);
  EXPECT_TRUE(replies[3]["id"].is_null());
  EXPECT_EQ(error_code(replies[3]), code::kParseError);
  ASSERT_TRUE(replies[4].is_array()) << replies[4].dump();
  EXPECT_EQ(replies[4][0]["id"], 6);
  // Carried out at once, answered in turn: the describe saw the cell before the reload.
  EXPECT_EQ(replies[5]["id"], 7);
  EXPECT_EQ(replies[5]["result"]["generation"], 1);
  c.send(rpc(8, "cell.describe").dump() + "\n");
  EXPECT_EQ(c.message()["result"]["generation"], 2);
}

TEST(ApiHostile, DeviceExecuteIsTheOneReplyThatMayComeLater) {
  // Real time, so the step takes its time (the press forms in 30 to 50 ms).
  Daemon d(std::vector<std::string>{});
  RawConnection c(d.port());
  c.send(rpc(1, "session.login", {{"token", kOperatorToken}}).dump() + "\n");
  ASSERT_TRUE(c.message().contains("result"));
  c.send(rpc(2, "cell.command", {{"mode", "manual"}}).dump() + "\n");
  ASSERT_TRUE(c.message().contains("result"));
  c.send(rpc(3, "device.execute",
             {{"device", "press"}, {"instruction", "form"}, {"args", {{"force_kN", 12}}}})
             .dump() +
         "\n" + rpc(4, "cell.state").dump() + "\n");
  json first = c.message(), second = c.message(std::chrono::seconds(20));
  EXPECT_EQ(first["id"], 4) << first.dump();
  EXPECT_EQ(second["id"], 3) << second.dump();
  EXPECT_TRUE(second.contains("result")) << second.dump();
}
