// A journal file read back with SQLite on its own, as another program would: its integrity, its
// runs and every event (tests that need sqlite3 link SQLite::SQLite3).
#pragma once

#include <sqlite3.h>

#include <cstdint>
#include <filesystem>
#include <functional>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

namespace cellvisor::test {

// One event as the journal keeps it.
struct StoredEvent {
  std::int64_t run, seq;
  std::string kind;
  nlohmann::json data;
};

struct Stored {
  std::vector<StoredEvent> events;
  std::int64_t runs = 0;
  std::string integrity;
};

inline Stored read_journal(const std::filesystem::path& file) {
  sqlite3* db = nullptr;
  if (sqlite3_open_v2(file.c_str(), &db, SQLITE_OPEN_READONLY, nullptr) != SQLITE_OK) {
    sqlite3_close(db);
    throw std::runtime_error("cannot open " + file.string());
  }
  Stored out;
  auto each = [&](const std::string& sql, const std::function<void(sqlite3_stmt*)>& row) {
    sqlite3_stmt* s = nullptr;
    if (sqlite3_prepare_v2(db, sql.c_str(), -1, &s, nullptr) != SQLITE_OK)
      throw std::runtime_error(sql + ": " + sqlite3_errmsg(db));
    while (sqlite3_step(s) == SQLITE_ROW) row(s);
    sqlite3_finalize(s);
  };
  auto text = [](sqlite3_stmt* s, int i) {
    return std::string(reinterpret_cast<const char*>(sqlite3_column_text(s, i)));
  };
  each("PRAGMA integrity_check", [&](sqlite3_stmt* s) { out.integrity = text(s, 0); });
  each("SELECT count(*) FROM runs",
       [&](sqlite3_stmt* s) { out.runs = sqlite3_column_int64(s, 0); });
  each("SELECT run, seq, kind, data FROM events ORDER BY run, seq", [&](sqlite3_stmt* s) {
    out.events.push_back({sqlite3_column_int64(s, 0), sqlite3_column_int64(s, 1), text(s, 2),
                          nlohmann::json::parse(text(s, 3))});
  });
  sqlite3_close(db);
  return out;
}

}  // namespace cellvisor::test
