// A blocking client of the control API, for cellctl, scripts written in C++ and tests.
#pragma once

#include <chrono>
#include <cstdint>
#include <deque>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>
#include <string>

namespace cellvisor::server::api {

// Connecting, sending or receiving failed, or the peer broke the protocol.
class ClientError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The server answered with a JSON-RPC error.
class RpcError : public std::runtime_error {
 public:
  RpcError(int code, const std::string& message, nlohmann::json data)
      : std::runtime_error(message), code_(code), data_(std::move(data)) {}
  int code() const { return code_; }
  const nlohmann::json& data() const { return data_; }

 private:
  int code_;
  nlohmann::json data_;
};

struct ClientOptions {
  std::string host = "127.0.0.1";
  std::uint16_t port = 7450;
  bool tls = false;
  std::string tls_ca;        // PEM file of the CA (or self-signed cert) to trust; empty: system store
  bool tls_verify = true;
  std::chrono::milliseconds timeout{10000};  // per call; 0: wait for ever
};

class ApiClient {
 public:
  explicit ApiClient(ClientOptions options);  // connects; throws ClientError
  ~ApiClient();
  ApiClient(const ApiClient&) = delete;
  ApiClient& operator=(const ApiClient&) = delete;
  ApiClient(ApiClient&&) noexcept;
  ApiClient& operator=(ApiClient&&) noexcept;

  // Sends a request and waits for the reply with its id (notifications arriving meanwhile are
  // kept for next_notification). Returns the whole reply object, result or error.
  nlohmann::json request(const std::string& method, nlohmann::json params = nlohmann::json::object());
  // The same, but returns the result and throws RpcError for an error reply.
  nlohmann::json call(const std::string& method, nlohmann::json params = nlohmann::json::object());
  // The next notification (a message without an id); nothing if the timeout passes first.
  std::optional<nlohmann::json> next_notification(std::optional<std::chrono::milliseconds> timeout = {});

  void send_line(const std::string& line);  // adds the newline
  // One line without its newline; throws ClientError on timeout or when the peer closed.
  std::string read_line(std::optional<std::chrono::milliseconds> timeout = {});

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::deque<nlohmann::json> notifications_;
  std::int64_t next_id_ = 1;
};

}  // namespace cellvisor::server::api
