// What the backends share: the bookkeeping every Bus does, and the constructors open_bus uses.
#pragma once

#include <cellvisor/can/bus.hpp>
#include <memory>
#include <string>
#include <vector>

namespace cellvisor::can::detail {

// Receivers, state and its observers, statistics: the part of a Bus that is the same in
// every backend. Handlers are called in the order they were added, and may add handlers.
class BusCore {
 public:
  void add_receiver(Bus::ReceiveHandler h) { receivers_.push_back(std::move(h)); }
  void add_state_handler(Bus::StateHandler h) { state_handlers_.push_back(std::move(h)); }
  void deliver(const Frame& f) {
    ++stats.rx_frames;
    for (std::size_t i = 0; i < receivers_.size(); ++i) receivers_[i](f);
  }
  // Observers hear of changes only, so a flapping link does not flood them with repeats.
  void set_state(BusState s, const std::string& detail) {
    detail_ = detail;
    if (s == state_) return;
    state_ = s;
    for (std::size_t i = 0; i < state_handlers_.size(); ++i) state_handlers_[i](s, detail);
  }
  BusState state() const { return state_; }
  const std::string& detail() const { return detail_; }
  void clear_handlers() {
    receivers_.clear();
    state_handlers_.clear();
  }

  BusStatistics stats;

 private:
  std::vector<Bus::ReceiveHandler> receivers_;
  std::vector<Bus::StateHandler> state_handlers_;
  BusState state_ = BusState::disconnected;
  std::string detail_;
};

// Throws BusError "<uri>: <why>" unless the frame can go on a wire.
void check_frame(const std::string& uri, const Frame& f);

std::unique_ptr<Bus> open_virtual(std::string uri, std::string name, boost::asio::any_io_executor ex,
                                  Clock& clock, const BusOptions& options);
std::unique_ptr<Bus> open_socketcan(std::string uri, std::string ifname, boost::asio::any_io_executor ex,
                                    Clock& clock, const BusOptions& options);
std::unique_ptr<Bus> open_socketcand(std::string uri, std::string host, std::string port, std::string bus,
                                     boost::asio::any_io_executor ex, Clock& clock, const BusOptions& options);
// Wraps a bus so every frame it sends and receives goes to a candump log, named iface there.
std::unique_ptr<Bus> with_log(std::unique_ptr<Bus> bus, std::string iface, Clock& clock,
                              const std::string& path);

}  // namespace cellvisor::can::detail
