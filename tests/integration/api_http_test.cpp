// The HTTP port of the real cellvisord: the dashboard's files, and the JSON-RPC API as a
// WebSocket at /api, over real sockets with an independent client (Boost.Beast).
#include <gtest/gtest.h>

#include <boost/asio/connect.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <cellvisor/server/api/errors.hpp>

#include "api_harness.hpp"

using namespace apitest;
namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
using tcp = asio::ip::tcp;
namespace code = cellvisor::server::api::code;

namespace {

int http_port(const Daemon& d) {
  static const std::regex re("http listening on 127\\.0\\.0\\.1:([0-9]+)");
  for (int i = 0; i < 1000; ++i) {
    std::smatch m;
    const std::string err = d.stderr_text();
    if (std::regex_search(err, m, re)) return std::stoi(m[1]);
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  throw std::runtime_error("cellvisord did not announce its http port:\n" + d.stderr_text());
}

struct Http {
  explicit Http(int port) : port(port) {}

  http::response<http::string_body> request(http::verb verb, const std::string& target,
                                            const std::vector<std::pair<std::string, std::string>>& fields = {}) {
    tcp::socket s(io);
    s.connect({asio::ip::make_address("127.0.0.1"), static_cast<unsigned short>(port)});
    http::request<http::empty_body> req{verb, target, 11};
    req.set(http::field::host, "127.0.0.1:" + std::to_string(port));
    for (const auto& [k, v] : fields) req.set(k, v);
    http::write(s, req);
    beast::flat_buffer b;
    http::response_parser<http::string_body> p;
    p.skip(verb == http::verb::head);
    http::read(s, b, p);
    return p.release();
  }
  http::response<http::string_body> get(const std::string& target) { return request(http::verb::get, target); }

  asio::io_context io;
  int port;
};

class Ws {
 public:
  Ws(int port, const std::string& origin = {}) : ws_(io_) {
    ws_.next_layer().connect({asio::ip::make_address("127.0.0.1"), static_cast<unsigned short>(port)});
    const std::string host = "127.0.0.1:" + std::to_string(port);
    if (!origin.empty())
      ws_.set_option(websocket::stream_base::decorator(
          [origin](websocket::request_type& r) { r.set(http::field::origin, origin); }));
    ws_.handshake(res_, host, "/api");
    ws_.text(true);
  }
  void send(const std::string& text) { ws_.write(asio::buffer(text)); }
  std::string receive() {
    beast::flat_buffer b;
    ws_.read(b);
    return beast::buffers_to_string(b.data());
  }
  // The reply to `id`, keeping notifications that arrive before it.
  json call(int id, const std::string& method, json params = nullptr) {
    send(rpc(id, method, std::move(params)).dump());
    for (;;) {
      json m = json::parse(receive());
      if (m.contains("id") && m["id"] == id) return m;
      notifications.push_back(std::move(m));
    }
  }
  websocket::stream<tcp::socket>& stream() { return ws_; }
  std::vector<json> notifications;

 private:
  asio::io_context io_;
  websocket::stream<tcp::socket> ws_;
  websocket::response_type res_;
};

class ApiHttp : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    daemon_ = new Daemon({"--virtual-time", "--http", "127.0.0.1:0"});
    port_ = http_port(*daemon_);
  }
  static void TearDownTestSuite() {
    delete daemon_;
    daemon_ = nullptr;
  }
  static Daemon* daemon_;
  static int port_;
};
Daemon* ApiHttp::daemon_ = nullptr;
int ApiHttp::port_ = 0;

}  // namespace

