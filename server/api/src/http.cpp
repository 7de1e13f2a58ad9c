// The HTTP port: the dashboard's static files, and GET /api upgraded to a WebSocket that
// carries the same JSON-RPC 2.0 messages as the TCP port, one per text message.
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <fstream>
#include <sstream>

#include "connection.hpp"

namespace cellvisor::server::api {

namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;

namespace {

constexpr std::size_t kMaxHeaderBytes = 16 * 1024;
constexpr std::size_t kMaxFileBytes = 16 << 20;
constexpr auto kRequestTimeout = std::chrono::seconds(15);
constexpr const char* kServerName = "cellvisord";

const char* content_type(const std::filesystem::path& p) {
  const std::string ext = p.extension().string();
  if (ext == ".html") return "text/html; charset=utf-8";
  if (ext == ".js" || ext == ".mjs") return "text/javascript; charset=utf-8";
  if (ext == ".css") return "text/css; charset=utf-8";
  if (ext == ".json") return "application/json";
  if (ext == ".svg") return "image/svg+xml";
  if (ext == ".png") return "image/png";
  if (ext == ".ico") return "image/x-icon";
  if (ext == ".txt") return "text/plain; charset=utf-8";
  return "application/octet-stream";
}

// The file a request target names below the web root, or nothing: only plain relative names
// ("/", "/app.js", "/img/robot.svg"); no "..", no percent escapes, no hidden files.
std::optional<std::filesystem::path> file_for(const std::filesystem::path& root, std::string_view target) {
  if (auto q = target.find_first_of("?#"); q != std::string_view::npos) target = target.substr(0, q);
  if (target.empty() || target.front() != '/') return std::nullopt;
  if (target == "/") target = "/index.html";
  if (target.find_first_of("%\\\0", 0, 3) != std::string_view::npos) return std::nullopt;
  std::filesystem::path rel;
  std::size_t i = 1;
  while (i <= target.size()) {
    std::size_t j = target.find('/', i);
    if (j == std::string_view::npos) j = target.size();
    const std::string_view seg = target.substr(i, j - i);
    if (seg.empty() || seg.front() == '.') return std::nullopt;
    rel /= std::string(seg);
    i = j + 1;
  }
  return root / rel;
}

}  // namespace

// A WebSocket client of the JSON-RPC API. ConnectionBase reads a byte stream of lines and
// writes lines; here each text message becomes one line and each line one message.
class WsConnection final : public ConnectionBase {
 public:
  WsConnection(ApiServer::Impl& server, beast::tcp_stream stream, http::request<http::empty_body> req,
               std::string peer_name, std::string address)
      : ConnectionBase(server, stream.get_executor(), std::move(peer_name), std::move(address)),
        ws_(std::move(stream)),
        req_(std::move(req)),
        max_message_(server.options.max_line_bytes) {}

 protected:
  void transport_start(std::function<void(const error_code&)> done) override {
    beast::get_lowest_layer(ws_).expires_never();  // the WebSocket's own timeouts and the idle timer rule now
    websocket::stream_base::timeout t{};
    t.handshake_timeout = std::chrono::seconds(10);
    t.idle_timeout = websocket::stream_base::none();
    t.keep_alive_pings = false;
    ws_.set_option(t);
    ws_.set_option(websocket::stream_base::decorator(
        [](websocket::response_type& res) { res.set(http::field::server, kServerName); }));
    // Messages are read a piece at a time and measured here, not by Beast's read_message_max:
    // on that limit Beast tears the socket down with the rest of the message still unread, so
    // the client sees a reset instead of the 1009 close frame.
    ws_.read_message_max(0);
    ws_.text(true);
    ws_.async_accept(req_, [done = std::move(done)](const error_code& ec) { done(ec); });
  }

