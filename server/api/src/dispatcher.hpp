// Turns request lines into replies: JSON-RPC 2.0 framing, batches, access control, params
// validation and the methods themselves. No I/O here: a Session carries replies out.
#pragma once

#include <cellvisor/server/api/server.hpp>
#include <cellvisor/server/json_schema.hpp>
#include <functional>
#include <memory>
#include <string_view>
#include <unordered_map>
#include <vector>

#include "request_json.hpp"
#include "session.hpp"

namespace cellvisor::server::api {

struct Result {
  bool ok = true;
  Json value;
  int code = 0;
  std::string message;
  Json data;
  std::string text;  // a success's value already as JSON text, sent instead of `value`

  static Result success(Json v) { return {true, std::move(v), 0, {}, {}, {}}; }
  static Result success_text(std::string json) { return {true, {}, 0, {}, {}, std::move(json)}; }
  static Result failure(int code, std::string message, Json data = {}) {
    return {false, {}, code, std::move(message), std::move(data), {}};
  }
};

// The JSON text of a reply or error object.
std::string reply_text(const Json& id, const Result& r);
// The same with the id already as JSON text (a number exactly as the client wrote it).
std::string reply_with_id_text(std::string_view id_text, const Result& r);
// For each request of a line (one, or one per element of a batch), the id's text as the
// client wrote it if it is a number, else empty. JSON-RPC wants the id back as sent, and a
// number such as 123456789012345678901234567890, 2^64, -0 or 1.50 does not survive a double.
// `text` must be JSON that has parsed.
std::vector<std::string> raw_numeric_ids(std::string_view text);

class Dispatcher {
  struct Call;

 public:
  // What a method handler answers through, now or later; only its first answer counts.
  class Reply {
   public:
    explicit Reply(std::shared_ptr<Call> call) : call_(std::move(call)) {}
    void operator()(const Result& r) const;

   private:
    std::shared_ptr<Call> call_;
  };

  Dispatcher(Supervisor& supervisor, const PluginRegistry& plugins, const ApiOptions& options,
             bool tls);

  // One line from a client; every reply goes out through session->send_reply, possibly later.
  void handle_line(const std::shared_ptr<Session>& session, std::string_view line);
  std::vector<std::string> method_names() const;
  // Whether a line is one session.login request (not a batch): what a connection past the
  // limits may send first.
  static bool is_login(std::string_view line);

 private:
  using Handler = std::function<void(Session&, const Json& params, Reply)>;
  struct Method {
    Role role = Role::Observer;
    bool any_token = false;  // cell.estop: any authenticated connection
    bool requires_params = false;  // the schema names required members
    Json schema;
    std::unique_ptr<JsonSchema> validator;
    Handler handler;
  };

  void add(const std::string& name, Role role, Json schema, Handler h, bool any_token = false);
  void handle_document(const std::shared_ptr<Session>& session, const Json& doc,
                       std::string_view line, const std::shared_ptr<Call>& call);
  void handle_request(const std::shared_ptr<Session>& session, const RequestMembers& request,
                      std::string_view line, const std::shared_ptr<Call>& call);
  // A line holding a device.execute: its reply place is given up at once.
  static void give_place_up(Session& session, Call& call);
  void process(const std::shared_ptr<Session>& session, const RequestMembers& request,
               std::string_view raw_id, const std::shared_ptr<Call>& call);
  void process_checked(const std::shared_ptr<Session>& session, const RequestMembers& request,
                       std::string_view raw_id, const std::shared_ptr<Call>& call);
  std::optional<Result> check_access(const std::string& name, const Method& m,
                                     const Session& s) const;
  std::optional<Result> check_params(const Method& m, const Json& params) const;
  // Where the schema says "integer": a JSON integer that fits 64 bits signed (the validator
  // also lets 6.0 and 1e300 pass, and 2^63 does not fit what the handlers read).
  std::optional<Result> check_integers(const Json& schema, const Json& value,
                                       const std::string& pointer) const;
  Result reload_result(const ReloadResult& r, const std::string& method = "cell.reload") const;

  Supervisor& sup_;
  const PluginRegistry& plugins_;
  const ApiOptions& options_;
  bool tls_;
  std::unordered_map<std::string, Method> methods_;
};

}  // namespace cellvisor::server::api
