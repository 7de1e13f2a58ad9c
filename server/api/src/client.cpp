#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/read_until.hpp>
#include <boost/asio/ssl.hpp>
#include <boost/asio/streambuf.hpp>
#include <boost/asio/write.hpp>
#include <cellvisor/server/api/client.hpp>
#include <cellvisor/server/api/endpoint.hpp>

namespace cellvisor::server::api {

namespace asio = boost::asio;
namespace ssl = boost::asio::ssl;
using tcp = asio::ip::tcp;
using boost::system::error_code;
using nlohmann::json;

struct ApiClient::Impl {
  ClientOptions options;
  asio::io_context io;
  tcp::socket socket{io};
  std::unique_ptr<ssl::context> ctx;
  std::unique_ptr<ssl::stream<tcp::socket&>> tls;
  std::string buffer;  // bytes received past the last line handed out
  std::string where;

  // Runs the io_context until the operation finished or the timeout passed; a late operation is
  // cancelled (its handler then sees operation_aborted) so the connection stays usable.
  void run(const bool& finished, std::optional<std::chrono::milliseconds> timeout) {
    io.restart();
    const auto t = timeout.value_or(options.timeout);
    if (t.count() > 0) io.run_for(t);
    else io.run();
    if (!finished) {
      error_code ec;
      socket.cancel(ec);
      io.restart();
      io.run();
    }
  }
  [[noreturn]] void timed_out(const char* what, std::optional<std::chrono::milliseconds> timeout) const {
    throw ClientError(where + ": " + what + " timed out after " +
                      std::to_string(timeout.value_or(options.timeout).count()) + " ms");
  }

  template <class F>
  void with_stream(F&& f) {
    if (tls) f(*tls);
    else f(socket);
  }
};

ApiClient::ApiClient(ClientOptions options) : impl_(std::make_unique<Impl>()) {
  auto& im = *impl_;
  im.options = std::move(options);
  im.where = HostPort{im.options.host, im.options.port}.to_string();
  tcp::resolver resolver(im.io);
  error_code ec;
  auto results = resolver.resolve(im.options.host, std::to_string(im.options.port), tcp::resolver::numeric_service, ec);
  if (ec) throw ClientError(im.where + ": cannot resolve: " + ec.message());
  bool done = false;
  error_code result;
  asio::async_connect(im.socket, results, [&](const error_code& e, const tcp::endpoint&) {
    result = e;
    done = true;
  });
  im.run(done, {});
  if (result == asio::error::operation_aborted) im.timed_out("connecting", {});
  if (result) throw ClientError(im.where + ": cannot connect: " + result.message());
  im.socket.set_option(tcp::no_delay(true), ec);
  if (im.options.tls) {
    im.ctx = std::make_unique<ssl::context>(ssl::context::tls_client);
    if (!im.options.tls_ca.empty()) {
      im.ctx->load_verify_file(im.options.tls_ca, ec);
      if (ec) throw ClientError(im.options.tls_ca + ": cannot load the CA file: " + ec.message());
    } else {
      im.ctx->set_default_verify_paths(ec);
    }
    im.ctx->set_verify_mode(im.options.tls_verify ? ssl::verify_peer : ssl::verify_none);
    im.tls = std::make_unique<ssl::stream<tcp::socket&>>(im.socket, *im.ctx);
    SSL_set_tlsext_host_name(im.tls->native_handle(), im.options.host.c_str());
    done = false;
    im.tls->async_handshake(ssl::stream_base::client, [&](const error_code& e) {
      result = e;
      done = true;
    });
    im.run(done, {});
    if (result == asio::error::operation_aborted) im.timed_out("TLS handshake", {});
    if (result) throw ClientError(im.where + ": TLS handshake failed: " + result.message());
  }
}

ApiClient::~ApiClient() = default;
ApiClient::ApiClient(ApiClient&&) noexcept = default;
ApiClient& ApiClient::operator=(ApiClient&&) noexcept = default;

void ApiClient::send_line(const std::string& line) {
  auto& im = *impl_;
  std::string out = line + "\n";
  bool done = false;
  error_code result;
  im.with_stream([&](auto& s) {
    asio::async_write(s, asio::buffer(out), [&](const error_code& e, std::size_t) {
      result = e;
      done = true;
    });
  });
  im.run(done, {});
  if (result == asio::error::operation_aborted) im.timed_out("sending", {});
  if (result) throw ClientError(im.where + ": send failed: " + result.message());
}

std::string ApiClient::read_line(std::optional<std::chrono::milliseconds> timeout) {
  auto& im = *impl_;
  for (;;) {
    if (auto nl = im.buffer.find('\n'); nl != std::string::npos) {
      std::string line = im.buffer.substr(0, nl);
      im.buffer.erase(0, nl + 1);
      if (!line.empty() && line.back() == '\r') line.pop_back();
      return line;
    }
    char chunk[65536];
    bool done = false;
    error_code result;
    std::size_t got = 0;
    im.with_stream([&](auto& s) {
      s.async_read_some(asio::buffer(chunk), [&](const error_code& e, std::size_t n) {
        result = e;
        got = n;
        done = true;
      });
    });
    im.run(done, timeout);
    if (result == asio::error::operation_aborted) im.timed_out("waiting for the server", timeout);
    im.buffer.append(chunk, got);
    if (result) {
      if (result == asio::error::eof || result == ssl::error::stream_truncated)
        throw ClientError(im.where + ": the server closed the connection");
      throw ClientError(im.where + ": receive failed: " + result.message());
    }
  }
}

json ApiClient::request(const std::string& method, json params) {
  const std::int64_t id = next_id_++;
  json req = {{"jsonrpc", "2.0"}, {"id", id}, {"method", method}};
  if (!params.is_null() && !(params.is_object() && params.empty())) req["params"] = std::move(params);
  send_line(req.dump());
  for (;;) {
    const std::string line = read_line();
    json msg = json::parse(line, nullptr, false);
    if (msg.is_discarded() || !msg.is_object())
      throw ClientError(impl_->where + ": the server sent a line that is not a JSON object: " + line.substr(0, 200));
    if (!msg.contains("id")) {
      notifications_.push_back(std::move(msg));
      continue;
    }
    if (msg["id"] == id) return msg;
    if (msg["id"].is_null() && msg.contains("error")) return msg;  // the server refused the line itself
  }
}

json ApiClient::call(const std::string& method, json params) {
  json reply = request(method, std::move(params));
  if (reply.contains("error")) {
    const json& e = reply["error"];
    throw RpcError(e.value("code", 0), e.value("message", std::string("error")), e.value("data", json()));
  }
  return reply.value("result", json());
}

std::optional<json> ApiClient::next_notification(std::optional<std::chrono::milliseconds> timeout) {
  if (!notifications_.empty()) {
    json n = std::move(notifications_.front());
    notifications_.pop_front();
    return n;
  }
  for (;;) {
    std::string line;
    try {
      line = read_line(timeout);
    } catch (const ClientError& e) {
      if (std::string_view(e.what()).find("timed out") != std::string_view::npos) return std::nullopt;
      throw;
    }
    json msg = json::parse(line, nullptr, false);
    if (msg.is_object() && !msg.contains("id")) return msg;
  }
}

}  // namespace cellvisor::server::api