  void transport_read(asio::mutable_buffer b, Done done) override {
    if (pos_ < message_.size()) {
      // Complete later, never inside the caller: its handler reads again.
      asio::post(ws_.get_executor(), [this, b, done = std::move(done)] { deliver(b, done); });
      return;
    }
    read_piece(b, std::move(done));
  }
  void transport_write(const std::vector<asio::const_buffer>& b, Done done) override {
    out_ = b;
    next_ = 0;
    written_ = 0;
    write_next(std::move(done));
  }

  void transport_close() override {
    error_code ec;
    auto& s = beast::get_lowest_layer(ws_).socket();
    s.shutdown(tcp::socket::shutdown_both, ec);
    s.close(ec);
  }

 private:
  void deliver(asio::mutable_buffer b, const Done& done) {
    const std::size_t n = asio::buffer_copy(b, asio::buffer(message_.data() + pos_, message_.size() - pos_));
    pos_ += n;
    done({}, n);
  }

  void read_piece(asio::mutable_buffer b, Done done) {
    const std::size_t room = max_message_ + 1 - buffer_.size();
    ws_.async_read_some(buffer_, std::min<std::size_t>(room, 64 * 1024),
                        [this, b, done = std::move(done)](const error_code& ec, std::size_t) mutable {
                          if (ec) {
                            // A closing handshake from the client is its end of input, like a
                            // TCP half-close.
                            done(ec == websocket::error::closed ? error_code(asio::error::eof) : ec, 0);
                            return;
                          }
                          if (buffer_.size() > max_message_) return refuse_too_big(std::move(done));
                          if (!ws_.is_message_done()) return read_piece(b, std::move(done));
                          message_ = beast::buffers_to_string(buffer_.data());
                          buffer_.consume(buffer_.size());
                          // Outside strings JSON may hold line breaks as white space, and inside
                          // strings it may not hold them raw, so blanking them keeps a message one
                          // request line.
                          for (char& c : message_)
                            if (c == '\n' || c == '\r') c = ' ';
                          message_.push_back('\n');
                          pos_ = 0;
                          deliver(b, done);
                        });
  }

  // The closing handshake with 1009 (message too big): the rest of the message and the
  // client's close frame are read and dropped, so the client sees a clean close.
  void refuse_too_big(Done done) {
    spdlog::warn("api: {}: WebSocket message over {} bytes; closing", peer, max_message_);
    buffer_.consume(buffer_.size());
    ws_.async_close(websocket::close_reason(websocket::close_code::too_big, "message too big"),
                    [done = std::move(done)](const error_code&) { done(websocket::error::message_too_big, 0); });
  }

  // Every buffer is one line ending in '\n' and goes out as one message without it.
  void write_next(Done done) {
    if (next_ == out_.size()) {
      done({}, written_);
      return;
    }
    const auto& line = out_[next_];
    const std::size_t len = line.size() > 0 ? line.size() - 1 : 0;
    ws_.async_write(asio::buffer(line.data(), len),
                    [this, done = std::move(done), total = line.size()](const error_code& ec, std::size_t) mutable {
                      if (ec) {
                        done(ec, written_);
                        return;
                      }
                      written_ += total;
                      ++next_;
                      write_next(std::move(done));
                    });
  }

  websocket::stream<beast::tcp_stream> ws_;
  http::request<http::empty_body> req_;
  std::size_t max_message_;
  beast::flat_buffer buffer_;
  std::string message_;
  std::size_t pos_ = 0;
  std::vector<asio::const_buffer> out_;
  std::size_t next_ = 0, written_ = 0;
};

// One HTTP connection until it closes or becomes a WebSocket.
class HttpSession : public std::enable_shared_from_this<HttpSession> {
 public:
  HttpSession(ApiServer::Impl& server, tcp::socket socket, std::string peer_name, std::string address)
      : server_(&server), stream_(std::move(socket)), peer_(std::move(peer_name)), address_(std::move(address)) {
    ++server.http_per_address[address_];
  }
  ~HttpSession() { leave(); }
  const std::string& address() const { return address_; }

  void start() { read(); }

