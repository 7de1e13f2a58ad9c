// The API server's connections: line framing, the bounded outgoing queue and the idle timer
// (ConnectionBase), over plain TCP, TLS or a WebSocket; and the server state they share.
#pragma once

#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/ssl.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/write.hpp>
#include <cellvisor/server/api/errors.hpp>
#include <cellvisor/server/api/server.hpp>
#include <deque>
#include <set>
#include <spdlog/spdlog.h>

#include "dispatcher.hpp"

namespace cellvisor::server::api {

namespace asio = boost::asio;
namespace ssl = boost::asio::ssl;
using tcp = asio::ip::tcp;
using boost::system::error_code;

class ConnectionBase;
class HttpSession;

// "ADDRESS:PORT" of the peer, "[v6]:PORT" for IPv6, "?" if it is gone.
std::string peer_name(const tcp::socket& socket);

struct ApiServer::Impl : std::enable_shared_from_this<ApiServer::Impl> {
  Impl(asio::io_context& io_, Supervisor& sup_, const PluginRegistry& plugins, ApiOptions opt)
      : io(io_), sup(sup_), options(std::move(opt)), dispatcher(sup, plugins, options, !options.tls_cert.empty()),
        retry(io) {}

  void start();
  void stop();
  std::unique_ptr<tcp::acceptor> listen_on(const std::string& text, const char* option);
  void accept(tcp::acceptor& a, bool http);
  void on_accept(tcp::socket socket);
  // Counts a new connection in, or past max_connections tells it "server busy" and closes it.
  void admit(const std::shared_ptr<ConnectionBase>& c);
  void on_event(const Event& e);
  // The HTTP port (http.cpp): the dashboard's files and the WebSocket endpoint /api.
  void check_web_root();
  void on_http_accept(tcp::socket socket);
  void stop_http();

  asio::io_context& io;
  Supervisor& sup;
  ApiOptions options;
  Dispatcher dispatcher;
  std::unique_ptr<ssl::context> tls;
  std::vector<std::unique_ptr<tcp::acceptor>> acceptors;
  std::set<ConnectionBase*> connections;  // JSON-RPC sessions, on the TCP and the WebSocket ports
  std::vector<std::unique_ptr<tcp::acceptor>> http_acceptors;
  std::set<std::shared_ptr<HttpSession>> http_sessions;  // before any upgrade to a WebSocket
  std::uint64_t subscription = 0;
  asio::steady_timer retry;  // after an accept error such as EMFILE, instead of spinning
  bool running = false;
};

// One client connection: line framing, the bounded outgoing queue and the idle timer. The
// transport (plain TCP, TLS or a WebSocket) is below it; the Dispatcher above it.
class ConnectionBase : public Session, public std::enable_shared_from_this<ConnectionBase> {
 public:
  ConnectionBase(ApiServer::Impl& server, asio::any_io_executor ex, std::string peer_name)
      : server_(&server), options_(server.options), idle_(ex) {
    peer = std::move(peer_name);
    if (options_.allow_anonymous_observer) role = Role::Observer;
  }
  ~ConnectionBase() override = default;

  void start(bool refuse) {
    auto self = shared_from_this();
    transport_start([self, refuse](const error_code& ec) {
      if (ec) {
        spdlog::debug("api: {}: handshake failed: {}", self->peer, ec.message());
        self->close();
        return;
      }
      if (refuse) {
        self->send_reply(reply_text(nullptr, Result::failure(code::kServerBusy, "server busy: too many connections (" +
                                                                                    std::to_string(self->options_.max_connections) + ")")));
        self->closing_ = true;
        return;
      }
      self->read();
    });
    last_request_ = std::chrono::steady_clock::now();
    if (options_.idle_timeout.count() > 0) arm_idle(last_request_ + options_.idle_timeout);
  }

  void send_reply(std::string line) override {
    if (closed_) return;
    line.push_back('\n');
    push(std::make_shared<const std::string>(std::move(line)), false);
  }

  bool open() const override { return !closed_ && !closing_; }

