// The API server's connections: line framing, the bounded outgoing queue and the idle timer
// (ConnectionBase), over plain TCP, TLS or a WebSocket; and the server state they share.
#pragma once

#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/ssl.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/write.hpp>
#include <cellvisor/server/api/errors.hpp>
#include <cellvisor/server/api/server.hpp>
#include <deque>
#include <map>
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
// The peer's IP address alone, the key of the per-address limit; "?" if it is gone.
std::string peer_address(const tcp::socket& socket);

struct ApiServer::Impl : std::enable_shared_from_this<ApiServer::Impl> {
  Impl(asio::io_context& io_, Supervisor& sup_, const PluginRegistry& plugins, ApiOptions opt)
      : io(io_), sup(sup_), options(std::move(opt)), dispatcher(sup, plugins, options, !options.tls_cert.empty()),
        retry(io) {}

  void start();
  void stop();
  std::unique_ptr<tcp::acceptor> listen_on(const std::string& text, const char* option);
  void accept(tcp::acceptor& a, bool http);
  void on_accept(tcp::socket socket);
  // Gives a new connection a slot: a normal one within max_connections and the per-address
  // limit, else a reserved one on probation (its first line must be a login that succeeds),
  // else none: it is told "server busy" and closed.
  void admit(const std::shared_ptr<ConnectionBase>& c);
  // A connection on probation logged in: it keeps its reserved slot.
  void promote(ConnectionBase* c);
  // A connection gives its slot back (it closes, or is refused).
  void release(ConnectionBase* c);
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
  // JSON-RPC sessions on the TCP and the WebSocket ports, until closed (also those refused,
  // which hold no slot while they send their refusal).
  std::set<ConnectionBase*> connections;
  std::map<std::string, std::size_t, std::less<>> per_address;  // normal slots taken, by IP address
  std::deque<ConnectionBase*> probation;  // reserved slots whose first line has not come, oldest first
  std::size_t normal_in_use = 0;          // normal slots taken
  std::size_t reserved_in_use = 0;        // probation and logged-in reserved connections
  std::map<std::string, std::size_t, std::less<>> http_per_address;
  std::vector<std::unique_ptr<tcp::acceptor>> http_acceptors;
  std::set<std::shared_ptr<HttpSession>> http_sessions;  // before any upgrade to a WebSocket
  std::uint64_t subscription = 0;
  asio::steady_timer retry;  // after an accept error such as EMFILE, instead of spinning
  bool running = false;
};

// One client connection: line framing, the bounded outgoing queue and its deadlines (idle,
// line, login). The transport (plain TCP, TLS or a WebSocket) is below it; the Dispatcher above it.
class ConnectionBase : public Session, public std::enable_shared_from_this<ConnectionBase> {
 public:
  enum class Slot { None, Normal, Probation, Reserved };

  ConnectionBase(ApiServer::Impl& server, asio::any_io_executor ex, std::string peer_name,
                 std::string address)
      : server_(&server), options_(server.options), address_(std::move(address)), timer_(ex) {
    peer = std::move(peer_name);
    if (options_.allow_anonymous_observer) role = Role::Observer;
  }
  ~ConnectionBase() override = default;

  // `refusal`: no slot; the connection is told so and closed once the transport is up.
  void start(std::string refusal = {}) {
    auto self = shared_from_this();
    transport_start([self, refusal](const error_code& ec) {
      if (ec) {
        spdlog::debug("api: {}: handshake failed: {}", self->peer, ec.message());
        self->close();
        return;
      }
      if (!refusal.empty()) {
        self->send_reply(reply_text(nullptr, Result::failure(code::kServerBusy, refusal)));
        self->finish_and_close();
        return;
      }
      self->read();
    });
    connected_at_ = last_request_ = std::chrono::steady_clock::now();
    schedule();
  }

  void send_reply(std::string line) override {
    if (closed_) return;
    line.push_back('\n');
    push(std::make_shared<const std::string>(std::move(line)), false);
  }

