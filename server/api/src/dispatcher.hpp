// Turns request lines into replies: JSON-RPC 2.0 framing, batches, access control, params
// validation and the methods themselves. No I/O here: a Session carries replies out.
#pragma once

#include <cellvisor/server/api/server.hpp>
#include <cellvisor/server/json_schema.hpp>
#include <functional>
#include <memory>
#include <string_view>
#include <unordered_map>

#include "session.hpp"

namespace cellvisor::server::api {

struct Result {
  bool ok = true;
  Json value;
  int code = 0;
  std::string message;
  Json data;

  static Result success(Json v) { return {true, std::move(v), 0, {}, {}}; }
  static Result failure(int code, std::string message, Json data = {}) {
    return {false, {}, code, std::move(message), std::move(data)};
  }
};

// The JSON text of a reply or error object.
std::string reply_text(const Json& id, const Result& r);
// How deep arrays and objects nest in `text`, counting stops once past `limit`.
std::size_t nesting_depth(std::string_view text, std::size_t limit);

class Dispatcher {
 public:
  using Reply = std::function<void(Result)>;

  Dispatcher(Supervisor& supervisor, const PluginRegistry& plugins, const ApiOptions& options, bool tls);

  // One line from a client; every reply goes out through session->send_reply, possibly later.
  void handle_line(const std::shared_ptr<Session>& session, std::string_view line);
  std::vector<std::string> method_names() const;

 private:
  using Handler = std::function<void(Session&, const Json& params, Reply)>;
  struct Method {
    Role role = Role::Observer;
    bool any_token = false;  // cell.estop: any authenticated connection
    Json schema;
    std::unique_ptr<JsonSchema> validator;
    Handler handler;
  };

  void add(const std::string& name, Role role, Json schema, Handler h, bool any_token = false);
  void process(const std::shared_ptr<Session>& session, const Json& request, std::function<void(std::string)> done);
  std::optional<Result> check_access(const std::string& name, const Method& m, const Session& s) const;
  std::optional<Result> check_params(const Method& m, const Json& params) const;
  Result reload_result(const ReloadResult& r) const;

  Supervisor& sup_;
  const PluginRegistry& plugins_;
  const ApiOptions& options_;
  bool tls_;
  std::unordered_map<std::string, Method> methods_;
};

}  // namespace cellvisor::server::api
