// The event journal on real SQLite files: appends come back in the form subscribers get them,
// every filter of journal.query narrows what it should, reopening a file begins a new run,
// retention drops the oldest runs, and files that are not journals (or are locked or removed
// under it) are refused with a message naming them. The files are also read with SQLite on its
// own, to check the documented schema rather than only what the Journal class says.
#include <gtest/gtest.h>
#include <sqlite3.h>

#include <cellvisor/server/journal.hpp>
#include <filesystem>
#include <fstream>

using namespace cellvisor;
using namespace cellvisor::server;
namespace fs = std::filesystem;

namespace {

fs::path scratch(const std::string& name) {
  fs::path p = fs::path(::testing::TempDir()) / ("journal_test_" + name + ".db");
  for (const char* suffix : {"", "-wal", "-shm"}) fs::remove(p.string() + suffix);
  return p;
}

Event event(std::uint64_t seq, double t, std::string kind, Json data = Json::object()) {
  return {seq, TimePoint(from_seconds(t)), std::move(kind), std::move(data)};
}

// A short run of a cell: states, a step on each of two devices, a fault.
std::vector<Event> sample_run() {
  return {
      event(1, 0.0, "state", {{"state", "Resetting"}, {"from", "Stopped"}}),
      event(2, 0.0, "device.state", {{"device", "press"}, {"state", "active"}}),
      event(3, 0.0, "state", {{"state", "Idle"}, {"from", "Resetting"}}),
      event(4, 1.0, "step.start",
            {{"device", "robot"}, {"transition", "load"}, {"instruction", "pick"}, {"id", 1}}),
      event(5, 1.5, "step.complete",
            {{"device", "robot"},
             {"transition", "load"},
             {"instruction", "pick"},
             {"id", 1},
             {"duration", 0.5}}),
      event(6, 1.5, "step.start",
            {{"device", "press"}, {"transition", "form"}, {"instruction", "form"}, {"id", 2}}),
      event(7, 2.25, "step.fail",
            {{"device", "press"},
             {"transition", "form"},
             {"error", {{"code", "jam"}, {"message", "stuck"}}}}),
      event(8, 2.25, "device.fault", {{"device", "press"}, {"code", "jam"}, {"message", "stuck"}}),
      event(9, 3.0, "stepper",
            {{"device", 7}}),  // a kind that only starts like "step"; a device that is no name
  };
}

std::vector<std::uint64_t> seqs(const JournalPage& p) {
  std::vector<std::uint64_t> out;
  for (const auto& e : p.events) out.push_back(e.seq);
  return out;
}

// SQLite on its own, as a user's sqlite3 shell would see the file.
class Db {
 public:
  explicit Db(const fs::path& p) {
    if (sqlite3_open(p.c_str(), &db_) != SQLITE_OK)
      throw std::runtime_error("cannot open " + p.string());
  }
  ~Db() { sqlite3_close(db_); }
  void exec(const std::string& sql) {
    char* err = nullptr;
    if (sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &err) != SQLITE_OK) {
      std::string e = err ? err : "?";
      sqlite3_free(err);
      throw std::runtime_error(sql + ": " + e);
    }
  }
  // Every row of the first column, as text.
  std::vector<std::string> column(const std::string& sql) {
    sqlite3_stmt* s = nullptr;
    if (sqlite3_prepare_v2(db_, sql.c_str(), -1, &s, nullptr) != SQLITE_OK)
      throw std::runtime_error(sql + ": " + sqlite3_errmsg(db_));
    std::vector<std::string> out;
    while (sqlite3_step(s) == SQLITE_ROW) {
      auto t = sqlite3_column_text(s, 0);
      out.emplace_back(t ? reinterpret_cast<const char*>(t) : "NULL");
    }
    sqlite3_finalize(s);
    return out;
  }
  std::string one(const std::string& sql) {
    auto c = column(sql);
    return c.empty() ? "" : c.front();
  }

