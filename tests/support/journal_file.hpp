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

// A journal file opened read-only with SQLite; `each` runs a query and calls `row` per result row.
class JournalDb {
 public:
  explicit JournalDb(const std::filesystem::path& file) {
    if (sqlite3_open_v2(file.c_str(), &db_, SQLITE_OPEN_READONLY, nullptr) != SQLITE_OK) {
      sqlite3_close(db_);
      throw std::runtime_error("cannot open " + file.string());
    }
  }
  ~JournalDb() { sqlite3_close(db_); }
  JournalDb(const JournalDb&) = delete;
  JournalDb& operator=(const JournalDb&) = delete;

  void each(const std::string& sql, const std::function<void(sqlite3_stmt*)>& row) {
    sqlite3_stmt* s = nullptr;
    if (sqlite3_prepare_v2(db_, sql.c_str(), -1, &s, nullptr) != SQLITE_OK)
      throw std::runtime_error(sql + ": " + sqlite3_errmsg(db_));
    while (sqlite3_step(s) == SQLITE_ROW) row(s);
    sqlite3_finalize(s);
  }
  static std::string text(sqlite3_stmt* s, int i) {
    return std::string(reinterpret_cast<const char*>(sqlite3_column_text(s, i)));
  }

 private:
  sqlite3* db_ = nullptr;
};

// One event as the journal keeps it.
struct StoredEvent {
  std::int64_t run, seq;
  std::string kind;
  nlohmann::json data;
};

// Every event of every run, the number of runs and PRAGMA integrity_check's answer.
struct Stored {
  std::vector<StoredEvent> events;
  std::int64_t runs = 0;
  std::string integrity;
};

inline Stored read_journal(const std::filesystem::path& file) {
  JournalDb db(file);
  Stored out;
  db.each("PRAGMA integrity_check", [&](sqlite3_stmt* s) { out.integrity = JournalDb::text(s, 0); });
  db.each("SELECT count(*) FROM runs",
          [&](sqlite3_stmt* s) { out.runs = sqlite3_column_int64(s, 0); });
  db.each("SELECT run, seq, kind, data FROM events ORDER BY run, seq", [&](sqlite3_stmt* s) {
    out.events.push_back({sqlite3_column_int64(s, 0), sqlite3_column_int64(s, 1),
                          JournalDb::text(s, 2), nlohmann::json::parse(JournalDb::text(s, 3))});
  });
  return out;
}

}  // namespace cellvisor::test
