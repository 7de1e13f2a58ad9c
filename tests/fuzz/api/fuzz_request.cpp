// Fuzz target: the JSON-RPC request handler. Each line of the input goes to a real Dispatcher
// over the API test cell, on one session, as a connection's lines would. Nothing may throw out
// of it, and every reply must be a well-formed JSON-RPC reply (or batch of them) whose numeric
// id is the client's text.
#include <cellvisor/files.hpp>
#include <cellvisor/server/api/errors.hpp>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <string_view>
#include <vector>

#include "dispatcher.hpp"
#include "request_json.hpp"
#include "fuzz_cell.hpp"

namespace {

using cellvisor::Json;
using namespace cellvisor::server::api;

class CollectingSession final : public Session {
 public:
  void send_reply(std::string line) override { replies.push_back(std::move(line)); }
  bool open() const override { return true; }
  std::vector<std::string> replies;
};

[[noreturn]] void fail(const char* what, std::string_view text) {
  std::fprintf(stderr, "fuzz_request: %s: %.*s\n", what,
               static_cast<int>(std::min<std::size_t>(text.size(), 2000)), text.data());
  std::abort();
}

void check_reply(const Json& r, std::string_view text) {
  if (!r.is_object() || r.value("jsonrpc", "") != "2.0" || !r.contains("id"))
    fail("not a JSON-RPC reply", text);
  const bool result = r.contains("result"), error = r.contains("error");
  if (result == error) fail("a reply needs exactly one of result and error", text);
  if (error && (!r["error"].is_object() || !r["error"].contains("code") ||
                !r["error"]["code"].is_number_integer() || !r["error"].contains("message") ||
                !r["error"]["message"].is_string()))
    fail("a malformed error object", text);
  const auto& id = r["id"];
  if (!id.is_null() && !id.is_string() && !id.is_number())
    fail("an id that is neither null, a string nor a number", text);
}

bool same_members(const RequestMembers& a, const RequestMembers& b) {
  auto same = [](const std::optional<Json>& x, const std::optional<Json>& y) {
    return x.has_value() == y.has_value() && (!x || x->dump() == y->dump());
  };
  return a.object == b.object && same(a.id, b.id) && same(a.jsonrpc, b.jsonrpc) &&
         same(a.method, b.method) && same(a.params, b.params) && a.unknown == b.unknown;
}

struct Target {
  cellvisor::fuzz::ApiWorld world;
  ApiOptions options;
  Dispatcher dispatcher;

  Target() : options(make_options()), dispatcher(*world.sup, world.plugins, options, false) {}

  static ApiOptions make_options() {
    ApiOptions o;
    o.tokens = cellvisor::fuzz::ApiWorld::tokens();
    return o;
  }
};

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static Target* target = new Target;  // for the whole process, as a daemon's would be
  const std::string_view input(reinterpret_cast<const char*>(data), size);
  auto session = std::make_shared<CollectingSession>();
  std::size_t lines = 0;
  for (std::size_t start = 0; start <= input.size() && lines < 64; ++lines) {
    std::size_t end = input.find('\n', start);
    if (end == std::string_view::npos) end = input.size();
    const std::string_view line = input.substr(start, end - start);
    start = end + 1;
    if (line.find_first_not_of(" \t\r") == std::string_view::npos) continue;
    const std::size_t before = session->replies.size();
    target->dispatcher.handle_line(session, line);
    target->world.settle();  // device.execute answers once its step is done
    for (std::size_t i = before; i < session->replies.size(); ++i) {
      const std::string& text = session->replies[i];
      Json reply;
      try {
        reply = Json::parse(text);
      } catch (const Json::exception&) {
        fail("a reply that is not JSON", text);
      }
      if (reply.is_array()) {
        if (reply.empty()) fail("an empty batch reply", text);
        for (const auto& r : reply) check_reply(r, text);
      } else {
        check_reply(reply, text);
      }
    }
    // The request reader reads a line as the JSON library does, or refuses it as it does.
    const bool readable = cellvisor::json_nesting_depth(line) <= cellvisor::kMaxJsonNesting;
    Json doc;
    try {
      doc = Json::parse(line);
    } catch (const Json::exception&) {
      if (readable) {
        try {
          const Json ours = parse_request(line);
          fail("the request reader read a line the JSON library refuses", line);
        } catch (const Json::exception&) {
        }
      }
      continue;
    }
    if (readable && parse_request(line).dump() != doc.dump())
      fail("the request reader read a line otherwise than the JSON library", line);
    if (readable) {
      const auto read = read_request(line);
      if (const auto* direct = std::get_if<RequestMembers>(&read)) {
        if (!doc.is_object()) fail("a line read as one request object is not one", line);
        if (!same_members(*direct, request_members(doc)))
          fail("a request object's members read otherwise than from its document", line);
      }
    }
    // A request's numeric id comes back byte for byte.
    const auto ids = raw_numeric_ids(line);
    const std::size_t requests = doc.is_array() ? doc.size() : 1;
    if (doc.is_object() || doc.is_array()) {
      if (ids.size() != requests) fail("raw_numeric_ids lost a request", line);
      for (std::size_t i = 0; i < requests; ++i) {
        const Json& req = doc.is_array() ? doc[i] : doc;
        const bool numeric = req.is_object() && req.contains("id") && req["id"].is_number();
        if (numeric != !ids[i].empty()) fail("raw_numeric_ids disagrees with the parser", line);
        if (numeric && Json::parse(ids[i]) != req["id"])
          fail("raw_numeric_ids found another id", line);
      }
    }
  }
  target->world.reset();
  return 0;
}