  // Events are dropped rather than queued without bound: past the limit the client gets one
  // `lagged` notice, then nothing until its queue has drained to half the limit.
  void offer_event(const std::shared_ptr<const std::string>& line, std::uint64_t seq) {
    if (closed_ || closing_) return;
    const std::size_t limit = options_.event_queue_limit;
    if (lagged_) {
      if (queued_events_ > limit / 2) return;
      lagged_ = false;
    }
    if (queued_events_ >= limit) {
      lagged_ = true;
      spdlog::warn("api: {}: event queue full ({}); events from seq {} are dropped", peer, limit, seq);
      push(std::make_shared<const std::string>(Json{{"jsonrpc", "2.0"}, {"method", "lagged"},
                                                    {"params", {{"first_missed", seq}, {"queue_limit", limit}}}}
                                                   .dump() +
                                               "\n"),
           false);
      return;
    }
    push(line, true);
  }

  void detach() {
    server_ = nullptr;
    close();
  }

  void close() {
    if (closed_) return;
    closed_ = true;
    subscription.reset();
    idle_.cancel();
    transport_close();
    if (server_) server_->connections.erase(this);
    spdlog::debug("api: {}: closed", peer);
  }

 protected:
  using Done = std::function<void(const error_code&, std::size_t)>;
  virtual void transport_start(std::function<void(const error_code&)> done) = 0;
  virtual void transport_read(asio::mutable_buffer b, Done done) = 0;
  virtual void transport_write(const std::vector<asio::const_buffer>& b, Done done) = 0;
  virtual void transport_close() = 0;

 private:
  void push(std::shared_ptr<const std::string> text, bool event) {
    pending_bytes_ += text->size();
    if (event) ++queued_events_;
    queue_.push_back({std::move(text), event});
    flush();
  }

  void read() {
    if (closed_ || closing_) return;
    transport_read(asio::buffer(rbuf_), [self = shared_from_this()](const error_code& ec, std::size_t n) {
      self->on_read(ec, n);
    });
  }

  void on_read(const error_code& ec, std::size_t n) {
    if (closed_) return;
    if (ec == asio::error::eof && !closing_) {
      // The client half-closed (socat at the end of its input): its replies still go out.
      closing_ = true;
      subscription.reset();
      flush();
      return;
    }
    if (ec) {
      close();
      return;
    }
    inbuf_.append(rbuf_.data(), n);
    std::size_t start = 0;
    auto self = shared_from_this();
    while (server_) {
      const auto nl = inbuf_.find('\n', scanned_);
      if (nl == std::string::npos) break;
      std::size_t end = nl;
      if (end > start && inbuf_[end - 1] == '\r') --end;
      std::string_view line(inbuf_.data() + start, end - start);
      start = scanned_ = nl + 1;
      if (line.size() > options_.max_line_bytes) return too_long();
      if (line.find_first_not_of(" \t") == std::string_view::npos) continue;
      last_request_ = std::chrono::steady_clock::now();
      server_->dispatcher.handle_line(self, line);
      if (closed_ || closing_) return;
    }
    inbuf_.erase(0, start);
    scanned_ = inbuf_.size();
    if (inbuf_.size() > options_.max_line_bytes) return too_long();
    if (pending_bytes_ > options_.max_pending_bytes) {
      paused_ = true;  // the client is not reading its replies: stop reading its requests
      return;
    }
    read();
  }

  void too_long() {
    spdlog::warn("api: {}: request line over {} bytes; closing", peer, options_.max_line_bytes);
    send_reply(reply_text(nullptr, Result::failure(code::kLineTooLong, "request line longer than " +
                                                                          std::to_string(options_.max_line_bytes) +
                                                                          " bytes; closing the connection",
                                                   {{"limit", options_.max_line_bytes}})));
    closing_ = true;
    inbuf_.clear();
    inbuf_.shrink_to_fit();
  }

  void flush() {
    if (writing_ || closed_) return;
    if (queue_.empty()) {
      if (closing_) close();
      return;
    }
    inflight_ = std::min<std::size_t>(queue_.size(), 64);
    wbufs_.clear();
    for (std::size_t i = 0; i < inflight_; ++i) wbufs_.push_back(asio::buffer(*queue_[i].text));
    writing_ = true;
    transport_write(wbufs_, [self = shared_from_this()](const error_code& ec, std::size_t) { self->on_written(ec); });
  }