 private:
  sqlite3* db_ = nullptr;
};

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const JournalError& e) {
    return e.what();
  }
  return "(no error)";
}

}  // namespace

TEST(Journal, AppendedEventsComeBackAsSubscribersGetThem) {
  const auto file = scratch("roundtrip");
  const auto run = sample_run();
  {
    Journal j(file);
    EXPECT_EQ(j.begin_run("api-test", "/cells/api.json", "0.1.0"), 1);
    for (const auto& e : run) j.append(e);
    const auto page = j.query({});
    ASSERT_EQ(page.events.size(), run.size());
    EXPECT_FALSE(page.more);
    for (std::size_t i = 0; i < run.size(); ++i)
      EXPECT_EQ(page.events[i].to_json(), run[i].to_json()) << i;
    EXPECT_EQ(page.run.id, 1);
    EXPECT_EQ(page.run.cell, "api-test");
    EXPECT_EQ(page.run.cell_file, "/cells/api.json");
    EXPECT_EQ(page.run.version, "0.1.0");
    EXPECT_EQ(page.run.started_at.size(), 24u) << page.run.started_at;  // 2024-01-02T03:04:05.678Z
  }
  // The documented schema, read without the Journal class.
  Db db(file);
  EXPECT_EQ(db.one("PRAGMA user_version"), "2");
  EXPECT_EQ(db.one("PRAGMA application_id"), std::to_string(Journal::kApplicationId));
  EXPECT_EQ(db.one("PRAGMA journal_mode"), "wal");
  EXPECT_EQ(db.one("SELECT count(*) FROM events WHERE run = 1"), "9");
  EXPECT_EQ(db.one("SELECT time_ns FROM events WHERE run = 1 AND seq = 7"), "2250000000");
  EXPECT_EQ(db.one("SELECT device || ' ' || transition FROM events WHERE seq = 4"), "robot load");
  EXPECT_EQ(db.one("SELECT device FROM events WHERE seq = 9"), "NULL");
  EXPECT_EQ(Json::parse(db.one("SELECT data FROM events WHERE seq = 8")), run[7].data);
  const auto wall = std::stoll(db.one("SELECT wall_ns FROM events WHERE seq = 1"));
  const auto now = std::chrono::duration_cast<std::chrono::nanoseconds>(
                       std::chrono::system_clock::now().time_since_epoch())
                       .count();
  EXPECT_LE(wall, now);
  EXPECT_GT(wall, now - std::chrono::nanoseconds(std::chrono::hours(1)).count());
  EXPECT_EQ(db.one("SELECT cell FROM runs WHERE id = 1"), "api-test");
}

TEST(Journal, FiltersNarrowTheQuery) {
  Journal j(scratch("filters"));
  j.begin_run("c", "c.json", "v");
  for (const auto& e : sample_run()) j.append(e);
  auto q = [&](auto set) {
    JournalQuery query;
    set(query);
    return seqs(j.query(query));
  };
  using V = std::vector<std::uint64_t>;
  EXPECT_EQ(q([](auto& x) {
              x.since = 3;
              x.until = 6;
            }),
            (V{4, 5, 6}));
  EXPECT_EQ(q([](auto& x) { x.kinds = {"step"}; }), (V{4, 5, 6, 7}));  // not "stepper"
  EXPECT_EQ(q([](auto& x) { x.kinds = {"step.fail", "state"}; }), (V{1, 3, 7}));
  EXPECT_EQ(q([](auto& x) { x.kinds = {"device"}; }), (V{2, 8}));
  EXPECT_EQ(q([](auto& x) { x.devices = {"press"}; }), (V{2, 6, 7, 8}));
  EXPECT_EQ(q([](auto& x) {
              x.devices = {"press", "robot"};
              x.kinds = {"step"};
            }),
            (V{4, 5, 6, 7}));
  EXPECT_EQ(q([](auto& x) { x.transitions = {"form"}; }), (V{6, 7}));
  EXPECT_EQ(q([](auto& x) { x.devices = {"7"}; }), (V{}));
  EXPECT_EQ(q([](auto& x) {
              x.from_time = TimePoint(from_seconds(1.5));
              x.to_time = TimePoint(from_seconds(2.25));
            }),
            (V{5, 6, 7, 8}));
  EXPECT_EQ(q([](auto& x) {
              x.descending = true;
              x.limit = 3;
            }),
            (V{9, 8, 7}));
  EXPECT_EQ(q([](auto& x) { x.kinds = {"nothing"}; }), (V{}));

  JournalQuery page;
  page.limit = 4;
  auto first = j.query(page);
  EXPECT_EQ(seqs(first), (V{1, 2, 3, 4}));
  EXPECT_TRUE(first.more);
  page.since = 8;
  auto last = j.query(page);
  EXPECT_EQ(seqs(last), (V{9}));
  EXPECT_FALSE(last.more);
}

