// socketcan:<ifname> — a CAN_RAW socket under Asio. Error frames are always subscribed: they
// are how the kernel tells of error-passive and bus-off. The socket is kept through bus-off and
// interface restarts; the state turns active again when the controller says so or frames flow.
#include <linux/can.h>
#include <linux/can/error.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <sys/socket.h>
#include <unistd.h>

#include <boost/asio/posix/stream_descriptor.hpp>
#include <boost/asio/post.hpp>
#include <cerrno>
#include <cstring>
#include <deque>

#include "backends.hpp"

#ifndef CAN_ERR_CRTL_ACTIVE
#define CAN_ERR_CRTL_ACTIVE 0x40
#endif
#ifndef CAN_ERR_CNT
#define CAN_ERR_CNT 0x00000200U
#endif

namespace cellvisor::can::detail {
namespace {

constexpr Duration kBufferFullRetry = std::chrono::milliseconds(1);
constexpr Duration kReadErrorRetry = std::chrono::milliseconds(100);

Frame from_kernel(const canfd_frame& k, bool fd) {
  Frame f;
  if ((k.can_id & CAN_ERR_FLAG) != 0) {
    f.error = true;
    f.id = k.can_id & CAN_ERR_MASK;
  } else if ((k.can_id & CAN_EFF_FLAG) != 0) {
    f.extended = true;
    f.id = k.can_id & CAN_EFF_MASK;
  } else {
    f.id = k.can_id & CAN_SFF_MASK;
  }
  f.rtr = (k.can_id & CAN_RTR_FLAG) != 0;
  f.fd = fd;
  f.len = std::min<std::uint8_t>(k.len, fd ? 64 : 8);
  if (!f.rtr) std::memcpy(f.data.data(), k.data, f.len);
  return f;
}

canfd_frame to_kernel(const Frame& f) {
  canfd_frame k{};
  k.can_id = f.id;
  if (f.error)
    k.can_id = (f.id & CAN_ERR_MASK) | CAN_ERR_FLAG;
  else if (f.extended)
    k.can_id |= CAN_EFF_FLAG;
  if (f.rtr) k.can_id |= CAN_RTR_FLAG;
  k.len = f.len;
  if (!f.rtr) std::memcpy(k.data, f.data.data(), std::min<std::size_t>(f.len, sizeof k.data));
  return k;
}

std::string errno_text(int e) { return std::strerror(e); }

class SocketcanLink : public std::enable_shared_from_this<SocketcanLink> {
 public:
  SocketcanLink(std::string uri, std::string ifname, boost::asio::any_io_executor ex, Clock& clock,
                const BusOptions& options)
      : uri_(std::move(uri)), ifname_(std::move(ifname)), options_(options),
        sd_(ex), retry_write_(clock, ex), retry_read_(clock, ex) {
    const int fd = ::socket(PF_CAN, SOCK_RAW | SOCK_CLOEXEC, CAN_RAW);
    if (fd < 0) {
      const int e = errno;
      throw BusError(uri_ + ": cannot open a CAN_RAW socket: " + errno_text(e) +
                     (e == EAFNOSUPPORT ? " (this kernel has no SocketCAN; load the can and can-raw modules)" : ""));
    }
    auto fail = [&](const std::string& why) {
      const int e = errno;
      ::close(fd);
      throw BusError(uri_ + ": " + why + ": " + errno_text(e));
    };
    const unsigned index = ::if_nametoindex(ifname_.c_str());
    if (index == 0) fail("no CAN interface \"" + ifname_ + "\"");
    const can_err_mask_t err_mask = CAN_ERR_MASK;
    if (::setsockopt(fd, SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &err_mask, sizeof err_mask) < 0)
      fail("cannot subscribe to error frames");
    const int on = 1;
    // FD frames are optional: an older kernel or a classic-only interface still works.
    fd_enabled_ = ::setsockopt(fd, SOL_CAN_RAW, CAN_RAW_FD_FRAMES, &on, sizeof on) == 0;
    if (options_.receive_own && ::setsockopt(fd, SOL_CAN_RAW, CAN_RAW_RECV_OWN_MSGS, &on, sizeof on) < 0)
      fail("cannot enable CAN_RAW_RECV_OWN_MSGS");
    if (!options_.filters.empty()) {
      std::vector<can_filter> kf;
      for (const auto& flt : options_.filters) {
        can_filter k{};
        k.can_id = (flt.id & (flt.extended ? CAN_EFF_MASK : CAN_SFF_MASK)) | (flt.extended ? CAN_EFF_FLAG : 0U);
        if (flt.invert) k.can_id |= CAN_INV_FILTER;
        k.can_mask = (flt.mask & (flt.extended ? CAN_EFF_MASK : CAN_SFF_MASK)) | CAN_EFF_FLAG;
        kf.push_back(k);
      }
      if (::setsockopt(fd, SOL_CAN_RAW, CAN_RAW_FILTER, kf.data(), static_cast<socklen_t>(kf.size() * sizeof(can_filter))) < 0)
        fail("cannot set receive filters");
    }
    if (options_.receive_buffer > 0 &&
        ::setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &options_.receive_buffer, sizeof options_.receive_buffer) < 0)
      fail("cannot set SO_RCVBUF to " + std::to_string(options_.receive_buffer));
    sockaddr_can addr{};
    addr.can_family = AF_CAN;
    addr.can_ifindex = static_cast<int>(index);
    if (::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) < 0) fail("cannot bind to " + ifname_);
    sd_.assign(fd);
    core_.set_state(BusState::active, "");
  }

