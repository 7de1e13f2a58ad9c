// Fuzz target: a socketcand byte stream cut at arbitrary points, as the client and the hub
// read it. Every send or frame element that parses must format back to the same frame.
#include <cellvisor/can/socketcand.hpp>
#include <chrono>
#include <cstdint>
#include <cstdlib>
#include <string_view>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace cellvisor::can;
  using namespace cellvisor::can::socketcand;
  if (size == 0) return 0;
  // The first byte chooses where the stream is split into two reads.
  const std::size_t cut = size > 1 ? data[0] % size : 0;
  const std::string_view all(reinterpret_cast<const char*>(data) + 1, size - 1);
  ElementReader reader(256);
  try {
    reader.feed(all.substr(0, std::min(cut, all.size())));
    if (cut < all.size()) reader.feed(all.substr(cut));
  } catch (const ProtocolError&) {
  }
  while (auto el = reader.next()) {
    const Element e = split(*el);
    try {
      if (e.verb == "send") {
        const Frame f = parse_send(e);
        ElementReader r2;
        r2.feed(format_send(f));
        if (!(parse_send(split(*r2.next())) == f)) std::abort();
      } else if (e.verb == "frame") {
        const TimedFrame tf = parse_frame_element(e);
        ElementReader r2;
        r2.feed(format_frame(tf.frame, std::chrono::time_point_cast<std::chrono::microseconds>(tf.time)));
        if (!(parse_frame_element(split(*r2.next())).frame == tf.frame)) std::abort();
      }
    } catch (const ProtocolError&) {
    }
  }
  return 0;
}