TEST(Journal, ALimitAboveTheCapIsCut) {
  Journal j(scratch("cap"));
  j.begin_run("c", "c.json", "v");
  const std::size_t n = JournalQuery::kMaxLimit + 5;
  for (std::size_t i = 1; i <= n; ++i)
    j.append(event(i, 0.001 * static_cast<double>(i), "fire", {{"transition", "t"}}));
  JournalQuery q;
  q.limit = 1'000'000;
  auto page = j.query(q);
  EXPECT_EQ(page.events.size(), JournalQuery::kMaxLimit);
  EXPECT_TRUE(page.more);
  EXPECT_EQ(page.events.back().seq, JournalQuery::kMaxLimit);
  EXPECT_EQ(j.query({}).events.size(), JournalQuery::kDefaultLimit);
}

TEST(Journal, ReopeningAFileBeginsANewRunAndKeepsTheOldOnes) {
  const auto file = scratch("reopen");
  {
    Journal j(file);
    j.begin_run("first", "a.json", "v");
    for (const auto& e : sample_run()) j.append(e);
  }
  Journal j(file);
  EXPECT_EQ(j.begin_run("second", "b.json", "v"), 2);
  j.append(event(1, 0.0, "state", {{"state", "Resetting"}}));
  EXPECT_EQ(j.query({}).events.size(), 1u);
  EXPECT_EQ(j.query({}).run.cell, "second");
  JournalQuery old;
  old.run = 1;
  EXPECT_EQ(j.query(old).events.size(), 9u);
  EXPECT_EQ(j.query(old).run.cell, "first");
  ASSERT_EQ(j.runs().size(), 2u);
  old.run = 5;
  try {
    j.query(old);
    FAIL() << "run 5 does not exist";
  } catch (const JournalUnknownRun& e) {
    EXPECT_NE(std::string(e.what()).find("no run 5 (it holds runs 1 to 2)"), std::string::npos)
        << e.what();
  }
}

TEST(Journal, KeepRunsDropsTheOldestRunsAndTheirEvents) {
  const auto file = scratch("keep");
  for (int i = 0; i < 4; ++i) {
    Journal j(file);
    j.begin_run("run" + std::to_string(i + 1), "c.json", "v");
    for (const auto& e : sample_run()) j.append(e);
    if (i == 3) {
      EXPECT_EQ(j.keep_runs(2), 2u);
      EXPECT_EQ(j.keep_runs(2), 0u);
    }
  }
  Db db(file);
  EXPECT_EQ(db.column("SELECT id FROM runs ORDER BY id"), (std::vector<std::string>{"3", "4"}));
  EXPECT_EQ(db.column("SELECT DISTINCT run FROM events ORDER BY run"),
            (std::vector<std::string>{"3", "4"}));
  // Run numbers are never reused.
  Journal j(file);
  j.keep_runs(1);
  EXPECT_EQ(j.begin_run("next", "c.json", "v"), 5);
}