  void start() { read(); }

  void send(const Frame& f) {
    check_frame(uri_, f);
    if (closed_) {
      ++core_.stats.tx_dropped;
      return;
    }
    if (f.fd && !fd_enabled_) throw BusError(uri_ + ": cannot send " + to_string(f) + ": the socket has no CAN FD");
    if (wq_.size() >= options_.tx_queue_length) {
      ++core_.stats.tx_dropped;
      return;
    }
    wq_.push_back(f);
    if (!writing_) write_next();
  }

  void close() {
    if (closed_) return;
    closed_ = true;
    retry_write_.cancel();
    retry_read_.cancel();
    boost::system::error_code ignored;
    sd_.close(ignored);
    core_.set_state(BusState::disconnected, "closed");
    core_.clear_handlers();
  }

  BusCore core_;
  const std::string uri_;

 private:
  void read() {
    sd_.async_read_some(boost::asio::buffer(&rx_, sizeof rx_),
                        [self = shared_from_this()](const boost::system::error_code& ec, std::size_t n) {
                          if (self->closed_) return;
                          if (ec) return self->read_failed(ec);
                          if (n == CAN_MTU || n == CANFD_MTU) self->received(from_kernel(self->rx_, n == CANFD_MTU));
                          if (!self->closed_) self->read();
                        });
  }

  void read_failed(const boost::system::error_code& ec) {
    if (ec == boost::asio::error::operation_aborted) return;
    ++core_.stats.errors;
    core_.set_state(BusState::disconnected, uri_ + ": " + (ec.value() == ENETDOWN ? std::string("interface is down")
                                                                                   : "read: " + ec.message()));
    // Keep the socket: the kernel reports the interface going down once, then frames flow
    // again when it is back up.
    retry_read_.start_after(kReadErrorRetry, [this] { read(); });
  }

  void received(const Frame& f) {
    if (f.error) {
      ++core_.stats.errors;
      controller_report(f);
    } else if (core_.state() == BusState::bus_off || core_.state() == BusState::disconnected) {
      core_.set_state(BusState::active, uri_ + ": frames flow again");
    }
    core_.deliver(f);
  }

