// The socketcand protocol in raw mode, the pieces both the client backend and the hub use:
// "< hi >", "< open BUS >", "< rawmode >", "< ok >", "< send ID DLC B0 B1 ... >",
// "< frame ID SEC.USEC DATA >", "< error TEXT >", "< echo >". An identifier of 8 hex digits is
// 29-bit; frame data is contiguous hex.
#pragma once

#include <cellvisor/can/bus.hpp>
#include <chrono>
#include <deque>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace cellvisor::can::socketcand {

class ProtocolError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Cuts a TCP byte stream into elements. Whitespace between elements is skipped; anything else
// outside "< >", or an element longer than max_element, throws ProtocolError.
class ElementReader {
 public:
  explicit ElementReader(std::size_t max_element = 512) : max_(max_element) {}
  void feed(std::string_view bytes);
  // The inside of the next complete element, trimmed ("frame 123 1.000000 11"), if any.
  std::optional<std::string> next();
  void reset();

 private:
  std::size_t max_;
  bool inside_ = false;
  std::string current_;
  std::deque<std::string> ready_;
};

struct Element {
  std::string verb;
  std::vector<std::string> args;
};
// Splits an element's inside at whitespace: verb first, then the arguments.
Element split(std::string_view inside);

std::string format_send(const Frame& f);  // "< send 123 2 11 22 >"
std::string format_frame(const Frame& f, std::chrono::system_clock::time_point t);  // "< frame 123 1.000000 1122 >"

// A "send" element's frame; throws ProtocolError naming what is wrong.
Frame parse_send(const Element& e);
struct TimedFrame {
  Frame frame;
  std::chrono::system_clock::time_point time;
};
// A "frame" element's frame and time stamp; throws ProtocolError naming what is wrong.
TimedFrame parse_frame_element(const Element& e);

}  // namespace cellvisor::can::socketcand