  void on_written(const error_code& ec) {
    writing_ = false;
    if (closed_) return;
    if (ec) {
      close();
      return;
    }
    for (std::size_t i = 0; i < inflight_; ++i) {
      pending_bytes_ -= queue_.front().text->size();
      if (queue_.front().event) --queued_events_;
      queue_.pop_front();
    }
    inflight_ = 0;
    if (paused_ && pending_bytes_ <= options_.max_pending_bytes / 2) {
      paused_ = false;
      // Lines already buffered are handled before new bytes are read.
      on_read({}, 0);
      if (closed_) return;
    }
    flush();
  }

  // Idle time is wall-clock time even under a virtual cell clock: it is about the network.
  void arm_idle(std::chrono::steady_clock::time_point at) {
    idle_.expires_at(at);
    idle_.async_wait([weak = weak_from_this()](const error_code& ec) {
      auto self = weak.lock();
      if (ec || !self || self->closed_) return;
      const auto due = self->last_request_ + self->options_.idle_timeout;
      if (self->subscription || due > std::chrono::steady_clock::now()) {
        self->arm_idle(self->subscription ? std::chrono::steady_clock::now() + self->options_.idle_timeout : due);
        return;
      }
      spdlog::info("api: {}: idle for {} s; closing", self->peer, self->options_.idle_timeout.count());
      self->close();
    });
  }

  struct Item {
    std::shared_ptr<const std::string> text;
    bool event;
  };

  ApiServer::Impl* server_;
  const ApiOptions& options_;
  asio::steady_timer idle_;
  std::chrono::steady_clock::time_point last_request_;
  std::array<char, 16384> rbuf_{};
  std::string inbuf_;
  std::size_t scanned_ = 0;
  std::deque<Item> queue_;
  std::vector<asio::const_buffer> wbufs_;
  std::size_t inflight_ = 0, queued_events_ = 0, pending_bytes_ = 0;
  bool writing_ = false, paused_ = false, closing_ = false, closed_ = false, lagged_ = false;

  friend struct ApiServer::Impl;
};

class PlainConnection final : public ConnectionBase {
 public:
  PlainConnection(ApiServer::Impl& server, tcp::socket s, std::string peer_name)
      : ConnectionBase(server, s.get_executor(), std::move(peer_name)), socket_(std::move(s)) {}

 protected:
  void transport_start(std::function<void(const error_code&)> done) override { done({}); }
  void transport_read(asio::mutable_buffer b, Done done) override { socket_.async_read_some(b, std::move(done)); }
  void transport_write(const std::vector<asio::const_buffer>& b, Done done) override {
    asio::async_write(socket_, b, std::move(done));
  }
  void transport_close() override {
    error_code ec;
    socket_.shutdown(tcp::socket::shutdown_both, ec);
    socket_.close(ec);
  }

 private:
  tcp::socket socket_;
};

class TlsConnection final : public ConnectionBase {
 public:
  TlsConnection(ApiServer::Impl& server, tcp::socket s, ssl::context& ctx, std::string peer_name)
      : ConnectionBase(server, s.get_executor(), std::move(peer_name)), stream_(std::move(s), ctx) {}

 protected:
  void transport_start(std::function<void(const error_code&)> done) override {
    stream_.async_handshake(ssl::stream_base::server, std::move(done));
  }
  void transport_read(asio::mutable_buffer b, Done done) override { stream_.async_read_some(b, std::move(done)); }
  void transport_write(const std::vector<asio::const_buffer>& b, Done done) override {
    asio::async_write(stream_, b, std::move(done));
  }
  void transport_close() override {
    error_code ec;
    stream_.lowest_layer().shutdown(tcp::socket::shutdown_both, ec);
    stream_.lowest_layer().close(ec);
  }

 private:
  ssl::stream<tcp::socket> stream_;
};

}  // namespace cellvisor::server::api