TEST(Journal, RefusesFilesThatAreNotCellvisorJournals) {
  const auto text = scratch("text");
  std::ofstream(text) << "robot,place\n1,2\n";
  EXPECT_NE(error_of([&] {
              Journal j(text);
            }).find("journal " + text.string() + ": not a cellvisor journal"),
            std::string::npos)
      << error_of([&] { Journal j(text); });

  const auto other = scratch("other");
  Db(other).exec("CREATE TABLE parts (id INTEGER)");
  EXPECT_NE(error_of([&] {
              Journal j(other);
            }).find("not a cellvisor journal (an SQLite database of another program"),
            std::string::npos)
      << error_of([&] { Journal j(other); });
  // Refusing the file left it alone.
  EXPECT_EQ(Db(other).one("PRAGMA journal_mode"), "delete");

  const auto newer = scratch("newer");
  { Journal j(newer); }
  Db(newer).exec("PRAGMA user_version = 3");
  EXPECT_NE(
      error_of([&] { Journal j(newer); }).find("schema version 3, this cellvisord reads version 2"),
      std::string::npos)
      << error_of([&] { Journal j(newer); });

  EXPECT_NE(error_of([] {
              Journal j("/no/such/dir/j.db");
            }).find("journal /no/such/dir/j.db: cannot open"),
            std::string::npos);

  // An empty file (touch j.db) is a new journal.
  const auto empty = scratch("empty");
  std::ofstream{empty};
  Journal j(empty);
  EXPECT_EQ(j.begin_run("c", "c.json", "v"), 1);
}

TEST(Journal, AppendFailsWhileAnotherConnectionHoldsTheWriteLock) {
  const auto file = scratch("locked");
  Journal j(file, {JournalSync::normal, std::chrono::milliseconds(20)});
  j.begin_run("c", "c.json", "v");
  j.append(event(1, 0, "state"));
  Db other(file);
  other.exec("BEGIN IMMEDIATE");
  const std::string err = error_of([&] { j.append(event(2, 0, "state")); });
  EXPECT_NE(
      err.find("journal " + file.string() + ": cannot append event 2 (state): database is locked"),
      std::string::npos)
      << err;
  // Reading is not blocked by the writer.
  EXPECT_EQ(j.query({}).events.size(), 1u);
  other.exec("ROLLBACK");
  j.append(event(2, 0, "state"));
  EXPECT_EQ(j.query({}).events.size(), 2u);
}

TEST(Journal, AppendFailsOnceTheFileIsRemoved) {
  const auto file = scratch("removed");
  Journal j(file);
  j.begin_run("c", "c.json", "v");
  j.append(event(1, 0, "state"));
  fs::remove(file);
  const std::string err = error_of([&] { j.append(event(2, 0, "state")); });
  EXPECT_NE(err.find("journal " + file.string() +
                     ": the file was removed or replaced since it was opened"),
            std::string::npos)
      << err;
}

TEST(Journal, AppendWithoutARunIsRefused) {
  Journal j(scratch("norun"));
  EXPECT_NE(error_of([&] { j.append(event(1, 0, "state")); }).find("append before a run was begun"),
            std::string::npos);
}

TEST(Journal, FullSyncAppendsToo) {
  const auto file = scratch("full");
  {
    Journal j(file, {JournalSync::full});
    j.begin_run("c", "c.json", "v");
    for (const auto& e : sample_run()) j.append(e);
  }
  EXPECT_EQ(Db(file).one("SELECT count(*) FROM events"), "9");
}

