#pragma once

#include <stdexcept>
#include <string>
#include <vector>

namespace cellvisor::server {

// One located problem in an input file: "cells/x.json: /net/transitions/t/do/device: no device".
struct Diagnostic {
  std::string file;
  std::string pointer;  // JSON pointer, "" for the whole document
  std::string message;

  std::string to_string() const;
};

// Thrown with every problem found, not just the first.
class CellError : public std::runtime_error {
 public:
  explicit CellError(std::vector<Diagnostic> diagnostics);
  const std::vector<Diagnostic>& diagnostics() const { return diagnostics_; }

 private:
  std::vector<Diagnostic> diagnostics_;
};

// Escapes a key for use as a JSON pointer token (RFC 6901).
std::string pointer_token(const std::string& key);

// The closest of `known` to a misspelt `word` (a typo or two away), or "" if none is close.
std::string closest_match(const std::string& word, const std::vector<std::string>& known);
// For a message about an unknown name: ` (did you mean "robot"?)` when one is close, "" if not.
std::string did_you_mean(const std::string& word, const std::vector<std::string>& known);
// "robot", "press", "oven": each quoted, comma-separated; at most `limit`, then ", ... (N in all)".
std::string quoted_list(const std::vector<std::string>& items, std::size_t limit = 20);

}  // namespace cellvisor::server
