// Who may do what over the control API: roles, and the tokens file that grants them.
// Tokens are kept only as SHA-256 digests, so the file and the process never hold a secret.
#pragma once

#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <string_view>

namespace cellvisor::server::api {

// Ordered: each role may do everything the roles before it may.
enum class Role { None = 0, Observer = 1, Operator = 2, Admin = 3 };

const char* to_string(Role r);
// "observer", "operator", "admin" (case-insensitive); nothing for anything else.
std::optional<Role> parse_role(std::string_view s);

// Lower-case hexadecimal SHA-256 of the bytes of `text`.
std::string sha256_hex(std::string_view text);

// The tokens file: one grant per line, `ROLE SHA256HEX [LABEL]`; blank lines and lines starting
// with '#' are skipped. The label names the grant in logs (the token itself is never logged).
class TokenStore {
 public:
  struct Grant {
    Role role = Role::None;
    std::string label;
  };

  // Throws std::runtime_error naming the file and line of the first bad line (a digest listed
  // twice is one).
  static TokenStore load(const std::filesystem::path& file);
  static TokenStore parse(std::string_view text, const std::string& origin);

  void add(Role role, const std::string& sha256_hex_digest, std::string label = {});
  // The grant of a presented (clear) token, if any.
  std::optional<Grant> find(std::string_view token) const;
  std::size_t size() const { return grants_.size(); }
  bool empty() const { return grants_.empty(); }

 private:
  std::map<std::string, Grant, std::less<>> grants_;  // by digest
};

}  // namespace cellvisor::server::api
