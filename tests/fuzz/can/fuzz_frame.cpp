// Fuzz target: candump frame text and candump log lines. Whatever parses must print back to a
// text that parses to the same frame, and every frame must have a sane bit count.
#include <cellvisor/can/bus.hpp>
#include <cellvisor/can/log.hpp>
#include <cstdint>
#include <cstdlib>
#include <string_view>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  using namespace cellvisor::can;
  try {
    const Frame f = parse_frame(text);
    const Frame again = parse_frame(to_string(f));
    if (!(again == f)) std::abort();
    const auto exact = frame_bits(f, BitStuffing::exact);
    if (exact < frame_bits(f, BitStuffing::none) || exact > frame_bits(f, BitStuffing::worst_case)) std::abort();
  } catch (const std::invalid_argument&) {
  }
  try {
    const LogRecord r = parse_log_line(text);
    const LogRecord again = parse_log_line(format_log_line(r));
    if (!(again.frame == r.frame) || again.interface != r.interface || again.time != r.time) std::abort();
  } catch (const std::invalid_argument&) {
  }
  return 0;
}
