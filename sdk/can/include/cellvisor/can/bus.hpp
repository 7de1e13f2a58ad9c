// CAN frames and buses. A Bus lives on one executor (the device's strand); every handler it
// calls runs there. Backends are chosen by URI: socketcan:<ifname>, virtual:<name>,
// socketcand:<host>:<port>/<bus>.
#pragma once

#include <array>
#include <boost/asio/any_io_executor.hpp>
#include <cellvisor/clock.hpp>
#include <cstdint>
#include <cstddef>
#include <functional>
#include <initializer_list>
#include <memory>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace cellvisor::can {

struct Frame {
  std::uint32_t id = 0;     // 11-bit unless extended
  bool extended = false;    // 29-bit identifier
  bool rtr = false;         // remote transmission request
  bool error = false;       // error frame (id carries the CAN_ERR_* class bits)
  bool fd = false;          // CAN FD (len up to 64)
  std::uint8_t len = 0;     // data length in bytes
  std::array<std::uint8_t, 64> data{};

  friend bool operator==(const Frame& a, const Frame& b);
};

// candump's compact form: "601#4041600000000000", "12345678#", "123#R".
std::string to_string(const Frame& f);
// Parses that form back; throws std::invalid_argument naming what is wrong.
Frame parse_frame(std::string_view text);

// A classic data frame with the given payload (at most 8 bytes; throws std::invalid_argument).
Frame make_frame(std::uint32_t id, std::initializer_list<std::uint8_t> data, bool extended = false);

// How the bit-rate model counts stuff bits: exact computes the frame's real bit stream (CRC
// included) and counts the stuff bits it gets; worst_case assumes a stuff bit every four
// bits after the first five; none ignores stuffing. CAN FD frames are always counted as a
// worst-case estimate at the nominal bit rate (no separate data-phase rate).
enum class BitStuffing { exact, worst_case, none };

// Bits a frame occupies on the wire, from start of frame to the end of the interframe space
// (3 bits). An error frame counts as an error flag with its delimiter (14 bits) plus 3.
std::uint32_t frame_bits(const Frame& f, BitStuffing stuffing = BitStuffing::exact);

// An acceptance filter with SocketCAN's meaning: a frame passes when
// (frame.id & mask) == (id & mask) and its format (11/29 bit) is the filter's; invert turns
// that around. With several filters a frame passes if any does; with none every frame does.
// Error frames are not filtered.
struct Filter {
  std::uint32_t id = 0;
  std::uint32_t mask = 0;
  bool extended = false;
  bool invert = false;
};
bool passes(const std::vector<Filter>& filters, const Frame& f);

enum class BusState { active, error_warning, error_passive, bus_off, disconnected };
const char* to_string(BusState s);

struct BusStatistics {
  std::uint64_t tx_frames = 0;
  std::uint64_t rx_frames = 0;
  std::uint64_t tx_dropped = 0;
  std::uint64_t errors = 0;
  double load = 0.0;  // fraction of the bit rate in use over the last second, where known
  std::uint64_t tx_bits = 0;  // bits of the frames this bus sent, where the timing model counts them
};

class BusError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class Bus {
 public:
  using ReceiveHandler = std::function<void(const Frame&)>;
  using StateHandler = std::function<void(BusState, const std::string& detail)>;

  virtual ~Bus() = default;
  virtual const std::string& uri() const = 0;
  // Queues a frame for sending; never blocks. Failures show up in state() and statistics().
  virtual void send(const Frame& frame) = 0;
  // Adds a receiver; every received frame goes to every receiver in the order they were added.
  virtual void on_receive(ReceiveHandler handler) = 0;
  virtual void on_state(StateHandler handler) = 0;
  virtual BusState state() const = 0;
  // Why the bus is in its state, in words ("...: cannot connect to 127.0.0.1:29536: Connection
  // refused; reconnecting in 0.4 s"), kept up to date even while the state stays the same.
  virtual std::string state_detail() const { return {}; }
  virtual BusStatistics statistics() const = 0;
  virtual void close() = 0;
};

struct BusOptions {
  bool receive_own = false;         // deliver a sender's own frames back to it
  std::uint32_t bitrate = 1'000'000; // for the virtual bus's timing model; 0 disables the model
  std::string log_file{};           // if set, every frame sent and received in candump log format
  BitStuffing stuffing = BitStuffing::exact;  // how the virtual bus's timing model counts bits
  std::vector<Filter> filters{};    // receive filters (in the kernel for socketcan:, else here)
  int receive_buffer = 0;           // socketcan: SO_RCVBUF in bytes; 0 keeps the kernel's default
  std::size_t tx_queue_length = 1024;  // frames waiting to be sent before new ones are dropped
};

// Opens a bus by URI; throws BusError with the URI and the reason.
std::unique_ptr<Bus> open_bus(std::string_view uri, boost::asio::any_io_executor ex, Clock& clock,
                              const BusOptions& options = {});

}  // namespace cellvisor::can
