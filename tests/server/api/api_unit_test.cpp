// The API's pieces that need no network: tokens, addresses, reply text, nesting, filters.
#include <gtest/gtest.h>

#include <cellvisor/server/api/endpoint.hpp>
#include <cellvisor/server/api/tokens.hpp>

#include <cellvisor/files.hpp>

#include "dispatcher.hpp"
#include "request_json.hpp"

using namespace cellvisor::server::api;
using cellvisor::Json;
using cellvisor::json_nesting_depth;

TEST(ApiTokens, Sha256MatchesTheStandardVector) {
  EXPECT_EQ(sha256_hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  EXPECT_EQ(sha256_hex(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
}

TEST(ApiTokens, FileGrantsRolesByDigest) {
  const std::string text = "# tokens\n\nobserver " + sha256_hex("o") + " wall screen\n  admin " +
                           sha256_hex("a").substr(0, 10) + sha256_hex("a").substr(10) + "\nOPERATOR " +
                           sha256_hex("p") + "\n";
  TokenStore t = TokenStore::parse(text, "tokens.txt");
  EXPECT_EQ(t.size(), 3u);
  ASSERT_TRUE(t.find("o"));
  EXPECT_EQ(t.find("o")->role, Role::Observer);
  EXPECT_EQ(t.find("o")->label, "wall screen");
  EXPECT_EQ(t.find("p")->role, Role::Operator);
  EXPECT_EQ(t.find("p")->label, "OPERATOR@line5");
  EXPECT_EQ(t.find("a")->role, Role::Admin);
  EXPECT_FALSE(t.find("x"));
  EXPECT_FALSE(t.find(""));
  // Presenting the digest itself is not presenting the token.
  EXPECT_FALSE(t.find(sha256_hex("o")));
}

TEST(ApiTokens, BadLinesNameFileAndLine) {
  try {
    TokenStore::parse("observer " + sha256_hex("o") + "\nwizard " + sha256_hex("w") + "\n", "t.txt");
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_STREQ(e.what(), "t.txt:2: unknown role \"wizard\" (observer, operator or admin)");
  }
  EXPECT_THROW(TokenStore::parse("admin secret-in-clear\n", "t.txt"), std::runtime_error);
  EXPECT_THROW(TokenStore::parse("admin\n", "t.txt"), std::runtime_error);
}

TEST(ApiEndpoint, HostPortForms) {
  auto a = parse_host_port("127.0.0.1:7450");
  EXPECT_EQ(a.host, "127.0.0.1");
  EXPECT_EQ(a.port, 7450);
  auto b = parse_host_port("[::1]:80");
  EXPECT_EQ(b.host, "::1");
  EXPECT_EQ(b.port, 80);
  EXPECT_EQ(b.to_string(), "[::1]:80");
  EXPECT_EQ(parse_host_port("localhost").port, 7450);
  EXPECT_EQ(parse_host_port("h:0").port, 0);
  EXPECT_THROW(parse_host_port("::1:80"), std::invalid_argument);
  EXPECT_THROW(parse_host_port("h:70000"), std::invalid_argument);
  EXPECT_THROW(parse_host_port("h:x"), std::invalid_argument);
  EXPECT_THROW(parse_host_port(":80"), std::invalid_argument);
  EXPECT_THROW(parse_host_port("[::1"), std::invalid_argument);
}

TEST(ApiReply, TextIsJsonRpc) {
  EXPECT_EQ(reply_text(7, Result::success({{"a", 1}})), R"({"jsonrpc":"2.0","id":7,"result":{"a":1}})");
  EXPECT_EQ(reply_text(nullptr, Result::failure(-32700, "parse error")),
            R"({"jsonrpc":"2.0","id":null,"error":{"code":-32700,"message":"parse error"}})");
  // Invalid UTF-8 in a message is replaced, never thrown.
  const std::string r = reply_text("x", Result::failure(-1, "bad \xff byte", {{"k", "\xfe"}}));
  EXPECT_TRUE(Json::accept(r));
}

TEST(ApiReply, NestingDepthIgnoresStrings) {
  EXPECT_EQ(json_nesting_depth(R"({"a":[1,{"b":2}]})", 64), 3u);
  EXPECT_EQ(json_nesting_depth(R"({"a":"[[[[[[\"[[["})", 64), 1u);
  EXPECT_GT(json_nesting_depth(std::string(10000, '['), 64), 64u);
}

TEST(ApiFilter, KindsDevicesTransitions) {
  cellvisor::server::Event step{1, {}, "step.start", {{"device", "robot"}, {"transition", "load"}}};
  cellvisor::server::Event state{2, {}, "state", {{"state", "Idle"}}};
  EventFilter all;
  EXPECT_TRUE(all.matches(step));
  EXPECT_TRUE(all.matches(state));
  EventFilter steps;
  steps.kinds = {"step"};
  EXPECT_TRUE(steps.matches(step));
  EXPECT_FALSE(steps.matches(state));
  EventFilter st;
  st.kinds = {"st"};  // a prefix only counts up to a dot
  EXPECT_FALSE(st.matches(step));
  EXPECT_FALSE(st.matches(state));
  EventFilter press;
  press.devices = {"press"};
  EXPECT_FALSE(press.matches(step));
  EventFilter robot_load;
  robot_load.devices = {"robot"};
  robot_load.transitions = {"load"};
  EXPECT_TRUE(robot_load.matches(step));
  EXPECT_FALSE(robot_load.matches(state));
}

TEST(ApiReply, RawNumericIdsAreTheClientsText) {
  using V = std::vector<std::string>;
  EXPECT_EQ(raw_numeric_ids(R"({"jsonrpc":"2.0","id":123456789012345678901234567890,"method":"m"})"),
            V{"123456789012345678901234567890"});
  EXPECT_EQ(raw_numeric_ids(R"( { "id" : -0 , "method":"m"} )"), V{"-0"});
  EXPECT_EQ(raw_numeric_ids(R"({"method":"m","params":{"id":5},"id":1.50})"), V{"1.50"});
  EXPECT_EQ(raw_numeric_ids(R"({"id":"7","method":"m"})"), V{""});
  EXPECT_EQ(raw_numeric_ids(R"({"id":null})"), V{""});
  EXPECT_EQ(raw_numeric_ids(R"({"id":1,"id":"x"})"), V{""});  // the last one counts, as for the parser
  EXPECT_EQ(raw_numeric_ids(R"({"id":"x","id":2E3})"), V{"2E3"});
  EXPECT_EQ(raw_numeric_ids(R"({"\u0069d":4})"), V{"4"});
  EXPECT_EQ(raw_numeric_ids(R"({"i\"d":4,"x":"\"id\":9"})"), V{""});
  EXPECT_EQ(raw_numeric_ids("\xEF\xBB\xBF{\"id\":3}"), V{"3"});
  EXPECT_EQ(raw_numeric_ids(R"([{"id":1},42,{"x":[{"id":9}]},{"id":18446744073709551616},[]])"),
            (V{"1", "", "", "18446744073709551616", ""}));
  EXPECT_EQ(raw_numeric_ids("[]"), V{});
  EXPECT_EQ(raw_numeric_ids("7"), V{});
}

TEST(ApiReply, ReplyWithIdTextKeepsTheIdAsGiven) {
  EXPECT_EQ(reply_with_id_text("1.50", Result::success(true)), R"({"jsonrpc":"2.0","id":1.50,"result":true})");
  EXPECT_EQ(reply_text(nullptr, Result::failure(-32700, "parse error")),
            R"({"jsonrpc":"2.0","id":null,"error":{"code":-32700,"message":"parse error"}})");
}

// The request reader gives what nlohmann-json's parser gives, types included (dump() tells an
// unsigned 1 from a signed one or from 1.0), and for a line that is not JSON its exception.
TEST(ApiRequest, TheFastReaderReadsAsTheJsonLibraryDoes) {
  const char* same[] = {
      R"({"jsonrpc":"2.0","id":1,"method":"cell.state"})",
      R"({"jsonrpc":"2.0","id":-7,"method":"m","params":{"a":[1,-2,3.5,1e2,-0,0.0,-0.0,true,null]}})",
      R"({"id":18446744073709551615,"big":18446744073709551616,"neg":-9223372036854775809})",
      R"({"a":1,"a":2,"b":{"c":"x\u0000y\ud83d\ude00\n"}})",
      "\xef\xbb\xbf{\"bom\":1}",
      R"(  [ {"x" : "\u00e9t\u00e9"} , "\/" ] )",
      "\"caf\xc3\xa9\"",
      R"(12345678901234567890123)",
      R"(1.7976931348623157e308)",
  };
  for (const char* text : same) {
    EXPECT_EQ(parse_request(text).dump(), Json::parse(text).dump()) << text;
  }
  const char* refused[] = {
      R"({"a":1,})",   R"({} x)", R"("\ud800")",    "\"\x01\"", "\"\xff\"", R"(1e400)",
      R"([1,])",       R"(tru)",  R"({"a" 1})",     R"(01)",       "",       R"({"a":"b)",
  };
  for (const char* text : refused) {
    std::string ours, theirs;
    try {
      const Json unused = parse_request(text);
      ADD_FAILURE() << text << " read as " << unused.dump();
    } catch (const Json::exception& e) {
      ours = e.what();
    }
    try {
      const Json unused = Json::parse(text);
      ADD_FAILURE() << text << " parsed as " << unused.dump();
    } catch (const Json::exception& e) {
      theirs = e.what();
    }
    EXPECT_FALSE(theirs.empty()) << text;
    EXPECT_EQ(ours, theirs) << text;
  }
}

namespace {

// The members read_request gives a line straight away, if it does (none for a line it gives
// as a document or refuses).
std::optional<RequestMembers> members_read_directly(std::string_view line) {
  try {
    auto read = read_request(line);
    if (auto* members = std::get_if<RequestMembers>(&read)) return std::move(*members);
  } catch (const Json::exception&) {
  }
  return std::nullopt;
}

}  // namespace

// A request object read straight into its members has the members its document has: values
// (types included), a repeated member's last value, and the first other member in key order.
TEST(ApiRequest, ARequestObjectsMembersAreItsDocumentsMembers) {
  const char* lines[] = {
      R"({"jsonrpc":"2.0","id":1,"method":"cell.state"})",
      R"({"method":"m","id":"a","jsonrpc":"2.0","params":{"x":[1,-1,1.5,null]}})",
      R"({"id":1,"id":{"a":2},"jsonrpc":1,"method":["x"],"zeta":0,"beta":1})",
      R"({"params":[1,2]})",
      R"({})",
  };
  auto text = [](const std::optional<Json>& j) { return j ? j->dump() : std::string("(none)"); };
  for (const char* line : lines) {
    const auto direct = members_read_directly(line);
    ASSERT_TRUE(direct.has_value()) << line;
    const RequestMembers from_doc = request_members(Json::parse(line));
    EXPECT_TRUE(direct->object) << line;
    EXPECT_EQ(text(direct->id), text(from_doc.id)) << line;
    EXPECT_EQ(text(direct->jsonrpc), text(from_doc.jsonrpc)) << line;
    EXPECT_EQ(text(direct->method), text(from_doc.method)) << line;
    EXPECT_EQ(text(direct->params), text(from_doc.params)) << line;
    EXPECT_EQ(direct->unknown, from_doc.unknown) << line;
  }
  EXPECT_EQ(members_read_directly(R"({"id":1,"id":{"a":2}})")->id->dump(), R"({"a":2})");
  EXPECT_EQ(members_read_directly(R"({"zeta":0,"beta":1})")->unknown, "beta");
  // Anything but one object is left to the document reader.
  for (const char* line : {"[{}]", "5", "\"x\"", "{\"a\":1e400}", "{\"a\":", "{} x"})
    EXPECT_FALSE(members_read_directly(line).has_value()) << line;
  EXPECT_FALSE(request_members(Json::parse("[1]")).object);
  // The dispatcher's one read: the members of one object, else the document, else the error.
  EXPECT_TRUE(std::holds_alternative<RequestMembers>(read_request(lines[0])));
  const auto batch = read_request(R"([{"id":1},2])");
  ASSERT_TRUE(std::holds_alternative<Json>(batch));
  EXPECT_EQ(std::get<Json>(batch).dump(), Json::parse(R"([{"id":1},2])").dump());
  EXPECT_EQ(std::get<Json>(read_request(R"({"a":18446744073709551616})")).dump(),
            Json::parse(R"({"a":18446744073709551616})").dump());
  EXPECT_THROW(read_request(R"({"a":)"), Json::parse_error);
}
