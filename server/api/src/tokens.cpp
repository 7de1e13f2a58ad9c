#include <cellvisor/server/api/tokens.hpp>
#include <fstream>
#include <map>
#include <openssl/evp.h>
#include <sstream>
#include <stdexcept>

namespace cellvisor::server::api {

const char* to_string(Role r) {
  switch (r) {
    case Role::None: return "none";
    case Role::Observer: return "observer";
    case Role::Operator: return "operator";
    case Role::Admin: return "admin";
  }
  return "none";
}

std::optional<Role> parse_role(std::string_view s) {
  std::string l(s);
  for (auto& c : l) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (l == "observer") return Role::Observer;
  if (l == "operator") return Role::Operator;
  if (l == "admin") return Role::Admin;
  return std::nullopt;
}

std::string sha256_hex(std::string_view text) {
  unsigned char digest[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  if (EVP_Digest(text.data(), text.size(), digest, &len, EVP_sha256(), nullptr) != 1)
    throw std::runtime_error("SHA-256 is not available from OpenSSL");
  static const char* hex = "0123456789abcdef";
  std::string out;
  out.reserve(len * 2);
  for (unsigned int i = 0; i < len; ++i) {
    out.push_back(hex[digest[i] >> 4]);
    out.push_back(hex[digest[i] & 0xf]);
  }
  return out;
}

namespace {
bool is_digest(const std::string& s) {
  if (s.size() != 64) return false;
  for (char c : s)
    if (!std::isxdigit(static_cast<unsigned char>(c))) return false;
  return true;
}
}  // namespace

TokenStore TokenStore::load(const std::filesystem::path& file) {
  std::ifstream in(file);
  if (!in) throw std::runtime_error(file.string() + ": cannot read the tokens file");
  std::stringstream ss;
  ss << in.rdbuf();
  return parse(ss.str(), file.string());
}

TokenStore TokenStore::parse(std::string_view text, const std::string& origin) {
  TokenStore store;
  std::istringstream in{std::string(text)};
  std::string line;
  int n = 0;
  std::map<std::string, std::pair<int, std::string>> seen;  // digest -> line and role that grant it
  while (std::getline(in, line)) {
    ++n;
    std::istringstream ls(line);
    std::string role, digest, label;
    if (!(ls >> role) || role.front() == '#') continue;
    const std::string where = origin + ":" + std::to_string(n) + ": ";
    auto r = parse_role(role);
    if (!r) throw std::runtime_error(where + "unknown role \"" + role + "\" (observer, operator or admin)");
    if (!(ls >> digest)) throw std::runtime_error(where + "expected ROLE SHA256HEX [LABEL]");
    if (!is_digest(digest))
      throw std::runtime_error(where + "the second field must be the token's SHA-256 as 64 hex digits "
                                       "(cellctl hash-token prints it)");
    std::getline(ls >> std::ws, label);
    if (label.empty()) label = role + "@line" + std::to_string(n);
    // One token, one role: with two lines for one digest, which grant applies would be a guess.
    for (auto& c : digest) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    auto [it, fresh] = seen.try_emplace(digest, n, role);
    if (!fresh)
      throw std::runtime_error(where + "this token's digest is already listed on line " +
                               std::to_string(it->second.first) + " (as " + it->second.second +
                               "); a token may appear once, with one role");
    store.add(*r, digest, label);
  }
  return store;
}

void TokenStore::add(Role role, const std::string& digest, std::string label) {
  std::string d = digest;
  for (auto& c : d) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  grants_[d] = Grant{role, std::move(label)};
}

std::optional<TokenStore::Grant> TokenStore::find(std::string_view token) const {
  if (token.empty()) return std::nullopt;
  auto it = grants_.find(sha256_hex(token));
  if (it == grants_.end()) return std::nullopt;
  return it->second;
}

}  // namespace cellvisor::server::api