  void detach() {
    leave();
    server_ = nullptr;
    error_code ec;
    stream_.socket().shutdown(tcp::socket::shutdown_both, ec);
    stream_.socket().close(ec);
  }

 private:
  void read() {
    parser_.emplace();
    parser_->header_limit(kMaxHeaderBytes);
    parser_->body_limit(0);
    // A request's head must come within the line deadline, as a request line must.
    const auto line = server_->options.line_timeout;
    if (line.count() > 0) stream_.expires_after(std::min<std::chrono::steady_clock::duration>(line, kRequestTimeout));
    else stream_.expires_after(kRequestTimeout);
    http::async_read(stream_, buffer_, *parser_,
                     [self = shared_from_this()](const error_code& ec, std::size_t) { self->on_read(ec); });
  }

  void on_read(const error_code& ec) {
    if (!server_) return;
    if (ec == http::error::header_limit) return refuse(http::status::request_header_fields_too_large, "header too large");
    if (ec == http::error::body_limit || ec == http::error::unexpected_body)
      return refuse(http::status::payload_too_large, "no request body is accepted here");
    if (ec == http::error::bad_method || ec == http::error::bad_target || ec == http::error::bad_version ||
        ec == http::error::bad_field || ec == http::error::bad_value || ec == http::error::bad_line_ending ||
        ec == http::error::bad_chunk || ec == http::error::bad_obs_fold)
      return refuse(http::status::bad_request, "malformed request: " + ec.message());
    if (ec) return finish();  // end of stream, timeout, reset
    http::request<http::empty_body> req = parser_->release();
    const bool api = req.target() == "/api" || req.target().starts_with("/api?");
    if (api && websocket::is_upgrade(req)) return upgrade(std::move(req));
    if (api) return respond(req, text_response(req, http::status::upgrade_required, "GET /api is a WebSocket: ask to upgrade\n"));
    if (req.method() != http::verb::get && req.method() != http::verb::head) {
      auto res = text_response(req, http::status::method_not_allowed, "only GET and HEAD\n");
      res.set(http::field::allow, "GET, HEAD");
      return respond(req, std::move(res));
    }
    respond(req, file_response(req));
  }

  // A browser sends Origin; a page from another site must not reach the API through this
  // user's loopback, so the origin must be this very host. Programs send no Origin.
  bool origin_allowed(const http::request<http::empty_body>& req) const {
    const std::string origin(req[http::field::origin]);
    if (origin.empty()) return true;
    const std::string host(req[http::field::host]);
    return !host.empty() && (origin == "http://" + host || origin == "https://" + host);
  }

  void upgrade(http::request<http::empty_body> req) {
    if (!origin_allowed(req)) {
      spdlog::warn("api: {}: WebSocket from origin {} refused", peer_, std::string(req[http::field::origin]));
      return respond(req, text_response(req, http::status::forbidden, "origin not allowed\n"), true);
    }
    ApiServer::Impl& server = *server_;
    leave();
    auto self = shared_from_this();  // alive until this function returns
    server.http_sessions.erase(self);
    server_ = nullptr;
    server.admit(
        std::make_shared<WsConnection>(server, std::move(stream_), std::move(req), peer_ + " (ws)", address_));
  }

  http::response<http::string_body> text_response(const http::request<http::empty_body>& req, http::status s,
                                                  std::string body) const {
    http::response<http::string_body> res{s, req.version()};
    res.set(http::field::content_type, "text/plain; charset=utf-8");
    res.body() = std::move(body);
    return res;
  }