TEST(Journal, AVersion1FileIsMigratedAndKeepsItsRuns) {
  const auto file = scratch("v1");
  {
    // A journal as version 1 wrote it (docs/journal.md of that version), with one run.
    Db db(file);
    db.exec(R"sql(
      CREATE TABLE runs (id INTEGER PRIMARY KEY AUTOINCREMENT, started_at TEXT NOT NULL,
                         cell TEXT NOT NULL, cell_file TEXT NOT NULL, version TEXT NOT NULL);
      CREATE TABLE events (run INTEGER NOT NULL REFERENCES runs(id), seq INTEGER NOT NULL,
                           time_ns INTEGER NOT NULL, wall_ns INTEGER NOT NULL, kind TEXT NOT NULL,
                           device TEXT, transition TEXT, data TEXT NOT NULL,
                           PRIMARY KEY (run, seq)) WITHOUT ROWID;
      INSERT INTO runs VALUES (1, '2025-01-01T00:00:00.000Z', 'old', '/old.json', '0.0.9');
      INSERT INTO events VALUES (1, 1, 0, 0, 'state', NULL, NULL, '{"state":"Execute"}');
      PRAGMA application_id = 1129728590;
      PRAGMA user_version = 1;
    )sql");
  }
  Journal j(file);
  EXPECT_EQ(j.migrated_from(), 1);
  EXPECT_EQ(Db(file).one("PRAGMA user_version"), "2");
  auto runs = j.runs();
  ASSERT_EQ(runs.size(), 1u);
  EXPECT_EQ(runs[0].cell, "old");
  EXPECT_EQ(runs[0].cell_hash, "");
  // Its unfinished run is offered, with no snapshot and no hash to compare.
  auto u = j.unfinished_run();
  ASSERT_TRUE(u);
  EXPECT_EQ(u->run.id, 1);
  EXPECT_FALSE(u->snapshot_seq);
  EXPECT_EQ(u->tail.size(), 1u);
  j.begin_run("new", "/new.json", "0.1.0", "abc");
  EXPECT_EQ(j.runs().back().cell_hash, "abc");
}

TEST(Journal, ASnapshotGoesWithItsEventAndTheUnfinishedRunEndsWithIt) {
  const auto file = scratch("snapshots");
  Journal j(file);
  j.begin_run("api-test", "/cells/api.json", "0.1.0", "h1");
  const auto run = sample_run();
  for (const auto& e : run) {
    const Json snap = {{"after", e.seq}};
    j.append(e, e.kind == "state" ? &snap : nullptr);
  }
  EXPECT_EQ(Db(file).one("SELECT count(*) FROM snapshots WHERE run = 1"), "2");
  auto u = j.unfinished_run();
  ASSERT_TRUE(u);  // its last state is Idle: not ended
  EXPECT_EQ(u->run.cell_hash, "h1");
  EXPECT_EQ(u->last_seq, 9u);
  ASSERT_TRUE(u->snapshot_seq);
  EXPECT_EQ(*u->snapshot_seq, 3u);
  EXPECT_EQ(u->snapshot, (Json{{"after", 3}}));
  ASSERT_EQ(u->tail.size(), 6u);
  EXPECT_EQ(u->tail.front().seq, 4u);
  EXPECT_EQ(u->tail.front().to_json(), run[3].to_json());

  // Abandoned: an event after the last says so, and the run is no longer offered.
  j.abandon_run(*u, "test");
  EXPECT_FALSE(j.unfinished_run());
  EXPECT_EQ(Db(file).one("SELECT kind FROM events WHERE run = 1 AND seq = 10"), "run.abandoned");

  // A run whose last state is Complete ended.
  j.begin_run("api-test", "/cells/api.json", "0.1.0", "h1");
  j.append(event(1, 0, "state", {{"state", "Execute"}}));
  EXPECT_TRUE(j.unfinished_run());
  j.append(event(2, 1, "state", {{"state", "Complete"}}));
  EXPECT_FALSE(j.unfinished_run());

  // A snapshot that cannot be written takes its event with it.
  Db other(file);
  other.exec("BEGIN IMMEDIATE");
  const Json snap = {{"x", 1}};
  EXPECT_THROW(j.append(event(3, 2, "state", {{"state", "Resetting"}}), &snap), JournalError);
  other.exec("ROLLBACK");
  EXPECT_EQ(Db(file).one("SELECT count(*) FROM events WHERE run = 2"), "2");
  j.append(event(3, 2, "state", {{"state", "Resetting"}}), &snap);
  EXPECT_EQ(Db(file).one("SELECT count(*) FROM snapshots WHERE run = 2"), "1");
}
