#include "backends.hpp"

namespace cellvisor::can {
namespace detail {

void check_frame(const std::string& uri, const Frame& f) {
  auto fail = [&](const std::string& why) { throw BusError(uri + ": cannot send " + to_string(f) + ": " + why); };
  if (f.error) return;
  if (f.extended ? f.id > 0x1FFFFFFFU : f.id > 0x7FFU)
    fail(std::string(f.extended ? "29" : "11") + "-bit identifier out of range");
  if (f.fd) {
    const unsigned n = f.len;
    if (!(n <= 8 || n == 12 || n == 16 || n == 20 || n == 24 || n == 32 || n == 48 || n == 64))
      fail("CAN FD length " + std::to_string(n) + " is not a valid FD length");
    if (f.rtr) fail("CAN FD has no remote frames");
  } else if (f.len > 8) {
    fail("length " + std::to_string(f.len) + " above 8 in a classic frame");
  }
}

}  // namespace detail

std::unique_ptr<Bus> open_bus(std::string_view uri_view, boost::asio::any_io_executor ex, Clock& clock,
                              const BusOptions& options) {
  const std::string uri(uri_view);
  auto fail = [&](const std::string& why) -> std::unique_ptr<Bus> { throw BusError("bus \"" + uri + "\": " + why); };
  const auto colon = uri.find(':');
  if (colon == std::string::npos) return fail("no bus type (expected socketcan:, virtual: or socketcand:)");
  const std::string scheme = uri.substr(0, colon);
  const std::string rest = uri.substr(colon + 1);
  std::unique_ptr<Bus> bus;
  std::string iface;
  if (scheme == "virtual") {
    if (rest.empty()) return fail("virtual: needs a name, as in virtual:robotA");
    iface = rest;
    bus = detail::open_virtual(uri, rest, ex, clock, options);
  } else if (scheme == "socketcan") {
    if (rest.empty()) return fail("socketcan: needs an interface, as in socketcan:can0");
    if (rest.size() >= 16) return fail("interface name \"" + rest + "\" longer than 15 characters");
    iface = rest;
    bus = detail::open_socketcan(uri, rest, ex, clock, options);
  } else if (scheme == "socketcand") {
    const auto slash = rest.rfind('/');
    if (slash == std::string::npos || slash + 1 == rest.size())
      return fail("socketcand: wants HOST:PORT/BUS, as in socketcand:127.0.0.1:29536/vcan0");
    const std::string bus_name = rest.substr(slash + 1);
    std::string hostport = rest.substr(0, slash);
    const auto pc = hostport.rfind(':');
    if (pc == std::string::npos || pc == 0 || pc + 1 == hostport.size())
      return fail("socketcand: wants HOST:PORT/BUS, the host or port is missing");
    std::string host = hostport.substr(0, pc);
    const std::string port = hostport.substr(pc + 1);
    if (port.find_first_not_of("0123456789") != std::string::npos || port.size() > 5 || std::stoul(port) > 65535)
      return fail("port \"" + port + "\" is not a number from 0 to 65535");
    if (host.size() > 2 && host.front() == '[' && host.back() == ']') host = host.substr(1, host.size() - 2);
    for (char c : bus_name)
      if (c == ' ' || c == '<' || c == '>') return fail("bus name \"" + bus_name + "\" has a space or angle bracket");
    iface = bus_name;
    bus = detail::open_socketcand(uri, host, port, bus_name, ex, clock, options);
  } else {
    return fail("unknown bus type \"" + scheme + "\" (expected socketcan:, virtual: or socketcand:)");
  }
  if (!options.log_file.empty()) bus = detail::with_log(std::move(bus), iface, clock, options.log_file);
  return bus;
}

}  // namespace cellvisor::can
