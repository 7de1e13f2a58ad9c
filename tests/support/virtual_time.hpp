// Runs a test's event loop in virtual time until a condition holds.
#pragma once

#include <boost/asio/io_context.hpp>
#include <cellvisor/clocks.hpp>
#include <functional>
#include <optional>

namespace cellvisor::test {

// Every ready handler first (pred is checked after each), then the clock jumps to the next
// deadline. False once `deadline` has passed with pred still false; pred() when nothing is
// left to run.
inline bool run_virtual_until(boost::asio::io_context& io, VirtualClock& clock, const std::function<bool()>& pred,
                              std::optional<TimePoint> deadline = std::nullopt) {
  for (;;) {
    if (io.stopped()) io.restart();  // poll() stops the context whenever it runs out of work
    while (io.poll() > 0) {
      if (pred()) return true;
    }
    if (pred()) return true;
    if (deadline && clock.now() >= *deadline) return false;
    if (!clock.advance()) return pred();
  }
}

}  // namespace cellvisor::test
