// Starts the real cellvisord on a free port and talks to it over real sockets.
#pragma once

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cellvisor/server/api/client.hpp>
#include <cellvisor/server/api/tokens.hpp>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <optional>
#include <regex>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

extern char** environ;

namespace apitest {

using nlohmann::json;
namespace fs = std::filesystem;

inline const std::string kObserverToken = "observer-secret-1";
inline const std::string kOperatorToken = "operator-secret-2";
inline const std::string kAdminToken = "admin-secret-3";

inline fs::path bin(const std::string& name) { return fs::path(CELLVISOR_BINARY_DIR) / "bin" / name; }
inline fs::path test_cell() { return fs::path(CELLVISOR_SOURCE_DIR) / "tests/integration/api_cell.json"; }

inline std::string slurp(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// A self-signed certificate for localhost and 127.0.0.1: dir/cert.pem and dir/key.pem.
inline bool make_test_certificate(const fs::path& dir) {
  const std::string cmd = "openssl req -x509 -newkey rsa:2048 -nodes -days 2 -subj /CN=localhost "
                          "-addext subjectAltName=DNS:localhost,IP:127.0.0.1 -keyout " +
                          (dir / "key.pem").string() + " -out " + (dir / "cert.pem").string() + " 2>/dev/null";
  return std::system(cmd.c_str()) == 0;
}

// A cellvisord process; stopped with SIGTERM when the object goes.
class Daemon {
 public:
  // `extra` comes after the cell file; a tokens file with the three test tokens is passed
  // unless `tokens` is false.
  explicit Daemon(std::vector<std::string> extra = {"--virtual-time"}, bool tokens = true, bool wait_listen = true,
                  fs::path cell = test_cell()) {
    static int counter = 0;
    dir_ = fs::temp_directory_path() / ("cellvisor-api-" + std::to_string(::getpid()) + "-" + std::to_string(++counter));
    fs::create_directories(dir_);
    std::vector<std::string> args = {bin("cellvisord").string(), cell.string()};
    bool has_listen = false;
    for (const auto& a : extra) has_listen |= a == "--listen";
    if (!has_listen) args.insert(args.end(), {"--listen", "127.0.0.1:0"});
    if (tokens) {
      std::ofstream t(dir_ / "tokens");
      t << "# role digest label\n"
        << "observer " << cellvisor::server::api::sha256_hex(kObserverToken) << " test observer\n"
        << "operator " << cellvisor::server::api::sha256_hex(kOperatorToken) << " test operator\n"
        << "admin " << cellvisor::server::api::sha256_hex(kAdminToken) << "\n";
      args.insert(args.end(), {"--tokens", (dir_ / "tokens").string()});
    }
    args.insert(args.end(), extra.begin(), extra.end());
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, 1, (dir_ / "stdout").c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    posix_spawn_file_actions_addopen(&fa, 2, (dir_ / "stderr").c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    if (posix_spawn(&pid_, argv[0], &fa, nullptr, argv.data(), environ) != 0)
      throw std::runtime_error("cannot start " + args[0]);
    posix_spawn_file_actions_destroy(&fa);
    if (wait_listen) {
      try {
        port_ = wait_for_port();
      } catch (...) {
        // The destructor does not run for a constructor that throws: stop the process here.
        ::kill(pid_, SIGKILL);
        wait_exit(std::chrono::seconds(10));
        throw;
      }
    }
  }
  ~Daemon() {
    if (pid_ > 0 && !exited_) {
      ::kill(pid_, SIGTERM);
      wait_exit(std::chrono::seconds(10));
    }
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  Daemon(const Daemon&) = delete;
  Daemon& operator=(const Daemon&) = delete;

  int port() const { return port_; }
  pid_t pid() const { return pid_; }
  const fs::path& dir() const { return dir_; }
  std::string stderr_text() const { return slurp(dir_ / "stderr"); }
  std::string stdout_text() const { return slurp(dir_ / "stdout"); }
  bool running() {
    if (exited_) return false;
    int status = 0;
    if (::waitpid(pid_, &status, WNOHANG) == pid_) {
      exited_ = true;
      code_ = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
      return false;
    }
    return true;
  }
  // The exit code, or nothing if it still runs after `timeout`.
  std::optional<int> wait_exit(std::chrono::milliseconds timeout) {
    const auto until = std::chrono::steady_clock::now() + timeout;
    while (running()) {
      if (std::chrono::steady_clock::now() > until) return std::nullopt;
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    return code_;
  }

  cellvisor::server::api::ApiClient client(const std::string& token = {}) const {
    cellvisor::server::api::ClientOptions o;
    o.port = static_cast<std::uint16_t>(port_);
    o.timeout = std::chrono::milliseconds(10000);
    cellvisor::server::api::ApiClient c(o);
    if (!token.empty()) c.call("session.login", {{"token", token}});
    return c;
  }

 private:
  int wait_for_port() {
    static const std::regex re("api listening on 127\\.0\\.0\\.1:([0-9]+)");
    for (int i = 0; i < 2000; ++i) {
      std::smatch m;
      const std::string err = stderr_text();
      if (std::regex_search(err, m, re)) return std::stoi(m[1]);
      if (!running()) throw std::runtime_error("cellvisord exited with " + std::to_string(code_) + ":\n" + err);
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    throw std::runtime_error("cellvisord did not announce its port:\n" + stderr_text());
  }

  fs::path dir_;
  pid_t pid_ = -1;
  int port_ = 0;
  bool exited_ = false;
  int code_ = -1;
};

// A bare TCP connection: bytes in, lines out, to see exactly what goes over the wire.
class RawConnection {
 public:
  // receive_buffer > 0: a small kernel buffer set before connecting, so the window stays small.
  // source: the local address to connect from (another 127.x.y.z is another client address).
  explicit RawConnection(int port, int receive_buffer = 0, const char* source = nullptr) {
    fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    // Above net.core.rmem_max only root can ask (SO_RCVBUFFORCE); others get the capped size.
    if (receive_buffer > 0 &&
        ::setsockopt(fd_, SOL_SOCKET, SO_RCVBUFFORCE, &receive_buffer, sizeof receive_buffer) != 0)
      ::setsockopt(fd_, SOL_SOCKET, SO_RCVBUF, &receive_buffer, sizeof receive_buffer);
    if (source) {
      sockaddr_in local{};
      local.sin_family = AF_INET;
      if (::inet_pton(AF_INET, source, &local.sin_addr) != 1 ||
          ::bind(fd_, reinterpret_cast<sockaddr*>(&local), sizeof local) != 0) {
        ::close(fd_);
        throw std::runtime_error(std::string("cannot bind to ") + source);
      }
    }
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(static_cast<std::uint16_t>(port));
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (::connect(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
      ::close(fd_);
      throw std::runtime_error("connect failed");
    }
    int one = 1;
    ::setsockopt(fd_, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
  }
  ~RawConnection() {
    if (fd_ >= 0) ::close(fd_);
  }
  RawConnection(const RawConnection&) = delete;
  RawConnection& operator=(const RawConnection&) = delete;

  // Sends all of `bytes` (false if the peer closed).
  bool send(const std::string& bytes) {
    std::size_t off = 0;
    while (off < bytes.size()) {
      const ssize_t n = ::send(fd_, bytes.data() + off, bytes.size() - off, MSG_NOSIGNAL);
      if (n <= 0) return false;
      off += static_cast<std::size_t>(n);
    }
    return true;
  }
  // The next line without '\n'; nothing on timeout or when the peer closed.
  std::optional<std::string> line(std::chrono::milliseconds timeout = std::chrono::milliseconds(5000)) {
    const auto until = std::chrono::steady_clock::now() + timeout;
    for (;;) {
      if (auto nl = buf_.find('\n'); nl != std::string::npos) {
        std::string l = buf_.substr(0, nl);
        buf_.erase(0, nl + 1);
        return l;
      }
      if (closed_) return std::nullopt;
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(until - std::chrono::steady_clock::now());
      if (left.count() <= 0) return std::nullopt;
      pollfd p{fd_, POLLIN, 0};
      if (::poll(&p, 1, static_cast<int>(left.count())) <= 0) return std::nullopt;
      char chunk[65536];
      const ssize_t n = ::recv(fd_, chunk, sizeof chunk, 0);
      if (n <= 0) closed_ = true;
      else buf_.append(chunk, static_cast<std::size_t>(n));
    }
  }
  json message(std::chrono::milliseconds timeout = std::chrono::milliseconds(5000)) {
    auto l = line(timeout);
    if (!l) throw std::runtime_error("no line from the server");
    return json::parse(*l);
  }
  // True once the server has closed the connection (reads until EOF or the timeout).
  bool closed_by_peer(std::chrono::milliseconds timeout = std::chrono::milliseconds(5000)) {
    while (!closed_) {
      if (!line(timeout) && !closed_) return false;
    }
    return true;
  }
  int fd() const { return fd_; }

 private:
  int fd_ = -1;
  std::string buf_;
  bool closed_ = false;
};

// Polls cell.state every 100 ms until the cell is in `want` or `limit` has passed; the last
// answer either way.
inline json poll_state(cellvisor::server::api::ApiClient& api, const std::string& want,
                       std::chrono::seconds limit) {
  const auto until = std::chrono::steady_clock::now() + limit;
  json s;
  do {
    s = api.call("cell.state");
    if (s["state"] == want) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  } while (std::chrono::steady_clock::now() < until);
  return s;
}

// Waits until the cell is in one of `states` (or `limit` passes); returns the state it is in.
inline std::string wait_state(cellvisor::server::api::ApiClient& c, const std::set<std::string>& states,
                              std::chrono::milliseconds limit) {
  const auto until = std::chrono::steady_clock::now() + limit;
  for (;;) {
    const std::string s = c.call("cell.state")["state"];
    if (states.contains(s) || std::chrono::steady_clock::now() > until) return s;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
}

inline json rpc(int id, const std::string& method, json params = nullptr) {
  json r = {{"jsonrpc", "2.0"}, {"id", id}, {"method", method}};
  if (!params.is_null()) r["params"] = std::move(params);
  return r;
}

}  // namespace apitest
