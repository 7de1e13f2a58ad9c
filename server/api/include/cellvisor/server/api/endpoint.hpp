// HOST:PORT as the command line writes it: "127.0.0.1:7450", "[::1]:7450", "localhost:7450".
#pragma once

#include <cstdint>
#include <string>

namespace cellvisor::server::api {

struct HostPort {
  std::string host;  // without brackets
  std::uint16_t port = 0;

  std::string to_string() const;  // brackets around IPv6 literals
};

// Throws std::invalid_argument naming the text and what is wrong with it.
HostPort parse_host_port(const std::string& text, std::uint16_t default_port = 7450);

}  // namespace cellvisor::server::api
