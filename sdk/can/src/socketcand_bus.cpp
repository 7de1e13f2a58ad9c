// socketcand:<host>:<port>/<bus> — a client of socketcand's raw mode. While the link is down the
// bus reports disconnected, drops what it is given (a stale set-point sent late is worse than
// none) and reconnects with a doubling backoff.
#include <boost/asio/connect.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/write.hpp>
#include <cellvisor/can/socketcand.hpp>
#include <deque>

#include "backends.hpp"

namespace cellvisor::can::detail {
namespace {

using boost::asio::ip::tcp;
constexpr Duration kFirstBackoff = std::chrono::milliseconds(100);
constexpr Duration kMaxBackoff = std::chrono::seconds(5);

class SocketcandClient : public std::enable_shared_from_this<SocketcandClient> {
 public:
  SocketcandClient(std::string uri, std::string host, std::string port, std::string bus,
                   boost::asio::any_io_executor ex, Clock& clock, const BusOptions& options)
      : uri_(std::move(uri)), host_(std::move(host)), port_(std::move(port)), bus_(std::move(bus)),
        ex_(ex), options_(options), resolver_(ex), socket_(ex), retry_(clock, ex) {}

  void start() {
    core_.set_state(BusState::disconnected, "connecting");
    connect();
  }

  void send(const Frame& f) {
    check_frame(uri_, f);
    if (f.rtr || f.error || f.fd || phase_ != Phase::open || wq_.size() >= options_.tx_queue_length) {
      // Raw mode carries classic data frames only; the link may also be down or backed up.
      ++core_.stats.tx_dropped;
      return;
    }
    ++core_.stats.tx_frames;
    write(socketcand::format_send(f));
    if (options_.receive_own) {
      boost::asio::post(ex_, [self = shared_from_this(), f] {
        if (!self->closed_) self->core_.deliver(f);
      });
    }
  }

  void close() {
    if (closed_) return;
    closed_ = true;
    retry_.cancel();
    boost::system::error_code ignored;
    resolver_.cancel();
    socket_.close(ignored);
    core_.set_state(BusState::disconnected, "closed");
    core_.clear_handlers();
  }

  BusCore core_;
  const std::string uri_;

 private:
  enum class Phase { down, hello, opening, rawmode, open };

  void connect() {
    if (closed_) return;
    const unsigned gen = ++generation_;
    resolver_.async_resolve(host_, port_, [self = shared_from_this(), gen](const boost::system::error_code& ec,
                                                                             tcp::resolver::results_type results) {
      if (self->closed_ || gen != self->generation_) return;
      if (ec) return self->fail("cannot resolve " + self->host_ + ": " + ec.message());
      boost::asio::async_connect(self->socket_, results,
                                 [self, gen](const boost::system::error_code& cec, const tcp::endpoint&) {
                                   if (self->closed_ || gen != self->generation_) return;
                                   if (cec) return self->fail("cannot connect to " + self->host_ + ":" + self->port_ + ": " + cec.message());
                                   boost::system::error_code ignored;
                                   self->socket_.set_option(tcp::no_delay(true), ignored);
                                   self->phase_ = Phase::hello;
                                   self->read();
                                 });
    });
  }

  void read() {
    const unsigned gen = generation_;
    socket_.async_read_some(boost::asio::buffer(rbuf_), [self = shared_from_this(), gen](
                                                            const boost::system::error_code& ec, std::size_t n) {
      if (self->closed_ || gen != self->generation_) return;
      if (ec) return self->fail(ec == boost::asio::error::eof ? "the server closed the connection" : ec.message());
      try {
        self->reader_.feed(std::string_view(self->rbuf_.data(), n));
        while (auto el = self->reader_.next()) {
          self->handle(socketcand::split(*el));
          if (self->closed_ || gen != self->generation_) return;
        }
      } catch (const socketcand::ProtocolError& e) {
        return self->fail(e.what());
      }
      self->read();
    });
  }

