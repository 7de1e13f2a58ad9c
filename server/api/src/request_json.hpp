// Reading a request line into a JSON document, as the JSON library's own parser reads it.
#pragma once

#include <nlohmann/json.hpp>
#include <string_view>

namespace cellvisor::server::api {

using Json = nlohmann::json;

// The document of a request line: the same value, and the same exceptions for a line that is
// not JSON, as Json::parse(line) gives. simdjson reads the line and the document is built
// from what it read; a line simdjson refuses (not JSON, or a number past 64 bits, which
// nlohmann-json reads as a double) goes to Json::parse, so what is refused, and how, is
// nlohmann-json's alone. The line's nesting must already be within kMaxJsonNesting.
Json parse_request(std::string_view line);

}  // namespace cellvisor::server::api
