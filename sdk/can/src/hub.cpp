#include <boost/asio/post.hpp>
#include <boost/asio/write.hpp>
#include <cellvisor/can/hub.hpp>
#include <cellvisor/can/socketcand.hpp>
#include <deque>
#include <map>
#include <set>

namespace cellvisor::can {
namespace {

using boost::asio::ip::tcp;

// python-can compares "< ok >" with a whole recv() result, so after the raw-mode "< ok >" the
// first frame waits a little, long enough for the client to have read the reply on its own.
constexpr Duration kHoldAfterRawmode = std::chrono::milliseconds(20);
constexpr std::size_t kMaxQueuedWrites = 8192;

std::string sanitized(std::string s) {
  for (char& c : s)
    if (c == '<' || c == '>' || c == '\n' || c == '\r') c = ' ';
  return s;
}

bool valid_bus_name(const std::string& n) {
  if (n.empty() || n.size() > 64) return false;
  for (char c : n)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-' || c == '.')) return false;
  return true;
}

}  // namespace

struct Hub::Impl : std::enable_shared_from_this<Hub::Impl> {
  class Session;

  Impl(boost::asio::any_io_executor e, Clock& c, HubOptions o)
      : ex(e), clock(c), options(std::move(o)), acceptor(e) {}

  void report(const std::string& what) const {
    if (options.report) options.report(what);
  }

  void listen() {
    boost::system::error_code ec;
    const auto address = boost::asio::ip::make_address(options.host, ec);
    const std::string where = options.host + ":" + std::to_string(options.port);
    if (ec) throw BusError("cellvisor-canhub: listen address \"" + where + "\": " + ec.message());
    const tcp::endpoint ep(address, options.port);
    acceptor.open(ep.protocol(), ec);
    if (!ec) acceptor.set_option(tcp::acceptor::reuse_address(true), ec);
    if (!ec) acceptor.bind(ep, ec);
    if (!ec) acceptor.listen(boost::asio::socket_base::max_listen_connections, ec);
    if (ec) throw BusError("cellvisor-canhub: cannot listen on " + where + ": " + ec.message());
    accept();
  }

  void accept();
  void ensure_monitor(const std::string& bus) {
    if (options.bus.log_file.empty() || monitors.contains(bus)) return;
    BusOptions o = options.bus;
    monitors[bus] = open_bus("virtual:" + bus, ex, clock, o);
  }
  void close();

  boost::asio::any_io_executor ex;
  Clock& clock;
  HubOptions options;
  tcp::acceptor acceptor;
  std::set<std::shared_ptr<Session>> sessions;
  std::map<std::string, std::unique_ptr<Bus>> monitors;
  struct Bridge {
    std::unique_ptr<Bus> hub_side;
    std::unique_ptr<Bus> other;
  };
  std::vector<Bridge> bridges;
  bool closed = false;
};

class Hub::Impl::Session : public std::enable_shared_from_this<Session> {
 public:
  Session(std::shared_ptr<Impl> hub, tcp::socket socket)
      : hub_(std::move(hub)), socket_(std::move(socket)), hold_(hub_->clock, hub_->ex) {
    boost::system::error_code ec;
    const auto peer = socket_.remote_endpoint(ec);
    name_ = ec ? std::string("client") : peer.address().to_string() + ":" + std::to_string(peer.port());
  }

  void start() {
    boost::system::error_code ignored;
    socket_.set_option(tcp::no_delay(true), ignored);
    write("< hi >");
    read();
  }

  void close() {
    if (closed_) return;
    closed_ = true;
    hold_.cancel();
    if (bus_) bus_->close();
    boost::system::error_code ignored;
    socket_.close(ignored);
  }

 private:
  enum class Phase { hello, opened, raw };

  void read() {
    socket_.async_read_some(boost::asio::buffer(rbuf_), [self = shared_from_this()](
                                                            const boost::system::error_code& ec, std::size_t n) {
      if (self->closed_) return;
      if (ec) return self->finish(ec == boost::asio::error::eof ? "disconnected" : "read error: " + ec.message());
      try {
        self->reader_.feed(std::string_view(self->rbuf_.data(), n));
        while (auto el = self->reader_.next()) {
          self->handle(socketcand::split(*el));
          if (self->closed_) return;
        }
      } catch (const socketcand::ProtocolError& e) {
        self->hub_->report(self->name_ + ": " + e.what() + "; closing");
        self->write("< error " + sanitized(e.what()) + " >");
        self->close_after_write_ = true;
        return;
      }
      self->read();
    });
  }

  void handle(const socketcand::Element& e) {
    if (e.verb == "echo") return write("< echo >");
    if (e.verb == "open") {
      if (phase_ != Phase::hello) return write("< error bus already open >");
      if (e.args.size() != 1 || !valid_bus_name(e.args[0])) {
        hub_->report(name_ + ": refused to open a bus named \"" + (e.args.empty() ? "" : e.args[0]) + "\"");
        write("< error could not open bus >");
        close_after_write_ = true;
        return;
      }
      bus_name_ = e.args[0];
      hub_->ensure_monitor(bus_name_);
      BusOptions o = hub_->options.bus;
      o.log_file.clear();
      o.receive_own = false;
      bus_ = open_bus("virtual:" + bus_name_, hub_->ex, hub_->clock, o);
      bus_->on_receive([this](const Frame& f) { from_bus(f); });
      phase_ = Phase::opened;
      hub_->report(name_ + ": opened bus " + bus_name_);
      return write("< ok >");
    }
    if (e.verb == "rawmode") {
      if (phase_ == Phase::hello) return write("< error open a bus first >");
      phase_ = Phase::raw;
      holding_ = true;
      write("< ok >", [this] {
        hold_.start_after(kHoldAfterRawmode, [this] {
          holding_ = false;
          for (auto& f : held_) write(std::move(f));
          held_.clear();
        });
      });
      return;
    }
    if (e.verb == "send") {
      if (phase_ == Phase::hello) return write("< error open a bus first >");
      try {
        bus_->send(socketcand::parse_send(e));
      } catch (const std::exception& ex) {
        hub_->report(name_ + ": " + ex.what());
        write("< error " + sanitized(ex.what()) + " >");
      }
      return;
    }
    if (e.verb == "bcmmode" || e.verb == "controlmode" || e.verb == "isotpmode")
      return write("< error cellvisor-canhub supports rawmode only >");
    write("< error unknown command " + sanitized(e.verb) + " >");
  }