  void handle(const socketcand::Element& e) {
    switch (phase_) {
      case Phase::hello:
        if (e.verb != "hi") return fail("expected < hi >, got < " + e.verb + " ... >");
        phase_ = Phase::opening;
        write("< open " + bus_ + " >");
        return;
      case Phase::opening:
      case Phase::rawmode:
        if (e.verb == "error") return fail("the server refused: " + joined(e));
        if (e.verb != "ok") return fail("expected < ok >, got < " + e.verb + " ... >");
        if (phase_ == Phase::opening) {
          phase_ = Phase::rawmode;
          write("< rawmode >");
        } else {
          phase_ = Phase::open;
          backoff_ = kFirstBackoff;
          core_.set_state(BusState::active, "connected to " + host_ + ":" + port_ + ", bus " + bus_);
        }
        return;
      case Phase::open:
        if (e.verb == "frame") {
          const auto tf = socketcand::parse_frame_element(e);
          if (passes(options_.filters, tf.frame)) core_.deliver(tf.frame);
        } else if (e.verb == "error") {
          ++core_.stats.errors;
        }
        return;
      case Phase::down: return;
    }
  }

  static std::string joined(const socketcand::Element& e) {
    std::string s;
    for (const auto& a : e.args) s += (s.empty() ? "" : " ") + a;
    return s;
  }

  void write(std::string text) {
    wq_.push_back(std::move(text));
    if (!writing_) write_next();
  }

  void write_next() {
    if (wq_.empty()) {
      writing_ = false;
      return;
    }
    writing_ = true;
    const unsigned gen = generation_;
    boost::asio::async_write(socket_, boost::asio::buffer(wq_.front()),
                             [self = shared_from_this(), gen](const boost::system::error_code& ec, std::size_t) {
                               if (self->closed_ || gen != self->generation_) return;
                               if (ec) return self->fail("write: " + ec.message());
                               self->wq_.pop_front();
                               self->write_next();
                             });
  }

  void fail(const std::string& why) {
    if (closed_) return;
    ++generation_;
    boost::system::error_code ignored;
    socket_.close(ignored);
    reader_.reset();
    if (phase_ == Phase::open) ++core_.stats.errors;
    phase_ = Phase::down;
    core_.stats.tx_dropped += wq_.size();
    wq_.clear();
    writing_ = false;
    char delay[32];
    std::snprintf(delay, sizeof delay, "%.1f", to_seconds(backoff_));
    core_.set_state(BusState::disconnected, uri_ + ": " + why + "; reconnecting in " + delay + " s");
    retry_.start_after(backoff_, [this] { connect(); });
    backoff_ = std::min(backoff_ * 2, kMaxBackoff);
  }

  std::string host_, port_, bus_;
  boost::asio::any_io_executor ex_;
  BusOptions options_;
  tcp::resolver resolver_;
  tcp::socket socket_;
  Timer retry_;
  socketcand::ElementReader reader_;
  std::array<char, 4096> rbuf_{};
  std::deque<std::string> wq_;
  bool writing_ = false;
  bool closed_ = false;
  Phase phase_ = Phase::down;
  unsigned generation_ = 0;
  Duration backoff_ = kFirstBackoff;
};

class SocketcandBus final : public Bus {
 public:
  explicit SocketcandBus(std::shared_ptr<SocketcandClient> c) : c_(std::move(c)) { c_->start(); }
  ~SocketcandBus() override { c_->close(); }
  const std::string& uri() const override { return c_->uri_; }
  void send(const Frame& frame) override { c_->send(frame); }
  void on_receive(ReceiveHandler handler) override { c_->core_.add_receiver(std::move(handler)); }
  void on_state(StateHandler handler) override { c_->core_.add_state_handler(std::move(handler)); }
  BusState state() const override { return c_->core_.state(); }
  std::string state_detail() const override { return c_->core_.detail(); }
  BusStatistics statistics() const override { return c_->core_.stats; }
  void close() override { c_->close(); }

 private:
  std::shared_ptr<SocketcandClient> c_;
};

}  // namespace

std::unique_ptr<Bus> open_socketcand(std::string uri, std::string host, std::string port, std::string bus,
                                     boost::asio::any_io_executor ex, Clock& clock, const BusOptions& options) {
  return std::make_unique<SocketcandBus>(std::make_shared<SocketcandClient>(
      std::move(uri), std::move(host), std::move(port), std::move(bus), std::move(ex), clock, options));
}

}  // namespace cellvisor::can::detail
