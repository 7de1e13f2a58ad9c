#include "request_json.hpp"

#include <simdjson.h>

#include <string>

namespace cellvisor::server::api {
namespace {

namespace dom = simdjson::dom;

// nlohmann-json's types for what simdjson read: a non-negative integer is unsigned, a negative
// one signed, everything else as it is.
Json to_json(dom::element e) {
  switch (e.type()) {
    case dom::element_type::OBJECT: {
      Json o = Json::object();
      // A repeated key keeps its last value, as nlohmann-json's parser does.
      for (const dom::key_value_pair kv : dom::object(e)) o[std::string(kv.key)] = to_json(kv.value);
      return o;
    }
    case dom::element_type::ARRAY: {
      Json a = Json::array();
      for (const dom::element v : dom::array(e)) a.push_back(to_json(v));
      return a;
    }
    case dom::element_type::STRING:
      return Json(std::string(std::string_view(e)));
    case dom::element_type::INT64: {
      const std::int64_t v = std::int64_t(e);
      return v >= 0 ? Json(static_cast<std::uint64_t>(v)) : Json(v);
    }
    case dom::element_type::UINT64:
      return Json(std::uint64_t(e));
    case dom::element_type::DOUBLE:
      return Json(double(e));
    case dom::element_type::BOOL:
      return Json(bool(e));
    case dom::element_type::NULL_VALUE:
      break;
  }
  return Json(nullptr);
}

// Files a member under its name; a repeated name keeps its last value, as in a document.
void add_member(RequestMembers& r, std::string_view key, Json value) {
  if (key == "id")
    r.id = std::move(value);
  else if (key == "jsonrpc")
    r.jsonrpc = std::move(value);
  else if (key == "method")
    r.method = std::move(value);
  else if (key == "params")
    r.params = std::move(value);
  else if (!r.unknown || key < *r.unknown)
    r.unknown = std::string(key);
}

// The line read by simdjson, or false; the parser and the padded copy are per thread and
// reused from line to line.
bool simd_read(std::string_view line, dom::element& doc) {
  thread_local dom::parser parser;
  thread_local std::string padded;
  padded.assign(line);
  padded.resize(line.size() + simdjson::SIMDJSON_PADDING);
  return parser.parse(padded.data(), line.size(), false).get(doc) == simdjson::SUCCESS;
}

// The members of a request object simdjson read.
RequestMembers object_members(dom::element object) {
  RequestMembers r;
  r.object = true;
  for (const dom::key_value_pair kv : dom::object(object)) add_member(r, kv.key, to_json(kv.value));
  return r;
}

}  // namespace

Json parse_request(std::string_view line) {
  dom::element doc;
  if (!simd_read(line, doc)) return Json::parse(line);
  return to_json(doc);
}

RequestMembers request_members(const Json& request) {
  RequestMembers r;
  r.object = request.is_object();
  if (r.object)
    for (const auto& [key, value] : request.items()) add_member(r, key, value);
  return r;
}

std::variant<RequestMembers, Json> read_request(std::string_view line) {
  dom::element doc;
  if (!simd_read(line, doc)) return Json::parse(line);
  if (doc.type() == dom::element_type::OBJECT) return object_members(doc);
  return to_json(doc);
}

}  // namespace cellvisor::server::api
