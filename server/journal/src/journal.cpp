#include <sqlite3.h>

#include <cellvisor/server/journal.hpp>
#include <ctime>
#include <variant>

namespace cellvisor::server {

namespace {

// The schema of version 2 (docs/journal.md). Events are keyed by (run, seq) and clustered that
// way, so a run's events read in order; the indexes serve the kind, device and transition
// filters of journal.query within a run.
constexpr const char* kSchema = R"sql(
CREATE TABLE runs (
  id         INTEGER PRIMARY KEY AUTOINCREMENT,
  started_at TEXT NOT NULL,
  cell       TEXT NOT NULL,
  cell_file  TEXT NOT NULL,
  version    TEXT NOT NULL,
  cell_hash  TEXT
);
CREATE TABLE events (
  run        INTEGER NOT NULL REFERENCES runs(id),
  seq        INTEGER NOT NULL,
  time_ns    INTEGER NOT NULL,
  wall_ns    INTEGER NOT NULL,
  kind       TEXT NOT NULL,
  device     TEXT,
  transition TEXT,
  data       TEXT NOT NULL,
  PRIMARY KEY (run, seq)
) WITHOUT ROWID;
CREATE INDEX events_kind ON events(run, kind, seq);
CREATE INDEX events_device ON events(run, device, seq) WHERE device IS NOT NULL;
CREATE INDEX events_transition ON events(run, transition, seq) WHERE transition IS NOT NULL;
CREATE TABLE snapshots (
  run        INTEGER NOT NULL REFERENCES runs(id),
  seq        INTEGER NOT NULL,
  data       TEXT NOT NULL,
  PRIMARY KEY (run, seq)
) WITHOUT ROWID;
)sql";

// Version 1 to 2: the cell's hash of each run, and the supervisor's snapshots.
constexpr const char* kMigrateFrom1 = R"sql(
ALTER TABLE runs ADD COLUMN cell_hash TEXT;
CREATE TABLE snapshots (
  run        INTEGER NOT NULL REFERENCES runs(id),
  seq        INTEGER NOT NULL,
  data       TEXT NOT NULL,
  PRIMARY KEY (run, seq)
) WITHOUT ROWID;
)sql";

// A prepared statement that finalizes itself.
class Statement {
 public:
  Statement(sqlite3* db, const std::string& sql) {
    if (sqlite3_prepare_v2(db, sql.c_str(), static_cast<int>(sql.size()), &s_, nullptr) !=
        SQLITE_OK)
      s_ = nullptr;
  }
  ~Statement() { sqlite3_finalize(s_); }
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;
  explicit operator bool() const { return s_ != nullptr; }
  sqlite3_stmt* get() const { return s_; }

 private:
  sqlite3_stmt* s_ = nullptr;
};

std::string column_text(sqlite3_stmt* s, int i) {
  const unsigned char* t = sqlite3_column_text(s, i);
  return t ? reinterpret_cast<const char*>(t) : "";
}

// One row of `SELECT seq, time_ns, kind, data FROM events`, of run `run` of journal `file`.
Event event_row(sqlite3_stmt* s, const std::filesystem::path& file, std::int64_t run) {
  Event e;
  e.seq = static_cast<std::uint64_t>(sqlite3_column_int64(s, 0));
  e.time = TimePoint(Duration(sqlite3_column_int64(s, 1)));
  e.kind = column_text(s, 2);
  e.data = Json::parse(column_text(s, 3), nullptr, false);
  if (e.data.is_discarded())
    throw JournalError("journal " + file.string() + ": run " + std::to_string(run) + " event " +
                       std::to_string(e.seq) + ": its data is not JSON");
  return e;
}

std::string utc_now() {
  const auto now = std::chrono::system_clock::now();
  const std::time_t t = std::chrono::system_clock::to_time_t(now);
  const auto ms =
      std::chrono::duration_cast<std::chrono::milliseconds>(now.time_since_epoch()).count() % 1000;
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[40];
  const std::size_t n = std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%S", &tm);
  std::snprintf(buf + n, sizeof buf - n, ".%03dZ", static_cast<int>(ms));
  return buf;
}

// The name an event's data gives under `key`, as EventFilter reads it: only a string counts.
const std::string* named(const Json& data, const char* key) {
  auto it = data.find(key);
  return it != data.end() && it->is_string() ? &it->get_ref<const std::string&>() : nullptr;
}

JournalRun read_run(sqlite3_stmt* s) {
  return {sqlite3_column_int64(s, 0), column_text(s, 1), column_text(s, 2),
          column_text(s, 3),          column_text(s, 4), column_text(s, 5)};
}

