#include <algorithm>
#include <cellvisor/json_pointer.hpp>
#include <cellvisor/server/diagnostic.hpp>
#include <numeric>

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
  return cellvisor::json_pointer_token(key);
}

namespace {

std::size_t edit_distance(const std::string& a, const std::string& b) {
  std::vector<std::size_t> row(b.size() + 1);
  std::iota(row.begin(), row.end(), std::size_t{0});
  for (std::size_t i = 1; i <= a.size(); ++i) {
    std::size_t diagonal = row[0];
    row[0] = i;
    for (std::size_t j = 1; j <= b.size(); ++j) {
      const std::size_t up = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diagonal + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diagonal = up;
    }
  }
  return row[b.size()];
}

}  // namespace

std::string closest_match(const std::string& word, const std::vector<std::string>& known) {
  // A transposition ("robto") is two edits; a third of the word, at least two, is "close".
  const std::size_t allowed = std::max<std::size_t>(2, word.size() / 3);
  std::string best;
  std::size_t best_distance = allowed + 1;
  for (const auto& k : known) {
    const std::size_t d = edit_distance(word, k);
    if (d < best_distance && d < std::max(word.size(), k.size())) {
      best = k;
      best_distance = d;
    }
  }
  return best;
}

std::string did_you_mean(const std::string& word, const std::vector<std::string>& known) {
  const std::string m = closest_match(word, known);
  return m.empty() ? std::string() : " (did you mean \"" + m + "\"?)";
}

std::string quoted_list(const std::vector<std::string>& items, std::size_t limit) {
  std::string s;
  for (std::size_t i = 0; i < items.size() && i < limit; ++i)
    s += (i ? ", \"" : "\"") + items[i] + "\"";
  if (items.size() > limit) s += ", ... (" + std::to_string(items.size()) + " in all)";
  return s;
}

}  // namespace cellvisor::server