  bool open() const override { return !closed_ && !closing_; }
  const std::string& address() const { return address_; }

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
      spdlog::warn("api: {}: event queue full ({}); events from seq {} are dropped", peer, limit,
                   seq);
      push(std::make_shared<const std::string>(
               Json{{"jsonrpc", "2.0"},
                    {"method", "lagged"},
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
    timer_.cancel();
    transport_close();
    if (server_) {
      server_->release(this);
      server_->connections.erase(this);
    }
    spdlog::debug("api: {}: closed", peer);
  }

  // Tells the client why in one error (no id), then closes: from a deadline, a refusal or an
  // eviction. A client that does not read even that is closed a second later regardless.
  void refuse(int error, const std::string& message, Json data = {}) {
    if (closed_ || closing_) return;
    if (server_) server_->release(this);  // its slot is free at once; it stays listed until closed
    send_reply(reply_text(nullptr, Result::failure(error, message, std::move(data))));
    finish_and_close();
  }

 protected:
  using Done = std::function<void(const error_code&, std::size_t)>;
  virtual void transport_start(std::function<void(const error_code&)> done) = 0;
  virtual void transport_read(asio::mutable_buffer b, Done done) = 0;
  virtual void transport_write(const std::vector<asio::const_buffer>& b, Done done) = 0;
  virtual void transport_close() = 0;

  void replies_moved() override {
    if (paused_ && !must_pause()) resume();
  }

 private:
  using Clock = std::chrono::steady_clock;
  // Replies held behind a slower earlier one (cell.reload) before reading stops.
  static constexpr std::uint64_t kMaxOutstanding = 64;

  void push(std::shared_ptr<const std::string> text, bool event) {
    pending_bytes_ += text->size();
    if (event) ++queued_events_;
    queue_.push_back({std::move(text), event});
    if (writing_ || flush_posted_) return;
    flush_posted_ = true;
    asio::post(timer_.get_executor(), [self = shared_from_this()] {
      self->flush_posted_ = false;
      self->flush();
    });
  }

  void read() {
    if (closed_ || closing_) return;
    transport_read(
        asio::buffer(rbuf_),
        [self = shared_from_this()](const error_code& ec, std::size_t n) { self->on_read(ec, n); });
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
      last_request_ = Clock::now();
      if (slot_ == Slot::Probation) {
        if (!first_line_on_probation(line)) return;
      } else {
        server_->dispatcher.handle_line(self, line);
      }
      if (closed_ || closing_) return;
    }
    if (!server_) return;
    const bool finished_a_line = start > 0;
    inbuf_.erase(0, start);
    scanned_ = inbuf_.size();
    if (inbuf_.size() > options_.max_line_bytes) return too_long();
    // The line deadline runs from the first byte of the line still unfinished.
    if (inbuf_.empty())
      partial_since_.reset();
    else if (finished_a_line || !partial_since_)
      partial_since_ = Clock::now();
    schedule();
    if (must_pause()) {
      paused_ = true;  // the client is not reading its replies: stop reading its requests
      return;
    }
    read();
  }

  // Past the limits only a login that succeeds gets in, and nothing else is carried out first.
  bool first_line_on_probation(std::string_view line) {
    if (!Dispatcher::is_login(line)) {
      spdlog::warn(
          "api: {}: over the connection limits and its first line is not session.login; closing",
          peer);
      refuse(code::kServerBusy, busy_message() +
                                    "; past the limits only a connection whose first line is a "
                                    "session.login that succeeds is let in");
      return false;
    }
    server_->dispatcher.handle_line(shared_from_this(), line);
    if (!authenticated) {
      refuse(code::kServerBusy, busy_message());
      return false;
    }
    spdlog::info("api: {}: logged in on a reserved slot", peer);
    server_->promote(this);
    return true;
  }

  std::string busy_message() const {
    return "server busy: too many connections (" + std::to_string(options_.max_connections) +
           " in all, " + std::to_string(options_.max_connections_per_address) +
           " from one address)";
  }

  bool must_pause() const {
    return pending_bytes_ > options_.max_pending_bytes || replies_outstanding() > kMaxOutstanding;
  }

  void resume() {
    paused_ = false;
    if (closed_ || closing_) return;
    // Lines already buffered are handled before new bytes are read.
    on_read({}, 0);
  }

  void too_long() {
    spdlog::warn("api: {}: request line over {} bytes; closing", peer, options_.max_line_bytes);
    send_reply(reply_text(nullptr, Result::failure(code::kLineTooLong,
                                                   "request line longer than " +
                                                       std::to_string(options_.max_line_bytes) +
                                                       " bytes; closing the connection",
                                                   {{"limit", options_.max_line_bytes}})));
    inbuf_.clear();
    inbuf_.shrink_to_fit();
    finish_and_close();
  }

  // Stops reading, sends what is queued, then closes; at most a second later in any case.
  void finish_and_close() {
    closing_ = true;
    hard_close_at_ = Clock::now() + std::chrono::seconds(1);
    schedule();
    flush();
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
    transport_write(wbufs_, [self = shared_from_this()](const error_code& ec, std::size_t) {
      self->on_written(ec);
    });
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
    if (paused_ && !must_pause()) {
      resume();
      if (closed_) return;
    }
    flush();
  }

  bool needs_login() const { return !authenticated && !options_.allow_anonymous_observer; }

  // The earliest deadline of this connection. Deadlines are wall-clock time even under a
  // virtual cell clock: they are about the network.
  Clock::time_point due() const {
    auto d = Clock::time_point::max();
    auto at = [&d](Clock::time_point t) { d = std::min(d, t); };
    if (hard_close_at_) at(*hard_close_at_);
    if (closing_) return d;
    if (options_.idle_timeout.count() > 0 && !subscription)
      at(last_request_ + options_.idle_timeout);
    if (options_.line_timeout.count() > 0) {
      if (partial_since_) at(*partial_since_ + options_.line_timeout);
      if (slot_ == Slot::Probation) at(connected_at_ + options_.line_timeout);
    }
    if (options_.login_timeout.count() > 0 && needs_login())
      at(connected_at_ + options_.login_timeout);
    return d;
  }

  void schedule() {
    if (closed_) return;
    const auto d = due();
    if (d == Clock::time_point::max() || (armed_ && armed_at_ <= d)) return;
    armed_ = true;
    armed_at_ = d;
    timer_.expires_at(d);
    timer_.async_wait([weak = weak_from_this(), d](const error_code& ec) {
      auto self = weak.lock();
      if (ec || !self || self->closed_ || self->armed_at_ != d) return;
      self->armed_ = false;
      self->on_deadline();
    });
  }

  void on_deadline() {
    const auto now = Clock::now();
    if (hard_close_at_ && now >= *hard_close_at_) return close();
    if (!closing_) {
      auto seconds = [](std::chrono::milliseconds ms) {
        return fmt::format("{:g} s", ms.count() / 1000.0);
      };
      if (slot_ == Slot::Probation && options_.line_timeout.count() > 0 &&
          now >= connected_at_ + options_.line_timeout) {
        spdlog::info("api: {}: on a reserved slot without a first line for {}; closing", peer,
                     seconds(options_.line_timeout));
        return refuse(code::kServerBusy, busy_message() + "; no session.login came within " +
                                             seconds(options_.line_timeout));
      }
      if (partial_since_ && options_.line_timeout.count() > 0 &&
          now >= *partial_since_ + options_.line_timeout) {
        spdlog::info("api: {}: a request line unfinished for {}; closing", peer,
                     seconds(options_.line_timeout));
        return refuse(code::kTooSlow,
                      "a request line was not finished within " + seconds(options_.line_timeout) +
                          "; closing the connection",
                      {{"line_timeout_s", options_.line_timeout.count() / 1000.0}});
      }
      if (needs_login() && options_.login_timeout.count() > 0 &&
          now >= connected_at_ + options_.login_timeout) {
        spdlog::info("api: {}: no session.login within {}; closing", peer,
                     seconds(options_.login_timeout));
        return refuse(code::kTooSlow,
                      "no session.login within " + seconds(options_.login_timeout) +
                          " of connecting; closing the connection",
                      {{"login_timeout_s", options_.login_timeout.count() / 1000.0}});
      }
      if (!subscription && options_.idle_timeout.count() > 0 &&
          now >= last_request_ + options_.idle_timeout) {
        spdlog::info("api: {}: idle for {} s; closing", peer, options_.idle_timeout.count());
        return close();
      }
    }
    schedule();
  }

  struct Item {
    std::shared_ptr<const std::string> text;
    bool event;
  };

  ApiServer::Impl* server_;
  const ApiOptions& options_;
  std::string address_;
  Slot slot_ = Slot::None;
  asio::steady_timer timer_;
  bool armed_ = false;
  Clock::time_point armed_at_{};
  Clock::time_point connected_at_{}, last_request_{};
  std::optional<Clock::time_point> partial_since_, hard_close_at_;
  std::array<char, 16384> rbuf_{};
  std::string inbuf_;
  std::size_t scanned_ = 0;
  std::deque<Item> queue_;
  std::vector<asio::const_buffer> wbufs_;
  std::size_t inflight_ = 0, queued_events_ = 0, pending_bytes_ = 0;
  bool flush_posted_ = false;
  bool writing_ = false, paused_ = false, closing_ = false, closed_ = false, lagged_ = false;

  friend struct ApiServer::Impl;
};

class PlainConnection final : public ConnectionBase {
 public:
  PlainConnection(ApiServer::Impl& server, tcp::socket s, std::string peer_name,
                  std::string address)
      : ConnectionBase(server, s.get_executor(), std::move(peer_name), std::move(address)),
        socket_(std::move(s)) {}

 protected:
  void transport_start(std::function<void(const error_code&)> done) override { done({}); }
  void transport_read(asio::mutable_buffer b, Done done) override {
    socket_.async_read_some(b, std::move(done));
  }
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
  TlsConnection(ApiServer::Impl& server, tcp::socket s, ssl::context& ctx, std::string peer_name,
                std::string address)
      : ConnectionBase(server, s.get_executor(), std::move(peer_name), std::move(address)),
        stream_(std::move(s), ctx) {}

 protected:
  void transport_start(std::function<void(const error_code&)> done) override {
    stream_.async_handshake(ssl::stream_base::server, std::move(done));
  }
  void transport_read(asio::mutable_buffer b, Done done) override {
    stream_.async_read_some(b, std::move(done));
  }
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