constexpr const char* kRunColumns =
    "SELECT id, started_at, cell, cell_file, version, cell_hash FROM runs";

}  // namespace

Json JournalRun::to_json() const {
  return {{"id", id},           {"started_at", started_at},
          {"cell", cell},       {"cell_file", cell_file},
          {"version", version}, {"cell_hash", cell_hash}};
}

Journal::Journal(std::filesystem::path file, JournalOptions options) : file_(std::move(file)) {
  const int rc =
      sqlite3_open_v2(file_.c_str(), &db_, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE, nullptr);
  if (rc != SQLITE_OK) {
    const std::string why = db_ ? sqlite3_errmsg(db_) : sqlite3_errstr(rc);
    sqlite3_close(db_);
    db_ = nullptr;
    throw JournalError("journal " + file_.string() + ": cannot open: " + why);
  }
  try {
    sqlite3_extended_result_codes(db_, 1);
    sqlite3_busy_timeout(db_, static_cast<int>(options.busy_timeout.count()));
    create_or_check_schema();
    // WAL: readers (journal.query, another process) never block the appends, and a crash of
    // the process loses nothing that was committed.
    Statement wal(db_, "PRAGMA journal_mode=WAL");
    if (!wal || sqlite3_step(wal.get()) != SQLITE_ROW) fail("cannot switch to WAL mode");
    if (column_text(wal.get(), 0) != "wal")
      fail("cannot switch to WAL mode (it stays " + column_text(wal.get(), 0) + ")");
    exec(options.sync == JournalSync::full ? "PRAGMA synchronous=FULL"
                                           : "PRAGMA synchronous=NORMAL");
    const char* insert =
        "INSERT INTO events (run, seq, time_ns, wall_ns, kind, device, transition, data) VALUES "
        "(?,?,?,?,?,?,?,?)";
    if (sqlite3_prepare_v3(db_, insert, -1, SQLITE_PREPARE_PERSISTENT, &insert_, nullptr) !=
        SQLITE_OK)
      fail("cannot prepare the insert");
  } catch (...) {
    sqlite3_finalize(insert_);
    sqlite3_close(db_);
    throw;
  }
}

Journal::~Journal() {
  sqlite3_finalize(insert_);
  sqlite3_close(db_);
}

void Journal::fail(const std::string& what) const {
  throw JournalError("journal " + file_.string() + ": " + what + ": " + sqlite3_errmsg(db_));
}

void Journal::exec(const char* sql) const {
  char* err = nullptr;
  if (sqlite3_exec(db_, sql, nullptr, nullptr, &err) != SQLITE_OK) {
    const std::string why = err ? err : sqlite3_errmsg(db_);
    sqlite3_free(err);
    throw JournalError("journal " + file_.string() + ": " + why);
  }
}

void Journal::create_or_check_schema() {
  auto pragma_int = [&](const char* sql) -> std::int64_t {
    Statement s(db_, sql);
    if (!s || sqlite3_step(s.get()) != SQLITE_ROW) {
      // The first read of a file that is not SQLite fails here ("file is not a database").
      throw JournalError("journal " + file_.string() + ": not a cellvisor journal (" +
                         sqlite3_errmsg(db_) + ")");
    }
    return sqlite3_column_int64(s.get(), 0);
  };
  pragma_int("PRAGMA application_id");  // reads the header: refuses a file that is not SQLite
  exec("BEGIN IMMEDIATE");
  try {
    const auto app = pragma_int("PRAGMA application_id");
    const auto version = pragma_int("PRAGMA user_version");
    const auto objects = pragma_int("SELECT count(*) FROM sqlite_master");
    if (app == 0 && version == 0 && objects == 0) {
      exec(kSchema);
      exec(("PRAGMA application_id=" + std::to_string(kApplicationId)).c_str());
      exec(("PRAGMA user_version=" + std::to_string(kSchemaVersion)).c_str());
    } else if (app != kApplicationId) {
      throw JournalError(
          "journal " + file_.string() +
          ": not a cellvisor journal (an SQLite database of another program; give a new file)");
    } else if (version == 1) {
      exec(kMigrateFrom1);
      exec(("PRAGMA user_version=" + std::to_string(kSchemaVersion)).c_str());
      migrated_from_ = 1;
    } else if (version != kSchemaVersion) {
      throw JournalError("journal " + file_.string() + ": schema version " +
                         std::to_string(version) + ", this cellvisord reads version " +
                         std::to_string(kSchemaVersion) +
                         " (give a new file, or use the cellvisord that wrote it)");
    }
    exec("COMMIT");
  } catch (...) {
    sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
    throw;
  }
}

