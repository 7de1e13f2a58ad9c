// A plugin that does its own asynchronous socket I/O (Asio reactor code compiled into the .so,
// a TCP read and a steady_timer on the device's executor) inside the real cellvisord, loaded
// by the real plugin loader, in real time. Asio keeps per-thread scheduler state in template
// statics; a plugin with a copy of its own crashed the daemon in the reactor
// (scheduler::compensating_work_started) as soon as a read completed.
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>

#include "support/run.hpp"

using nlohmann::json;

namespace {

std::string scratch(const std::string& name) {
  return ::testing::TempDir() + "/async_io_" + name;
}

// Accepts one connection and writes `chunk` bytes every few milliseconds until stopped, so the
// daemon's reads complete one after another while its timers run.
class Trickler {
 public:
  Trickler() {
    fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    EXPECT_EQ(::bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
    EXPECT_EQ(::listen(fd_, 1), 0);
    socklen_t len = sizeof a;
    ::getsockname(fd_, reinterpret_cast<sockaddr*>(&a), &len);
    port_ = ntohs(a.sin_port);
    thread_ = std::thread([this] {
      const int c = ::accept(fd_, nullptr, nullptr);
      if (c < 0) return;
      const std::string chunk(37, 'x');
      while (!stop_) {
        if (::send(c, chunk.data(), chunk.size(), MSG_NOSIGNAL) < 0) break;
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
      }
      ::close(c);
    });
  }
  ~Trickler() {
    stop_ = true;
    ::shutdown(fd_, SHUT_RDWR);
    ::close(fd_);
    thread_.join();
  }
  int port() const { return port_; }

 private:
  int fd_ = -1;
  int port_ = 0;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

json reader_cell(int port, int reads) {
  return {{"cell", "async-io"},
          {"devices", {{"reader", {{"type", "tcp_reader"}, {"port", port}}}}},
          {"net",
           {{"places",
             {{"todo", {{"tokens", reads}}}, {"idle", {{"tokens", 1}}}, {"done", json::object()}}},
            {"transitions",
             {{"read",
               {{"in", {{"todo", 1}, {"idle", 1}}},
                {"out", {{"done", 1}, {"idle", 1}}},
                {"do",
                 {{"device", "reader"},
                  {"instruction", "read"},
                  {"args", {{"bytes", 200}, {"within_s", 10}}}}},
                {"timeout_s", 20}}}}},
            {"final", {{{"done", reads}}}}}}};
}

}  // namespace

TEST(PluginAsyncIo, APluginsOwnSocketReadsAndTimersRunInsideTheDaemon) {
  Trickler peer;
  const int reads = 100;
  const std::string cell = scratch("cell.json"), log = scratch("events.jsonl");
  std::ofstream(cell) << reader_cell(peer.port(), reads).dump(2);
  std::remove(log.c_str());
  const auto r =
      cellvisor::test::run(std::string(CELLVISOR_BINARY_DIR) + "/bin/cellvisord " + cell +
                               " --no-api --autostart --exit-when-complete --plugin-path " +
                               TEST_PLUGIN_DIR + " --event-log " + log,
                           scratch("run"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  int completed = 0;
  for (const auto& e : cellvisor::test::read_json_lines(log)) {
    if (e["kind"] != "step.complete") continue;
    ++completed;
    EXPECT_GE(e["result"]["bytes"].get<int>(), 200) << e.dump();
  }
  EXPECT_EQ(completed, reads);
}
