// Reading a request line into a JSON document, as the JSON library's own parser reads it.
#pragma once

#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <variant>

namespace cellvisor::server::api {

using Json = nlohmann::json;

// The document of a request line: the same value, and the same exceptions for a line that is
// not JSON, as Json::parse(line) gives. simdjson reads the line and the document is built
// from what it read; a line simdjson refuses (not JSON, or a number past 64 bits, which
// nlohmann-json reads as a double) goes to Json::parse, so what is refused, and how, is
// nlohmann-json's alone. The line's nesting must already be within kMaxJsonNesting.
Json parse_request(std::string_view line);

// The members of one JSON-RPC request, as the dispatcher checks them: each one present, with
// its value, and the name of another member if there is one (the first in key order).
struct RequestMembers {
  bool object = false;  // false: the request is not a JSON object
  std::optional<Json> id, jsonrpc, method, params;
  std::optional<std::string> unknown;
};
RequestMembers request_members(const Json& request);
// What the dispatcher reads of a line, read once. A line that simdjson reads as one request
// object gives its members straight away (no document of the request is built, only the values
// of its members): those request_members(Json::parse(line)) gives. Any other line (an array, a
// scalar, or a line simdjson refuses) gives its document, as parse_request gives it, with its
// exceptions. The nesting must be within kMaxJsonNesting.
std::variant<RequestMembers, Json> read_request(std::string_view line);

}  // namespace cellvisor::server::api
