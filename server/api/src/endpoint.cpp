#include <cellvisor/server/api/endpoint.hpp>
#include <stdexcept>

namespace cellvisor::server::api {

std::string HostPort::to_string() const {
  const bool v6 = host.find(':') != std::string::npos;
  return (v6 ? "[" + host + "]" : host) + ":" + std::to_string(port);
}

HostPort parse_host_port(const std::string& text, std::uint16_t default_port) {
  HostPort hp;
  std::string port_text;
  if (!text.empty() && text.front() == '[') {
    const auto close = text.find(']');
    if (close == std::string::npos) throw std::invalid_argument("\"" + text + "\": missing ']' after the IPv6 address");
    hp.host = text.substr(1, close - 1);
    if (close + 1 < text.size()) {
      if (text[close + 1] != ':') throw std::invalid_argument("\"" + text + "\": expected ':' after ']'");
      port_text = text.substr(close + 2);
      if (port_text.empty()) throw std::invalid_argument("\"" + text + "\": empty port");
    }
  } else {
    const auto colon = text.rfind(':');
    if (colon != std::string::npos && text.find(':') != colon)
      throw std::invalid_argument("\"" + text + "\": write an IPv6 address in brackets, e.g. [::1]:7450");
    hp.host = text.substr(0, colon);
    if (colon != std::string::npos) {
      port_text = text.substr(colon + 1);
      if (port_text.empty()) throw std::invalid_argument("\"" + text + "\": empty port");
    }
  }
  if (hp.host.empty()) throw std::invalid_argument("\"" + text + "\": empty host");
  hp.port = default_port;
  if (!port_text.empty()) {
    unsigned long v = 0;
    for (char c : port_text) {
      if (c < '0' || c > '9') throw std::invalid_argument("\"" + text + "\": the port is not a number");
      v = v * 10 + static_cast<unsigned long>(c - '0');
      if (v > 65535) throw std::invalid_argument("\"" + text + "\": the port is over 65535");
    }
    hp.port = static_cast<std::uint16_t>(v);
  }
  return hp;
}

}  // namespace cellvisor::server::api
