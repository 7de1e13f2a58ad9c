#include <cellvisor/server/diagnostic.hpp>

namespace cellvisor::server {

std::string Diagnostic::to_string() const {
  std::string s = file;
  if (!s.empty()) s += ": ";
  s += (pointer.empty() ? std::string("/") : pointer) + ": " + message;
  return s;
}

static std::string join(const std::vector<Diagnostic>& ds) {
  std::string s;
  for (const auto& d : ds) {
    if (!s.empty()) s += "\n";
    s += d.to_string();
  }
  return s;
}

CellError::CellError(std::vector<Diagnostic> diagnostics)
    : std::runtime_error(join(diagnostics)), diagnostics_(std::move(diagnostics)) {}

std::string pointer_token(const std::string& key) {
  std::string out;
  for (char c : key) {
    if (c == '~') out += "~0";
    else if (c == '/') out += "~1";
    else out += c;
  }
  return out;
}

}  // namespace cellvisor::server
