// Fuzz target: the HTTP port, from the first byte of a request through a WebSocket upgrade to
// the JSON-RPC messages it carries. The input is what a client writes on a real loopback
// socket to a real ApiServer (the dashboard's files and /api); then the client half-closes
// and reads until the server is done with it. Nothing the client writes may crash the server
// or leave it hanging.
#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string_view>

#include "fuzz_cell.hpp"

namespace {

using namespace cellvisor::server::api;
namespace fs = std::filesystem;

struct Target {
  cellvisor::fuzz::ApiWorld world;
  fs::path web_root;
  std::unique_ptr<ApiServer> server;
  std::uint16_t port = 0;

  Target() {
    web_root = fs::temp_directory_path() / ("cellvisor-fuzz-web-" + std::to_string(::getpid()));
    fs::create_directories(web_root / "img");
    std::ofstream(web_root / "index.html") << "<!doctype html><title>cellvisor</title>\n";
    std::ofstream(web_root / "img" / "robot.svg")
        << "<svg xmlns=\"http://www.w3.org/2000/svg\"/>\n";
    ApiOptions o;
    o.listen.clear();
    o.http_listen = {"127.0.0.1:0"};
    o.web_root = web_root;
    o.tokens = cellvisor::fuzz::ApiWorld::tokens();
    o.max_line_bytes = 64 * 1024;
    server = std::make_unique<ApiServer>(world.io, *world.sup, world.plugins, std::move(o));
    server->start();
    port = server->http_endpoints().at(0).port();
  }
  ~Target() {
    std::error_code ec;
    fs::remove_all(web_root, ec);
  }

  // Runs the server's ready handlers for about `ms` milliseconds of wall time at most.
  void pump(int ms) {
    world.io.restart();
    world.io.run_for(std::chrono::milliseconds(ms));
  }
};

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static Target* target = new Target;  // for the whole process, as a daemon's would be
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_NONBLOCK, 0);
  if (fd < 0) std::abort();
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(target->port);
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 && errno != EINPROGRESS)
    std::abort();
  std::size_t sent = 0;
  bool shut = false, eof = false;
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(3);
  char sink[65536];
  while (!eof && std::chrono::steady_clock::now() < until) {
    if (sent < size) {
      const ssize_t n = ::send(fd, data + sent, size - sent, MSG_NOSIGNAL);
      if (n > 0)
        sent += static_cast<std::size_t>(n);
      else if (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != ENOTCONN)
        sent = size;  // the server closed
    }
    if (sent >= size && !shut) {
      ::shutdown(fd, SHUT_WR);
      shut = true;
    }
    target->pump(1);
    for (;;) {
      const ssize_t n = ::recv(fd, sink, sizeof sink, 0);
      if (n > 0) continue;
      if (n == 0 || (errno != EAGAIN && errno != EWOULDBLOCK)) eof = true;
      break;
    }
  }
  ::close(fd);
  target->pump(1);
  target->world.reset();
  return 0;
}
