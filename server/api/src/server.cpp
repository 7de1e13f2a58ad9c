#include <boost/asio/ip/v6_only.hpp>
#include <algorithm>
#include <cellvisor/server/api/endpoint.hpp>

#include "connection.hpp"

namespace cellvisor::server::api {

// ---------------------------------------------------------------------------------------------
void ApiServer::Impl::start() {
  if (!options.tls_cert.empty() || !options.tls_key.empty()) {
    if (options.tls_cert.empty() || options.tls_key.empty())
      throw ApiError("TLS needs both --tls-cert and --tls-key");
    tls = std::make_unique<ssl::context>(ssl::context::tls_server);
    tls->set_options(ssl::context::default_workarounds | ssl::context::no_sslv2 | ssl::context::no_sslv3 |
                     ssl::context::no_tlsv1 | ssl::context::no_tlsv1_1);
    error_code ec;
    if (tls->use_certificate_chain_file(options.tls_cert, ec); ec)
      throw ApiError("--tls-cert " + options.tls_cert + ": " + ec.message());
    if (tls->use_private_key_file(options.tls_key, ssl::context::pem, ec); ec)
      throw ApiError("--tls-key " + options.tls_key + ": " + ec.message());
  }
  if (options.listen.empty() && options.http_listen.empty()) throw ApiError("no address to listen on");
  for (const auto& text : options.listen) acceptors.push_back(listen_on(text, "--listen"));
  for (const auto& text : options.http_listen) http_acceptors.push_back(listen_on(text, "--http"));
  if (!http_acceptors.empty()) check_web_root();
  subscription = sup.subscribe([weak = weak_from_this()](const Event& e) {
    if (auto self = weak.lock()) self->on_event(e);
  });
  running = true;
  for (auto& a : acceptors) accept(*a, false);
  for (auto& a : http_acceptors) accept(*a, true);
}

std::unique_ptr<tcp::acceptor> ApiServer::Impl::listen_on(const std::string& text, const char* option) {
  HostPort hp;
  try {
    hp = parse_host_port(text);
  } catch (const std::invalid_argument& e) {
    throw ApiError(std::string(option) + " " + e.what());
  }
  error_code ec;
  tcp::resolver resolver(io);
  auto results =
      resolver.resolve(hp.host, std::to_string(hp.port), tcp::resolver::numeric_service | tcp::resolver::passive, ec);
  if (ec || results.empty()) throw ApiError("cannot listen on " + hp.to_string() + ": " + ec.message());
  const tcp::endpoint ep = results.begin()->endpoint();
  auto a = std::make_unique<tcp::acceptor>(io);
  const std::string where = "cannot listen on " + hp.to_string();
  if (a->open(ep.protocol(), ec); ec) throw ApiError(where + ": " + ec.message());
  a->set_option(tcp::acceptor::reuse_address(true), ec);
  if (ep.address().is_v6()) a->set_option(asio::ip::v6_only(true), ec);
  if (a->bind(ep, ec); ec) throw ApiError(where + ": " + ec.message());
  if (a->listen(asio::socket_base::max_listen_connections, ec); ec) throw ApiError(where + ": " + ec.message());
  if (!tls && !ep.address().is_loopback())
    spdlog::warn("api: {} {} without TLS: tokens and commands cross the network in clear text "
                 "(use --tls-cert/--tls-key{})",
                 option, hp.to_string(), std::string(option) == "--http" ? " with --listen" : "");
  return a;
}

void ApiServer::Impl::accept(tcp::acceptor& a, bool http) {
  a.async_accept([weak = weak_from_this(), &a, http](const error_code& ec, tcp::socket socket) {
    auto self = weak.lock();
    if (!self || !self->running) return;
    if (ec) {
      if (ec == asio::error::operation_aborted) return;
      spdlog::warn("api: accept failed: {}; retrying in 100 ms", ec.message());
      self->retry.expires_after(std::chrono::milliseconds(100));
      self->retry.async_wait([weak, &a, http](const error_code& e2) {
        if (auto s = weak.lock(); s && !e2 && s->running) s->accept(a, http);
      });
      return;
    }
    if (http) self->on_http_accept(std::move(socket));
    else self->on_accept(std::move(socket));
    self->accept(a, http);
  });
}

std::string peer_name(const tcp::socket& socket) {
  error_code ec;
  const auto ep = socket.remote_endpoint(ec);
  if (ec) return "?";
  return (ep.address().is_v6() ? "[" + ep.address().to_string() + "]" : ep.address().to_string()) +
         ":" + std::to_string(ep.port());
}

std::string peer_address(const tcp::socket& socket) {
  error_code ec;
  const auto ep = socket.remote_endpoint(ec);
  return ec ? "?" : ep.address().to_string();
}

void ApiServer::Impl::on_accept(tcp::socket socket) {
  error_code ec;
  socket.set_option(tcp::no_delay(true), ec);
  std::string peer = peer_name(socket), address = peer_address(socket);
  if (tls)
    admit(std::make_shared<TlsConnection>(*this, std::move(socket), *tls, std::move(peer),
                                          std::move(address)));
  else
    admit(std::make_shared<PlainConnection>(*this, std::move(socket), std::move(peer),
                                            std::move(address)));
}

void ApiServer::Impl::admit(const std::shared_ptr<ConnectionBase>& c) {
  connections.insert(c.get());
  spdlog::debug("api: {}: connected", c->peer);
  const std::size_t per_limit = options.max_connections_per_address;
  auto from_here = per_address.find(c->address());
  const std::size_t here = from_here == per_address.end() ? 0 : from_here->second;
  if (normal_in_use < options.max_connections && (per_limit == 0 || here < per_limit)) {
    c->slot_ = ConnectionBase::Slot::Normal;
    ++normal_in_use;
    ++per_address[c->address()];
    c->start();
    return;
  }
  const std::string why =
      normal_in_use >= options.max_connections
          ? std::to_string(normal_in_use) + " connections already"
          : std::to_string(here) + " connections from " + c->address() + " already";
  if (options.reserved_connections > 0 && reserved_in_use >= options.reserved_connections &&
      !probation.empty()) {
    // Every reserved slot is taken: the oldest connection still on probation makes room, so
    // that connections opened only to sit there cannot keep an operator's login out.
    ConnectionBase* oldest = probation.front();
    spdlog::warn("api: {}: on probation, makes room for a newer connection", oldest->peer);
    oldest->refuse(code::kServerBusy,
                   oldest->busy_message() + "; a newer connection took this reserved slot");
  }
  if (reserved_in_use < options.reserved_connections) {
    spdlog::warn(
        "api: {}: over the limits ({}); on probation: only a session.login that succeeds gets in",
        c->peer, why);
    c->slot_ = ConnectionBase::Slot::Probation;
    ++reserved_in_use;
    probation.push_back(c.get());
    c->start();
    return;
  }
  spdlog::warn("api: {}: refused, {}", c->peer, why);
  c->start(c->busy_message());
}

void ApiServer::Impl::promote(ConnectionBase* c) {
  if (c->slot_ != ConnectionBase::Slot::Probation) return;
  probation.erase(std::find(probation.begin(), probation.end(), c));
  c->slot_ = ConnectionBase::Slot::Reserved;
}

void ApiServer::Impl::release(ConnectionBase* c) {
  switch (c->slot_) {
    case ConnectionBase::Slot::Normal: {
      --normal_in_use;
      auto it = per_address.find(c->address());
      if (it != per_address.end() && --it->second == 0) per_address.erase(it);
      break;
    }
    case ConnectionBase::Slot::Probation:
      probation.erase(std::find(probation.begin(), probation.end(), c));
      --reserved_in_use;
      break;
    case ConnectionBase::Slot::Reserved:
      --reserved_in_use;
      break;
    case ConnectionBase::Slot::None:
      break;
  }
  c->slot_ = ConnectionBase::Slot::None;
}

void ApiServer::Impl::on_event(const Event& e) {
  std::shared_ptr<const std::string> line;
  for (ConnectionBase* c : connections) {
    if (!c->subscription || !c->subscription->matches(e)) continue;
    if (!line)
      line = std::make_shared<const std::string>("{\"jsonrpc\":\"2.0\",\"method\":\"event\",\"params\":" +
                                                 e.to_json().dump(-1, ' ', false, Json::error_handler_t::replace) +
                                                 "}\n");
    c->offer_event(line, e.seq);
  }
}

void ApiServer::Impl::stop() {
  if (!running) return;
  running = false;
  retry.cancel();
  sup.unsubscribe(subscription);
  for (auto* list : {&acceptors, &http_acceptors})
    for (auto& a : *list) {
      error_code ec;
      a->close(ec);
    }
  stop_http();
  auto open = connections;
  connections.clear();
  per_address.clear();
  probation.clear();
  normal_in_use = reserved_in_use = 0;
  for (ConnectionBase* c : open) c->detach();
}

// ---------------------------------------------------------------------------------------------
ApiServer::ApiServer(asio::io_context& io, Supervisor& supervisor, const PluginRegistry& plugins, ApiOptions options)
    : impl_(std::make_shared<Impl>(io, supervisor, plugins, std::move(options))) {}

ApiServer::~ApiServer() { impl_->stop(); }

void ApiServer::start() { impl_->start(); }
void ApiServer::stop() { impl_->stop(); }

namespace {
std::vector<tcp::endpoint> local_endpoints(const std::vector<std::unique_ptr<tcp::acceptor>>& acceptors) {
  std::vector<tcp::endpoint> out;
  for (const auto& a : acceptors) {
    error_code ec;
    auto ep = a->local_endpoint(ec);
    if (!ec) out.push_back(ep);
  }
  return out;
}
}  // namespace

std::vector<tcp::endpoint> ApiServer::endpoints() const { return local_endpoints(impl_->acceptors); }
std::vector<tcp::endpoint> ApiServer::http_endpoints() const { return local_endpoints(impl_->http_acceptors); }

std::size_t ApiServer::connection_count() const { return impl_->connections.size(); }
bool ApiServer::tls() const { return impl_->tls != nullptr; }

}  // namespace cellvisor::server::api