  void controller_report(const Frame& f) {
    std::string counters;
    if ((f.id & CAN_ERR_CNT) != 0)
      counters = " (tx errors " + std::to_string(f.data[6]) + ", rx errors " + std::to_string(f.data[7]) + ")";
    if ((f.id & CAN_ERR_BUSOFF) != 0) {
      core_.set_state(BusState::bus_off, uri_ + ": controller is bus-off" + counters);
      return;
    }
    if ((f.id & CAN_ERR_RESTARTED) != 0) {
      core_.set_state(BusState::active, uri_ + ": controller restarted after bus-off");
      return;
    }
    if ((f.id & CAN_ERR_CRTL) != 0) {
      const std::uint8_t c = f.data[1];
      if ((c & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE)) != 0)
        core_.set_state(BusState::error_passive, uri_ + ": controller is error-passive" + counters);
      else if ((c & (CAN_ERR_CRTL_RX_WARNING | CAN_ERR_CRTL_TX_WARNING)) != 0)
        core_.set_state(BusState::error_warning, uri_ + ": controller reached the error warning level" + counters);
      else if ((c & CAN_ERR_CRTL_ACTIVE) != 0)
        core_.set_state(BusState::active, uri_ + ": controller is error-active again" + counters);
    }
  }

  void write_next() {
    if (wq_.empty() || closed_) {
      writing_ = false;
      return;
    }
    writing_ = true;
    tx_ = to_kernel(wq_.front());
    const std::size_t size = wq_.front().fd ? CANFD_MTU : CAN_MTU;
    sd_.async_write_some(boost::asio::buffer(&tx_, size), [self = shared_from_this()](
                                                              const boost::system::error_code& ec, std::size_t) {
      if (self->closed_) return;
      if (ec == boost::asio::error::operation_aborted) return;
      if (ec.value() == ENOBUFS) {
        // The interface's queue is full: wait for it to drain rather than lose the frame.
        self->retry_write_.start_after(kBufferFullRetry, [s = self.get()] { s->write_next(); });
        return;
      }
      if (ec) {
        ++self->core_.stats.tx_dropped;
        ++self->core_.stats.errors;
        if (ec.value() == ENETDOWN)
          self->core_.set_state(BusState::disconnected, self->uri_ + ": interface is down");
      } else {
        ++self->core_.stats.tx_frames;
        if (self->core_.state() == BusState::disconnected || self->core_.state() == BusState::bus_off)
          self->core_.set_state(BusState::active, self->uri_ + ": frames flow again");
      }
      self->wq_.pop_front();
      self->write_next();
    });
  }

  std::string ifname_;
  BusOptions options_;
  boost::asio::posix::stream_descriptor sd_;
  Timer retry_write_;
  Timer retry_read_;
  canfd_frame rx_{};
  canfd_frame tx_{};
  std::deque<Frame> wq_;
  bool writing_ = false;
  bool closed_ = false;
  bool fd_enabled_ = false;
};

class SocketcanBus final : public Bus {
 public:
  explicit SocketcanBus(std::shared_ptr<SocketcanLink> l) : l_(std::move(l)) { l_->start(); }
  ~SocketcanBus() override { l_->close(); }
  const std::string& uri() const override { return l_->uri_; }
  void send(const Frame& frame) override { l_->send(frame); }
  void on_receive(ReceiveHandler handler) override { l_->core_.add_receiver(std::move(handler)); }
  void on_state(StateHandler handler) override { l_->core_.add_state_handler(std::move(handler)); }
  BusState state() const override { return l_->core_.state(); }
  std::string state_detail() const override { return l_->core_.detail(); }
  BusStatistics statistics() const override { return l_->core_.stats; }
  void close() override { l_->close(); }

 private:
  std::shared_ptr<SocketcanLink> l_;
};

}  // namespace

std::unique_ptr<Bus> open_socketcan(std::string uri, std::string ifname, boost::asio::any_io_executor ex,
                                    Clock& clock, const BusOptions& options) {
  return std::make_unique<SocketcanBus>(
      std::make_shared<SocketcanLink>(std::move(uri), std::move(ifname), std::move(ex), clock, options));
}

}  // namespace cellvisor::can::detail