TEST_F(ApiHttp, ServesTheDashboard) {
  // What the build put in share/cellvisor/web (the bundle, or the page saying it was not built).
  const fs::path root = fs::path(CELLVISOR_BINARY_DIR) / "share/cellvisor/web";
  Http h(port_);
  auto index = h.get("/");
  ASSERT_EQ(index.result(), http::status::ok);
  EXPECT_EQ(index[http::field::content_type], "text/html; charset=utf-8");
  EXPECT_NE(index.body().find("<title>cellvisor</title>"), std::string::npos);
  EXPECT_EQ(index.body(), slurp(root / "index.html"));
  EXPECT_EQ(index[http::field::server], "cellvisord");
  EXPECT_EQ(index["X-Content-Type-Options"], "nosniff");

  // Every file the page names is served as the build wrote it, with its type.
  static const std::regex ref(R"re((?:src|href)="\./([^"]+)")re");
  int named = 0;
  for (std::sregex_iterator it(index.body().begin(), index.body().end(), ref), end; it != end; ++it) {
    const std::string file = (*it)[1];
    auto res = h.get("/" + file + "?v=2");
    ASSERT_EQ(res.result(), http::status::ok) << file;
    EXPECT_EQ(res.body(), slurp(root / file)) << file;
    const std::string type(res[http::field::content_type]);
    if (file.ends_with(".js")) {
      EXPECT_EQ(type, "text/javascript; charset=utf-8");
    }
    if (file.ends_with(".css")) {
      EXPECT_EQ(type, "text/css; charset=utf-8");
    }
    ++named;
  }
  // A bundle names its script and style sheet.
  if (index.body().find("assets/") != std::string::npos) {
    EXPECT_GE(named, 2);
  }

  auto head = h.request(http::verb::head, "/index.html");
  EXPECT_EQ(head.result(), http::status::ok);
  EXPECT_EQ(head[http::field::content_length], std::to_string(index.body().size()));
}

TEST_F(ApiHttp, ServesNothingOutsideTheWebRoot) {
  Http h(port_);
  for (const char* t : {"/../CMakeLists.txt", "/%2e%2e/CMakeLists.txt", "/.hidden", "/missing.html", "//etc/passwd",
                        "/a/../index.html", "/..", "/index.html/"})
    EXPECT_EQ(h.get(t).result(), http::status::not_found) << t;
  EXPECT_EQ(h.get("/./index.html").result(), http::status::not_found);
}

TEST_F(ApiHttp, RefusesWhatItDoesNotServe) {
  Http h(port_);
  auto post = h.request(http::verb::post, "/");
  EXPECT_EQ(post.result(), http::status::method_not_allowed);
  EXPECT_EQ(post[http::field::allow], "GET, HEAD");
  EXPECT_EQ(h.get("/api").result(), http::status::upgrade_required);
  auto big = h.request(http::verb::get, "/", {{"X-Padding", std::string(20000, 'x')}});
  EXPECT_EQ(big.result(), http::status::request_header_fields_too_large);
  EXPECT_TRUE(daemon_->running());
}

TEST_F(ApiHttp, WebSocketCarriesTheJsonRpcApi) {
  Ws ws(port_);
  json info = ws.call(1, "server.info");
  ASSERT_TRUE(info.contains("result")) << info.dump();
  EXPECT_EQ(info["result"]["server"], "cellvisord");
  EXPECT_EQ(info["result"]["cell"], "api-test");
  EXPECT_EQ(ws.call(2, "cell.state")["error"]["code"], code::kNotAuthenticated);

  // A pretty-printed request spans lines: one message is still one request.
  ws.send(rpc(3, "session.login", {{"token", kObserverToken}}).dump(2));
  json login = json::parse(ws.receive());
  EXPECT_EQ(login["id"], 3);
  EXPECT_EQ(login["result"]["role"], "observer");

  ws.send("{not json");
  json parse_error = json::parse(ws.receive());
  EXPECT_EQ(parse_error["error"]["code"], code::kParseError);
  EXPECT_TRUE(parse_error["id"].is_null());

  ws.send(json::array({rpc(4, "cell.state"), rpc(5, "device.list")}).dump());
  json batch = json::parse(ws.receive());
  ASSERT_TRUE(batch.is_array()) << batch.dump();
  ASSERT_EQ(batch.size(), 2u);
  EXPECT_EQ(batch[0]["result"]["state"], "Idle");
  EXPECT_EQ(batch[1]["result"].size(), 2u);

  EXPECT_EQ(ws.call(6, "cell.command", {{"command", "start"}})["error"]["code"], code::kForbidden);
}

TEST_F(ApiHttp, WebSocketAndTcpSubscribersSeeTheSameRun) {
  Ws ws(port_);
  ASSERT_EQ(ws.call(1, "session.login", {{"token", kOperatorToken}})["result"]["role"], "operator");
  ASSERT_TRUE(ws.call(2, "events.subscribe", json::object()).contains("result"));
  auto tcp_client = daemon_->client(kObserverToken);
  tcp_client.call("events.subscribe", json::object());

  // Reset first if an earlier test left the cell Complete.
  json state = ws.call(3, "cell.state")["result"];
  if (state["state"] == "Complete") ws.call(4, "cell.command", {{"command", "reset"}});
  json started = ws.call(5, "cell.command", {{"command", "start"}});
  ASSERT_TRUE(started.contains("result")) << started.dump();

  std::vector<std::uint64_t> ws_seq, tcp_seq;
  auto collect = [](const json& m, std::vector<std::uint64_t>& seqs) {
    if (m.value("method", "") != "event") return false;
    seqs.push_back(m["params"]["seq"].get<std::uint64_t>());
    return m["params"]["kind"] == "state" && m["params"].value("state", "") == "Complete";
  };
  bool done = false;
  for (const auto& m : ws.notifications) done = done || collect(m, ws_seq);
  while (!done) done = collect(json::parse(ws.receive()), ws_seq);
  for (done = false; !done;) {
    auto n = tcp_client.next_notification(std::chrono::milliseconds(5000));
    ASSERT_TRUE(n.has_value());
    done = collect(*n, tcp_seq);
  }
  ASSERT_GT(ws_seq.size(), 10u);
  for (std::size_t i = 1; i < ws_seq.size(); ++i) ASSERT_EQ(ws_seq[i], ws_seq[i - 1] + 1) << "gap at " << i;
  // The TCP client subscribed a moment later: its sequence is the tail of the WebSocket's.
  ASSERT_FALSE(tcp_seq.empty());
  auto at = std::find(ws_seq.begin(), ws_seq.end(), tcp_seq.front());
  ASSERT_NE(at, ws_seq.end());
  EXPECT_EQ(std::vector<std::uint64_t>(at, ws_seq.end()), tcp_seq);
}

TEST_F(ApiHttp, NumbersOutOfRangeOnTheWebSocketAreParseErrors) {
  Ws ws(port_);
  for (const std::string text : {R"({"jsonrpc":"2.0","id":1e400,"method":"server.info"})",
                                 R"({"jsonrpc":"2.0","id":1,"method":"server.info","params":{"x":-1e999}})",
                                 R"({"jsonrpc":"2.0","id":1,"method":"server.info","params":{"a":[0,1e400]}})",
                                 R"([{"jsonrpc":"2.0","id":1,"method":"server.info","params":{"a":{"b":[1e400]}}}])"}) {
    ws.send(text);
    json r = json::parse(ws.receive());
    EXPECT_EQ(r["error"]["code"], code::kParseError) << text << " -> " << r.dump();
    EXPECT_TRUE(r["id"].is_null());
  }
  // A numeric id comes back as it was written, here too.
  ws.send(R"({"jsonrpc":"2.0","id":123456789012345678901234567890,"method":"server.info"})");
  EXPECT_TRUE(ws.receive().starts_with(R"({"jsonrpc":"2.0","id":123456789012345678901234567890,"result")"));
  EXPECT_EQ(ws.call(2, "server.info")["result"]["server"], "cellvisord");
  EXPECT_TRUE(daemon_->running());
  Ws again(port_);
  EXPECT_EQ(again.call(3, "server.info")["id"], 3);
}

TEST_F(ApiHttp, WebSocketFromAForeignPageIsRefused) {
  try {
    Ws ws(port_, "http://evil.example");
    FAIL() << "handshake from a foreign origin succeeded";
  } catch (const boost::system::system_error& e) {
    EXPECT_EQ(e.code(), websocket::error::upgrade_declined) << e.what();
  }
  Ws same(port_, "http://127.0.0.1:" + std::to_string(port_));
  EXPECT_EQ(same.call(1, "server.info")["result"]["server"], "cellvisord");
  EXPECT_NE(daemon_->stderr_text().find("origin http://evil.example refused"), std::string::npos);
}

TEST(ApiHttpLimits, AnOversizeMessageClosesTheWebSocket) {
  Daemon d({"--virtual-time", "--http", "127.0.0.1:0", "--max-line-bytes", "1000"});
  Ws ws(http_port(d));
  EXPECT_EQ(ws.call(1, "server.info")["result"]["limits"]["max_line_bytes"], 1000);
  // A message of exactly the limit is still a request.
  std::string at_limit = rpc(3, "server.info").dump();
  at_limit.resize(1000, ' ');
  ws.send(at_limit);
  EXPECT_EQ(json::parse(ws.receive())["id"], 3);
  // So is one sent in fragments.
  const std::string fragmented = rpc(4, "server.info").dump();
  ws.stream().write_some(false, asio::buffer(fragmented.substr(0, 10)));
  ws.stream().write_some(true, asio::buffer(fragmented.substr(10)));
  EXPECT_EQ(json::parse(ws.receive())["id"], 4);
  ws.send(rpc(2, "session.login", {{"token", std::string(2000, 'x')}}).dump());
  boost::system::error_code ec;
  beast::flat_buffer b;
  ws.stream().read(b, ec);
  EXPECT_EQ(ec, websocket::error::closed);
  EXPECT_EQ(ws.stream().reason().code, websocket::close_code::too_big);
  EXPECT_TRUE(d.running());
  EXPECT_NE(d.stderr_text().find("WebSocket message over 1000 bytes"), std::string::npos) << d.stderr_text();
  Ws again(http_port(d));
  EXPECT_EQ(again.call(1, "server.info")["result"]["server"], "cellvisord");
}

TEST(ApiHttpLimits, HttpWithTlsIsRefusedAtStart) {
  auto dir = fs::temp_directory_path() / ("cellvisor-api-http-tls-" + std::to_string(::getpid()));
  fs::create_directories(dir);
  ASSERT_TRUE(make_test_certificate(dir));
  Daemon d({"--virtual-time", "--http", "127.0.0.1:0", "--tls-cert", (dir / "cert.pem").string(), "--tls-key",
            (dir / "key.pem").string()},
           true, false);
  auto code = d.wait_exit(std::chrono::seconds(10));
  ASSERT_TRUE(code.has_value());
  EXPECT_EQ(*code, 3);
  EXPECT_NE(d.stderr_text().find("--http serves plain HTTP only"), std::string::npos) << d.stderr_text();
  fs::remove_all(dir);
}