  void from_bus(const Frame& f) {
    if (phase_ != Phase::raw || f.error || f.rtr || f.fd) return;  // raw mode carries classic data frames
    std::string text = socketcand::format_frame(f, hub_->clock.to_system(hub_->clock.now()));
    if (holding_) {
      if (held_.size() < kMaxQueuedWrites) held_.push_back(std::move(text));
      return;
    }
    if (wq_.size() >= kMaxQueuedWrites) {
      ++dropped_;
      return;
    }
    write(std::move(text));
  }

  // Each message is its own write: a reply never shares a write with frames.
  void write(std::string text, std::function<void()> then = {}) {
    wq_.push_back(Pending{std::move(text), std::move(then)});
    if (!writing_) write_next();
  }

  void write_next() {
    if (closed_) return;
    if (wq_.empty()) {
      writing_ = false;
      if (close_after_write_) finish("closed after a protocol error");
      return;
    }
    writing_ = true;
    boost::asio::async_write(socket_, boost::asio::buffer(wq_.front().text),
                             [self = shared_from_this()](const boost::system::error_code& ec, std::size_t) {
                               if (self->closed_) return;
                               if (ec) return self->finish("write error: " + ec.message());
                               auto then = std::move(self->wq_.front().then);
                               self->wq_.pop_front();
                               if (then) then();
                               self->write_next();
                             });
  }

  void finish(const std::string& why) {
    if (closed_) return;
    hub_->report(name_ + (bus_name_.empty() ? "" : " on " + bus_name_) + ": " + why +
                 (dropped_ ? " (" + std::to_string(dropped_) + " frames dropped for a slow reader)" : ""));
    close();
    auto hub = hub_;
    hub->sessions.erase(shared_from_this());
  }

  struct Pending {
    std::string text;
    std::function<void()> then;
  };

  std::shared_ptr<Impl> hub_;
  tcp::socket socket_;
  Timer hold_;
  std::string name_;
  std::string bus_name_;
  std::unique_ptr<Bus> bus_;
  socketcand::ElementReader reader_;
  std::array<char, 4096> rbuf_{};
  std::deque<Pending> wq_;
  std::vector<std::string> held_;
  bool writing_ = false;
  bool holding_ = false;
  bool closed_ = false;
  bool close_after_write_ = false;
  std::uint64_t dropped_ = 0;
  Phase phase_ = Phase::hello;
};

void Hub::Impl::accept() {
  acceptor.async_accept([self = shared_from_this()](const boost::system::error_code& ec, tcp::socket socket) {
    if (self->closed) return;
    if (!ec) {
      auto s = std::make_shared<Session>(self, std::move(socket));
      self->sessions.insert(s);
      s->start();
    } else if (ec == boost::asio::error::operation_aborted) {
      return;
    } else {
      self->report("accept: " + ec.message());
    }
    self->accept();
  });
}

void Hub::Impl::close() {
  if (closed) return;
  closed = true;
  boost::system::error_code ignored;
  acceptor.close(ignored);
  for (const auto& s : sessions) s->close();
  sessions.clear();
  bridges.clear();
  monitors.clear();
}

Hub::Hub(boost::asio::any_io_executor ex, Clock& clock, HubOptions options)
    : impl_(std::make_shared<Impl>(std::move(ex), clock, std::move(options))) {
  impl_->listen();
}

Hub::~Hub() { impl_->close(); }

boost::asio::ip::tcp::endpoint Hub::local_endpoint() const {
  boost::system::error_code ec;
  return impl_->acceptor.local_endpoint(ec);
}

void Hub::bridge(const std::string& hub_bus, const std::string& uri) {
  if (!valid_bus_name(hub_bus)) throw BusError("cellvisor-canhub: bridge: \"" + hub_bus + "\" is not a bus name");
  impl_->ensure_monitor(hub_bus);
  BusOptions o = impl_->options.bus;
  o.log_file.clear();
  o.receive_own = false;
  Impl::Bridge b;
  b.other = open_bus(uri, impl_->ex, impl_->clock, o);
  b.hub_side = open_bus("virtual:" + hub_bus, impl_->ex, impl_->clock, o);
  Bus* other = b.other.get();
  Bus* hub_side = b.hub_side.get();
  hub_side->on_receive([other](const Frame& f) {
    if (!f.error) other->send(f);
  });
  other->on_receive([hub_side](const Frame& f) {
    if (!f.error) hub_side->send(f);
  });
  std::weak_ptr<Impl> weak = impl_;
  other->on_state([weak, hub_bus, uri](BusState s, const std::string& detail) {
    if (auto i = weak.lock())
      i->report("bridge " + hub_bus + "=" + uri + ": " + to_string(s) + (detail.empty() ? "" : " (" + detail + ")"));
  });
  impl_->bridges.push_back(std::move(b));
}

std::size_t Hub::clients() const { return impl_->sessions.size(); }

void Hub::close() { impl_->close(); }

}  // namespace cellvisor::can