std::int64_t Journal::begin_run(const std::string& cell, const std::string& cell_file,
                                const std::string& version, const std::string& cell_hash) {
  Statement s(db_,
              "INSERT INTO runs (started_at, cell, cell_file, version, cell_hash) VALUES "
              "(?,?,?,?,?)");
  if (!s) fail("cannot begin a run");
  const std::string started = utc_now();
  sqlite3_bind_text(s.get(), 1, started.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_text(s.get(), 2, cell.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_text(s.get(), 3, cell_file.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_text(s.get(), 4, version.c_str(), -1, SQLITE_TRANSIENT);
  if (cell_hash.empty())
    sqlite3_bind_null(s.get(), 5);
  else
    sqlite3_bind_text(s.get(), 5, cell_hash.c_str(), -1, SQLITE_TRANSIENT);
  if (sqlite3_step(s.get()) != SQLITE_DONE) fail("cannot begin a run");
  run_ = sqlite3_last_insert_rowid(db_);
  return run_;
}

void Journal::append(const Event& e, const Json* snapshot) {
  if (!snapshot) return append_event(e);
  if (run_ == 0)
    throw JournalError("journal " + file_.string() + ": append before a run was begun");
  // The event and the state after it land together or not at all.
  if (sqlite3_exec(db_, "BEGIN IMMEDIATE", nullptr, nullptr, nullptr) != SQLITE_OK)
    throw JournalError("journal " + file_.string() + ": cannot append event " +
                       std::to_string(e.seq) + " (" + e.kind + "): " + sqlite3_errmsg(db_));
  try {
    append_event(e);
    Statement s(db_, "INSERT INTO snapshots (run, seq, data) VALUES (?,?,?)");
    if (!s) fail("cannot prepare the snapshot insert");
    const std::string data = snapshot->dump(-1, ' ', false, Json::error_handler_t::replace);
    sqlite3_bind_int64(s.get(), 1, run_);
    sqlite3_bind_int64(s.get(), 2, static_cast<sqlite3_int64>(e.seq));
    sqlite3_bind_text(s.get(), 3, data.data(), static_cast<int>(data.size()), SQLITE_STATIC);
    if (sqlite3_step(s.get()) != SQLITE_DONE)
      throw JournalError("journal " + file_.string() + ": cannot append event " +
                         std::to_string(e.seq) + " (" + e.kind +
                         ") with its snapshot: " + sqlite3_errmsg(db_));
    if (sqlite3_exec(db_, "COMMIT", nullptr, nullptr, nullptr) != SQLITE_OK)
      throw JournalError("journal " + file_.string() + ": cannot append event " +
                         std::to_string(e.seq) + " (" + e.kind + "): " + sqlite3_errmsg(db_));
  } catch (...) {
    sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
    throw;
  }
}

void Journal::append_event(const Event& e) {
  if (run_ == 0)
    throw JournalError("journal " + file_.string() + ": append before a run was begun");
  // Writes to a file that was removed or replaced would go nowhere anyone can read.
  int moved = 0;
  if (sqlite3_file_control(db_, "main", SQLITE_FCNTL_HAS_MOVED, &moved) == SQLITE_OK && moved)
    throw JournalError("journal " + file_.string() +
                       ": the file was removed or replaced since it was opened");
  const std::string data = e.data.dump(-1, ' ', false, Json::error_handler_t::replace);
  const auto wall = std::chrono::duration_cast<std::chrono::nanoseconds>(
                        std::chrono::system_clock::now().time_since_epoch())
                        .count();
  sqlite3_stmt* s = insert_;
  sqlite3_bind_int64(s, 1, run_);
  sqlite3_bind_int64(s, 2, static_cast<sqlite3_int64>(e.seq));
  sqlite3_bind_int64(s, 3, e.time.time_since_epoch().count());
  sqlite3_bind_int64(s, 4, wall);
  sqlite3_bind_text(s, 5, e.kind.data(), static_cast<int>(e.kind.size()), SQLITE_STATIC);
  const std::string* device = named(e.data, "device");
  const std::string* transition = named(e.data, "transition");
  if (device)
    sqlite3_bind_text(s, 6, device->data(), static_cast<int>(device->size()), SQLITE_STATIC);
  else
    sqlite3_bind_null(s, 6);
  if (transition)
    sqlite3_bind_text(s, 7, transition->data(), static_cast<int>(transition->size()),
                      SQLITE_STATIC);
  else
    sqlite3_bind_null(s, 7);
  sqlite3_bind_text(s, 8, data.data(), static_cast<int>(data.size()), SQLITE_STATIC);
  const int rc = sqlite3_step(s);
  const std::string why = rc == SQLITE_DONE ? std::string() : sqlite3_errmsg(db_);
  sqlite3_reset(s);
  sqlite3_clear_bindings(s);
  if (rc != SQLITE_DONE)
    throw JournalError("journal " + file_.string() + ": cannot append event " +
                       std::to_string(e.seq) + " (" + e.kind + "): " + why);
}

std::optional<UnfinishedRun> Journal::unfinished_run() const {
  auto all = runs();
  if (all.empty()) return std::nullopt;
  UnfinishedRun out;
  out.run = all.back();
  const sqlite3_int64 run = out.run.id;
  {
    Statement s(db_,
                "SELECT kind, json_extract(data, '$.state') FROM events WHERE run = ? AND kind IN "
                "('state', 'run.abandoned') ORDER BY seq DESC LIMIT 1");
    if (!s) fail("cannot read the last run");
    sqlite3_bind_int64(s.get(), 1, run);
    const int rc = sqlite3_step(s.get());
    if (rc == SQLITE_DONE) return std::nullopt;  // no state yet: nothing had begun
    if (rc != SQLITE_ROW) fail("cannot read the last run");
    const std::string kind = column_text(s.get(), 0), state = column_text(s.get(), 1);
    if (kind == "run.abandoned" || state == "Complete" || state == "Stopped" || state == "Aborted")
      return std::nullopt;
  }
  {
    Statement s(db_, "SELECT max(seq) FROM events WHERE run = ?");
    if (!s) fail("cannot read the last run");
    sqlite3_bind_int64(s.get(), 1, run);
    if (sqlite3_step(s.get()) != SQLITE_ROW) fail("cannot read the last run");
    out.last_seq = static_cast<std::uint64_t>(sqlite3_column_int64(s.get(), 0));
  }
  {
    Statement s(db_, "SELECT seq, data FROM snapshots WHERE run = ? ORDER BY seq DESC LIMIT 1");
    if (!s) fail("cannot read the snapshots");
    sqlite3_bind_int64(s.get(), 1, run);
    const int rc = sqlite3_step(s.get());
    if (rc == SQLITE_ROW) {
      out.snapshot_seq = static_cast<std::uint64_t>(sqlite3_column_int64(s.get(), 0));
      out.snapshot = Json::parse(column_text(s.get(), 1), nullptr, false);
      if (out.snapshot.is_discarded())
        throw JournalError("journal " + file_.string() + ": run " + std::to_string(run) +
                           " snapshot at event " + std::to_string(*out.snapshot_seq) +
                           ": its data is not JSON");
    } else if (rc != SQLITE_DONE) {
      fail("cannot read the snapshots");
    }
  }
  Statement s(db_,
              "SELECT seq, time_ns, kind, data FROM events WHERE run = ? AND seq > ? ORDER BY seq");
  if (!s) fail("cannot read the last run");
  sqlite3_bind_int64(s.get(), 1, run);
  sqlite3_bind_int64(s.get(), 2, static_cast<sqlite3_int64>(out.snapshot_seq.value_or(0)));
  int rc;
  while ((rc = sqlite3_step(s.get())) == SQLITE_ROW) {
    out.tail.push_back(event_row(s.get(), file_, run));
  }
  if (rc != SQLITE_DONE) fail("cannot read the last run");
  return out;
}

void Journal::abandon_run(const UnfinishedRun& run, const std::string& reason) {
  const auto current = run_;
  run_ = run.run.id;
  Event e;
  e.seq = run.last_seq + 1;
  e.time = run.tail.empty() ? TimePoint{} : run.tail.back().time;
  e.kind = "run.abandoned";
  e.data = {{"run", run.run.id}, {"reason", reason}};
  try {
    append_event(e);
  } catch (...) {
    run_ = current;
    throw;
  }
  run_ = current;
}

std::optional<JournalRun> Journal::find_run(std::int64_t id) const {
  Statement s(db_, std::string(kRunColumns) + " WHERE id = ?");
  if (!s) fail("cannot read the runs");
  sqlite3_bind_int64(s.get(), 1, id);
  const int rc = sqlite3_step(s.get());
  if (rc == SQLITE_ROW) return read_run(s.get());
  if (rc != SQLITE_DONE) fail("cannot read the runs");
  return std::nullopt;
}

std::vector<JournalRun> Journal::runs() const {
  Statement s(db_, std::string(kRunColumns) + " ORDER BY id");
  if (!s) fail("cannot read the runs");
  std::vector<JournalRun> out;
  int rc;
  while ((rc = sqlite3_step(s.get())) == SQLITE_ROW) out.push_back(read_run(s.get()));
  if (rc != SQLITE_DONE) fail("cannot read the runs");
  return out;
}

JournalPage Journal::query(const JournalQuery& q) const {
  JournalPage page;
  const std::int64_t run = q.run.value_or(run_);
  auto found = find_run(run);
  if (!found) {
    auto all = runs();
    std::string there = all.empty() ? "it holds no runs"
                                    : "it holds runs " + std::to_string(all.front().id) + " to " +
                                          std::to_string(all.back().id);
    throw JournalUnknownRun("journal " + file_.string() + ": no run " + std::to_string(run) + " (" +
                            there + ")");
  }
  page.run = std::move(*found);

  using Value = std::variant<std::int64_t, std::string>;
  std::vector<Value> values;
  std::string sql = "SELECT seq, time_ns, kind, data FROM events WHERE run = ? AND seq > ?";
  values.emplace_back(run);
  values.emplace_back(static_cast<std::int64_t>(q.since));
  if (q.until) {
    sql += " AND seq <= ?";
    values.emplace_back(static_cast<std::int64_t>(*q.until));
  }
  if (!q.kinds.empty()) {
    sql += " AND (";
    bool first = true;
    for (const auto& k : q.kinds) {
      sql += first ? "" : " OR ";
      sql += "kind = ? OR substr(kind, 1, ?) = ?";
      values.emplace_back(k);
      values.emplace_back(static_cast<std::int64_t>(k.size() + 1));
      values.emplace_back(k + ".");
      first = false;
    }
    sql += ")";
  }
  auto in_list = [&](const char* column, const std::set<std::string>& names) {
    if (names.empty()) return;
    sql += std::string(" AND ") + column + " IN (";
    for (std::size_t i = 0; i < names.size(); ++i) sql += i ? ",?" : "?";
    sql += ")";
    for (const auto& n : names) values.emplace_back(n);
  };
  in_list("device", q.devices);
  in_list("transition", q.transitions);
  if (q.from_time) {
    sql += " AND time_ns >= ?";
    values.emplace_back(static_cast<std::int64_t>(q.from_time->time_since_epoch().count()));
  }
  if (q.to_time) {
    sql += " AND time_ns <= ?";
    values.emplace_back(static_cast<std::int64_t>(q.to_time->time_since_epoch().count()));
  }
  const std::size_t limit = std::min(std::max<std::size_t>(q.limit, 1), JournalQuery::kMaxLimit);
  sql += q.descending ? " ORDER BY seq DESC LIMIT ?" : " ORDER BY seq LIMIT ?";
  values.emplace_back(
      static_cast<std::int64_t>(limit + 1));  // one more tells whether there are more

  Statement s(db_, sql);
  if (!s) fail("cannot query");
  for (std::size_t i = 0; i < values.size(); ++i) {
    const int at = static_cast<int>(i + 1);
    if (auto* n = std::get_if<std::int64_t>(&values[i]))
      sqlite3_bind_int64(s.get(), at, *n);
    else {
      const auto& t = std::get<std::string>(values[i]);
      sqlite3_bind_text(s.get(), at, t.data(), static_cast<int>(t.size()), SQLITE_STATIC);
    }
  }
  int rc;
  while ((rc = sqlite3_step(s.get())) == SQLITE_ROW) {
    if (page.events.size() == limit) {
      page.more = true;
      break;
    }
    page.events.push_back(event_row(s.get(), file_, run));
  }
  if (rc != SQLITE_ROW && rc != SQLITE_DONE) fail("cannot query");
  return page;
}

std::size_t Journal::keep_runs(std::size_t keep) {
  keep = std::max<std::size_t>(keep, 1);
  exec("BEGIN IMMEDIATE");
  try {
    // Another cellvisord may share the file and have begun a later run: ours stays regardless.
    const std::string older = "SELECT id FROM runs WHERE id != " + std::to_string(run_) +
                              " ORDER BY id DESC LIMIT -1 OFFSET " +
                              std::to_string(run_ ? keep - 1 : keep);
    exec(("DELETE FROM events WHERE run IN (" + older + ")").c_str());
    exec(("DELETE FROM snapshots WHERE run IN (" + older + ")").c_str());
    exec(("DELETE FROM runs WHERE id IN (" + older + ")").c_str());
    const auto removed = static_cast<std::size_t>(sqlite3_changes(db_));
    exec("COMMIT");
    return removed;
  } catch (...) {
    sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
    throw;
  }
}

}  // namespace cellvisor::server
