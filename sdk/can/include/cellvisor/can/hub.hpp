// A server of socketcand's raw-mode protocol whose buses are virtual wires: every frame a
// client sends goes to every other client of that bus. It is how several processes, and
// tools such as python-can's socketcand interface, share one simulated bus. A hub bus can be
// bridged to any other bus (a SocketCAN interface, typically).
#pragma once

#include <boost/asio/any_io_executor.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <cellvisor/can/bus.hpp>
#include <cellvisor/clock.hpp>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>

namespace cellvisor::can {

struct HubOptions {
  std::string host = "127.0.0.1";
  std::uint16_t port = 29536;  // 0 picks a free port; see Hub::local_endpoint()
  // Options of the hub's wires: bitrate 0 (the default here) forwards at once, a bit rate
  // turns the timing model on; log_file logs every frame of every hub bus once.
  BusOptions bus = BusOptions{.bitrate = 0};
  // Called with what happens (clients coming and going, bridge state, protocol errors).
  std::function<void(const std::string&)> report{};
};

class Hub {
 public:
  // Binds and listens at once; throws BusError naming the address and the reason.
  Hub(boost::asio::any_io_executor ex, Clock& clock, HubOptions options);
  ~Hub();
  Hub(const Hub&) = delete;
  Hub& operator=(const Hub&) = delete;

  boost::asio::ip::tcp::endpoint local_endpoint() const;
  // Joins hub bus `hub_bus` and the bus at `uri` both ways; throws BusError if it cannot open.
  void bridge(const std::string& hub_bus, const std::string& uri);
  std::size_t clients() const;
  void close();

  struct Impl;

 private:
  std::shared_ptr<Impl> impl_;
};

}  // namespace cellvisor::can
