// bench_api_load: N connections, each keeping P requests in flight, for a few seconds; prints
// requests/s and latency percentiles. The request is a cell.state line, or with --redis an
// inline PING, so the same client measures both servers the same way.
//   bench_api_load --port 7450 --connections 50 --depth 1 --seconds 3 [--token T] [--redis]
#include <utility>  // before Asio: Boost 1.74 awaitable.hpp uses std::exchange without it

#include <boost/asio.hpp>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <deque>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

namespace asio = boost::asio;
using tcp = asio::ip::tcp;
using Clock = std::chrono::steady_clock;

namespace {

struct Settings {
  std::string host = "127.0.0.1";
  unsigned short port = 7450;
  int connections = 50;
  int depth = 1;
  double seconds = 3;
  double warmup = 0.5;
  std::string token;
  bool redis = false;
};

struct Stats {
  std::vector<std::uint32_t> latencies_ns;
  std::uint64_t done = 0;
  bool measuring = false;
  bool stopping = false;
  std::uint64_t errors = 0;
};

class Conn : public std::enable_shared_from_this<Conn> {
 public:
  Conn(asio::io_context& io, const Settings& s, Stats& st) : socket_(io), s_(s), st_(st) {
    request_ = s.redis ? std::string("PING\r\n") : std::string(R"({"jsonrpc":"2.0","id":1,"method":"cell.state"})") + "\n";
  }
  void start(const tcp::endpoint& ep) {
    socket_.connect(ep);
    socket_.set_option(tcp::no_delay(true));
    if (!s_.token.empty() && !s_.redis) {
      const std::string login = R"({"jsonrpc":"2.0","id":0,"method":"session.login","params":{"token":")" + s_.token + "\"}}\n";
      asio::write(socket_, asio::buffer(login));
      asio::read_until(socket_, asio::dynamic_buffer(in_), '\n');
      in_.erase(0, in_.find('\n') + 1);
    }
    for (int i = 0; i < s_.depth; ++i) send();
    read();
  }

 private:
  void send() {
    sent_.push_back(Clock::now());
    out_ += request_;
    if (!writing_) write();
  }
  void write() {
    writing_ = true;
    wbuf_.swap(out_);
    out_.clear();
    asio::async_write(socket_, asio::buffer(wbuf_), [self = shared_from_this()](boost::system::error_code ec, std::size_t) {
      self->writing_ = false;
      if (ec) return;
      if (!self->out_.empty()) self->write();
    });
  }
  void read() {
    socket_.async_read_some(asio::buffer(rbuf_), [self = shared_from_this()](boost::system::error_code ec, std::size_t n) {
      if (ec) {
        ++self->st_.errors;
        return;
      }
      self->in_.append(self->rbuf_, n);
      std::size_t pos = 0, nl;
      const auto now = Clock::now();
      while ((nl = self->in_.find('\n', pos)) != std::string::npos) {
        if (self->in_.compare(pos, 7, R"({"jsonr)") != 0 && self->in_.compare(pos, 5, "+PONG") != 0) ++self->st_.errors;
        pos = nl + 1;
        if (self->sent_.empty()) continue;
        if (self->st_.measuring) {
          self->st_.latencies_ns.push_back(static_cast<std::uint32_t>(
              std::min<long long>(std::chrono::duration_cast<std::chrono::nanoseconds>(now - self->sent_.front()).count(),
                                  UINT32_MAX)));
          ++self->st_.done;
        }
        self->sent_.pop_front();
        if (!self->st_.stopping) self->send();
      }
      self->in_.erase(0, pos);
      if (!self->st_.stopping || !self->sent_.empty()) self->read();
    });
  }

  tcp::socket socket_;
  const Settings& s_;
  Stats& st_;
  std::string request_, out_, wbuf_, in_;
  char rbuf_[65536];
  std::deque<Clock::time_point> sent_;
  bool writing_ = false;
};

}  // namespace

int main(int argc, char** argv) {
  Settings s;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::cerr << "bench_api_load: " << a << " needs a value\n";
        std::exit(64);
      }
      return argv[++i];
    };
    if (a == "--host") s.host = next();
    else if (a == "--port") s.port = static_cast<unsigned short>(std::stoi(next()));
    else if (a == "--connections") s.connections = std::stoi(next());
    else if (a == "--depth") s.depth = std::stoi(next());
    else if (a == "--seconds") s.seconds = std::stod(next());
    else if (a == "--token") s.token = next();
    else if (a == "--redis") s.redis = true;
    else {
      std::cerr << "usage: bench_api_load [--host H] [--port P] [--connections N] [--depth D] [--seconds S] "
                   "[--token T] [--redis]\n";
      return 64;
    }
  }
  asio::io_context io;
  Stats st;
  st.latencies_ns.reserve(4'000'000);
  const tcp::endpoint ep(asio::ip::make_address(s.host), s.port);
  std::vector<std::shared_ptr<Conn>> conns;
  try {
    for (int i = 0; i < s.connections; ++i) {
      conns.push_back(std::make_shared<Conn>(io, s, st));
      conns.back()->start(ep);
    }
  } catch (const std::exception& e) {
    std::cerr << "bench_api_load: cannot connect to " << s.host << ":" << s.port << ": " << e.what() << "\n";
    return 3;
  }
  asio::steady_timer t(io);
  Clock::time_point begin;
  t.expires_after(std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s.warmup)));
  t.async_wait([&](boost::system::error_code) {
    st.measuring = true;
    begin = Clock::now();
    t.expires_after(std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s.seconds)));
    t.async_wait([&](boost::system::error_code) {
      st.measuring = false;
      st.stopping = true;
    });
  });
  io.run_for(std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s.warmup + s.seconds + 5)));
  const double elapsed = s.seconds;
  auto& l = st.latencies_ns;
  std::sort(l.begin(), l.end());
  auto pct = [&](double p) { return l.empty() ? 0.0 : l[std::min(l.size() - 1, static_cast<std::size_t>(p * l.size()))] / 1000.0; };
  std::printf("bench_api_load target=%s connections=%d depth=%d requests=%llu rps=%.0f p50_us=%.1f p99_us=%.1f "
              "max_us=%.1f errors=%llu\n",
              s.redis ? "redis-ping" : "cellvisord-cell.state", s.connections, s.depth,
              static_cast<unsigned long long>(st.done), static_cast<double>(st.done) / elapsed, pct(0.50), pct(0.99),
              l.empty() ? 0.0 : l.back() / 1000.0, static_cast<unsigned long long>(st.errors));
  return st.errors == 0 ? 0 : 1;
}
