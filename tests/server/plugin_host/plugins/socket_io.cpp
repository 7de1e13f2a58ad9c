// A device that does its own asynchronous I/O with Boost.Asio on the executor the supervisor
// gives it, as a CAN or network driver does: a TCP connection read with async_read_some and a
// steady_timer as the deadline of each read. It exists to run Asio's reactor code compiled
// into a plugin under the supervisor's io_context (see plugin.hpp on Asio's per-thread state).
#include <array>
#include <boost/asio/connect.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/steady_timer.hpp>
#include <cellvisor/plugin.hpp>
#include <memory>
#include <optional>

namespace asio = boost::asio;
using cellvisor::Json;

namespace {

class TcpReader : public cellvisor::Device {
 public:
  static Json settings_schema() {
    return {{"type", "object"},
            {"required", {"port"}},
            {"properties", {{"port", {{"type", "integer"}, {"minimum", 1}, {"maximum", 65535}}}}}};
  }
  void configure(const Json& config, cellvisor::DeviceContext& ctx) override {
    ctx_ = &ctx;
    if (ctx.clock().is_virtual())
      throw cellvisor::ConfigError("", "tcp_reader reads a real socket and runs in real time only");
    port_ = config.at("port").get<unsigned short>();
  }

  void activate() override {
    socket_.emplace(ctx_->executor());
    timer_.emplace(ctx_->executor());
    // A blocking connect is fine here: activation may take its time, and the peer is local.
    socket_->connect(asio::ip::tcp::endpoint(asio::ip::make_address("127.0.0.1"), port_));
  }
  void deactivate() override {
    if (socket_) socket_->close();
    socket_.reset();
    timer_.reset();
  }

  cellvisor::DeviceDescription describe() const override {
    return {"tcp_reader",
            {{"read",
              "reads `bytes` bytes from the connection within `within_s` seconds",
              {{"type", "object"},
               {"required", {"bytes"}},
               {"properties",
                {{"bytes", {{"type", "integer"}, {"minimum", 1}, {"maximum", 65536}}},
                 {"within_s", {{"type", "number"}, {"exclusiveMinimum", 0}}}}}}}},
            {}};
  }

  void execute(cellvisor::Instruction i, cellvisor::Completion done) override {
    if (running_) return done(cellvisor::Outcome::failure("busy", "a read is running"));
    running_ = std::make_shared<Read>();
    running_->id = i.id;
    running_->wanted = i.args["bytes"].get<std::size_t>();
    running_->done = std::move(done);
    timer_->expires_after(std::chrono::duration_cast<asio::steady_timer::duration>(
        std::chrono::duration<double>(i.args.value("within_s", 5.0))));
    timer_->async_wait([this, r = running_](const boost::system::error_code& ec) {
      if (ec || r != running_) return;
      finish(cellvisor::Outcome::failure("timeout", "fewer bytes than asked for arrived in time"));
    });
    read_more(running_);
  }
  void cancel(cellvisor::InstructionId id) override {
    if (running_ && running_->id == id)
      finish(cellvisor::Outcome::failure("cancelled", "the read was cancelled"));
  }
  void emergency_stop() override {
    if (running_) finish(cellvisor::Outcome::failure("emergency_stop", "emergency stop"));
  }
  Json status() const override { return {{"bytes_read", total_}}; }

 private:
  struct Read {
    cellvisor::InstructionId id = 0;
    std::size_t wanted = 0, got = 0;
    cellvisor::Completion done;
  };

  void read_more(const std::shared_ptr<Read>& r) {
    socket_->async_read_some(asio::buffer(buffer_),
                             [this, r](const boost::system::error_code& ec, std::size_t n) {
                               if (r != running_) return;
                               if (ec)
                                 return finish(cellvisor::Outcome::failure("io", ec.message()));
                               r->got += n;
                               total_ += n;
                               if (r->got >= r->wanted)
                                 return finish(cellvisor::Outcome::success({{"bytes", r->got}}));
                               read_more(r);
                             });
  }
  void finish(cellvisor::Outcome o) {
    auto r = std::move(running_);
    timer_->cancel();
    r->done(std::move(o));
  }

  cellvisor::DeviceContext* ctx_ = nullptr;
  unsigned short port_ = 0;
  std::optional<asio::ip::tcp::socket> socket_;
  std::optional<asio::steady_timer> timer_;
  std::shared_ptr<Read> running_;
  std::array<char, 512> buffer_{};
  std::uint64_t total_ = 0;
};

}  // namespace

CELLVISOR_PLUGIN("test_socket_io", "1.0.0", CELLVISOR_DEVICE_TYPE("tcp_reader", TcpReader))
