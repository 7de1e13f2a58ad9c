// The control API: JSON-RPC 2.0, one object (or batch array) per line, over TCP or TLS.
// It runs on the supervisor's io_context thread like everything else; a slow or hostile client
// can only fill its own bounded queue, never block the supervisor or another client.
#pragma once

#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <cellvisor/server/api/tokens.hpp>
#include <cellvisor/server/plugin_registry.hpp>
#include <cellvisor/server/supervisor.hpp>
#include <chrono>
#include <filesystem>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace cellvisor::server {
class Journal;
}

namespace cellvisor::server::api {

struct ApiOptions {
  std::vector<std::string> listen{"127.0.0.1:7450"};  // HOST:PORT each; port 0 picks a free one
  std::size_t max_line_bytes = 1 << 20;  // a longer request line is refused and the connection closed
  // Connections at once, and from one IP address at once. A connection past either limit may
  // still take one of `reserved_connections` slots if its first line is a session.login that
  // succeeds (an operator's way in to press e-stop while the slots are taken); anything else
  // is told "server busy" and closed.
  std::size_t max_connections = 1024;
  std::size_t max_connections_per_address = 64;  // 0: no limit per address
  std::size_t reserved_connections = 8;          // 0: none
  // Wall-clock seconds without a request after which a connection is closed (0: never).
  // Connections with an event subscription are exempt: watching is not idling.
  std::chrono::seconds idle_timeout{900};
  // A request line begun must end within line_timeout, and a connection must have logged in
  // within login_timeout of connecting (not with allow_anonymous_observer, whose observers
  // never log in); past either it is told why and closed. Zero: no deadline.
  std::chrono::milliseconds line_timeout{5000};
  std::chrono::milliseconds login_timeout{10000};
  // Event notifications queued for one connection before it is told it lagged and misses
  // events until its queue has drained to half.
  std::size_t event_queue_limit = 4096;
  // Reply bytes queued for one connection before the server stops reading its requests.
  std::size_t max_pending_bytes = 4 << 20;
  TokenStore tokens;
  bool allow_anonymous_observer = false;
  // The event journal journal.query reads; none: journal.query answers -32020.
  Journal* journal = nullptr;
  std::string tls_cert, tls_key;  // PEM files; both set: every listener speaks TLS only
  // The HTTP port(s), HOST:PORT each (none by default): GET serves the dashboard's files from
  // web_root, and GET /api upgrades to a WebSocket carrying the same JSON-RPC messages, one
  // per WebSocket text message. Plain HTTP only: with TLS configured it is refused.
  std::vector<std::string> http_listen;
  std::filesystem::path web_root;
  // Adds members to cell.describe's result (the net analysis report goes in "analysis").
  std::function<void(Json&)> describe_extension;
  // cell.reload: re-reads the cell the server was started with, `params` overriding its
  // parameters, and replaces the running cell (Supervisor::reload); `done` may be called later.
  // Unset: cell.reload answers -32020.
  std::function<void(const ParameterOverrides& params, std::function<void(ReloadResult)> done)> reload;
};

// Listening failed (address in use, bad address, TLS files unreadable); what() names it.
class ApiError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class ApiServer {
 public:
  ApiServer(boost::asio::io_context& io, Supervisor& supervisor, const PluginRegistry& plugins,
            ApiOptions options);
  ~ApiServer();
  ApiServer(const ApiServer&) = delete;
  ApiServer& operator=(const ApiServer&) = delete;

  // Binds every listen address and starts accepting; throws ApiError naming the address.
  void start();
  // Closes the listeners and every connection.
  void stop();

  std::vector<boost::asio::ip::tcp::endpoint> endpoints() const;
  std::vector<boost::asio::ip::tcp::endpoint> http_endpoints() const;
  std::size_t connection_count() const;
  bool tls() const;

  struct Impl;  // defined in server.cpp; public so the connection classes there can name it

 private:
  std::shared_ptr<Impl> impl_;
};

}  // namespace cellvisor::server::api