  http::response<http::string_body> file_response(const http::request<http::empty_body>& req) const {
    const auto& root = server_->options.web_root;
    const auto path = file_for(root, std::string_view(req.target().data(), req.target().size()));
    std::error_code fec;
    if (!path || !std::filesystem::is_regular_file(*path, fec))
      return text_response(req, http::status::not_found, "not found\n");
    const auto size = std::filesystem::file_size(*path, fec);
    std::ifstream in(*path, std::ios::binary);
    if (fec || size > kMaxFileBytes || !in) return text_response(req, http::status::internal_server_error, "cannot read the file\n");
    std::ostringstream body;
    body << in.rdbuf();
    http::response<http::string_body> res{http::status::ok, req.version()};
    res.set(http::field::content_type, content_type(*path));
    res.set(http::field::cache_control, "no-cache");
    res.set("X-Content-Type-Options", "nosniff");
    res.set("Content-Security-Policy",
            "default-src 'self'; connect-src 'self' ws: wss:; frame-ancestors 'none'");
    res.body() = body.str();
    return res;
  }

  void respond(const http::request<http::empty_body>& req, http::response<http::string_body> res, bool close = false) {
    res.set(http::field::server, kServerName);
    res.keep_alive(req.keep_alive() && !close);
    res.prepare_payload();
    if (req.method() == http::verb::head) res.body().clear();  // Content-Length stays that of the GET
    write(std::move(res));
  }

  void refuse(http::status s, std::string why) {
    spdlog::debug("api: {}: http {}: {}", peer_, static_cast<int>(s), why);
    http::response<http::string_body> res{s, 11};
    res.set(http::field::server, kServerName);
    res.set(http::field::content_type, "text/plain; charset=utf-8");
    res.body() = why + "\n";
    res.keep_alive(false);
    res.prepare_payload();
    write(std::move(res));
  }

  void write(http::response<http::string_body> res) {
    auto r = std::make_shared<http::response<http::string_body>>(std::move(res));
    stream_.expires_after(kRequestTimeout);
    http::async_write(stream_, *r, [self = shared_from_this(), r](const error_code& ec, std::size_t) {
      if (!self->server_) return;
      if (ec || !r->keep_alive()) return self->finish();
      self->read();
    });
  }

  void finish() {
    error_code ec;
    stream_.socket().shutdown(tcp::socket::shutdown_send, ec);
    stream_.close();
    leave();
    if (server_) server_->http_sessions.erase(shared_from_this());
    server_ = nullptr;
  }

  // Gives back its place in the per-address count of HTTP connections (once).
  void leave() {
    if (!server_ || left_) return;
    left_ = true;
    auto it = server_->http_per_address.find(address_);
    if (it != server_->http_per_address.end() && --it->second == 0) server_->http_per_address.erase(it);
  }

  ApiServer::Impl* server_;
  beast::tcp_stream stream_;
  std::string peer_, address_;
  bool left_ = false;
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::empty_body>> parser_;
};

void ApiServer::Impl::check_web_root() {
  if (tls) throw ApiError("--http serves plain HTTP only; with --tls-cert it is refused");
  std::error_code ec;
  if (options.web_root.empty() || !std::filesystem::is_regular_file(options.web_root / "index.html", ec))
    spdlog::warn("api: no dashboard at {} (index.html missing): the HTTP port serves only the WebSocket /api",
                 options.web_root.string());
}

void ApiServer::Impl::on_http_accept(tcp::socket socket) {
  error_code ec;
  socket.set_option(tcp::no_delay(true), ec);
  std::string peer = peer_name(socket), address = peer_address(socket);
  const auto here = http_per_address.find(address);
  const std::size_t per_limit = options.max_connections_per_address;
  if (http_sessions.size() >= options.max_connections ||
      (per_limit > 0 && here != http_per_address.end() && here->second >= per_limit)) {
    spdlog::warn("api: {}: http refused, {} requests already open ({} from {})", peer, http_sessions.size(),
                 here == http_per_address.end() ? 0 : here->second, address);
    socket.close(ec);
    return;
  }
  auto s = std::make_shared<HttpSession>(*this, std::move(socket), std::move(peer), std::move(address));
  http_sessions.insert(s);
  s->start();
}

void ApiServer::Impl::stop_http() {
  auto open = std::move(http_sessions);
  http_sessions.clear();
  for (const auto& s : open) s->detach();
}

}  // namespace cellvisor::server::api
