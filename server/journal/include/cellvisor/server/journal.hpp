// The event journal: every event the supervisor publishes, kept in one SQLite file (WAL mode),
// one run per start of cellvisord. Events are appended synchronously, each in its own
// transaction, so what a subscriber has seen is already in the file. The schema and the
// durability are described in docs/journal.md.
#pragma once

#include <cellvisor/server/supervisor.hpp>
#include <chrono>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

struct sqlite3;
struct sqlite3_stmt;

namespace cellvisor::server {

// Opening, writing or reading the journal failed; what() names the file and the reason.
class JournalError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// journal.query named a run the file does not hold.
class JournalUnknownRun : public JournalError {
 public:
  using JournalError::JournalError;
};

// normal: WAL with synchronous=NORMAL, survives a crash of the process; a power cut can lose
// the events since the last checkpoint (the file stays consistent).
// full: synchronous=FULL, every event is on disk before append() returns.
enum class JournalSync { normal, full };

struct JournalOptions {
  JournalSync sync = JournalSync::normal;
  // How long an append waits for another connection's write lock before it fails.
  std::chrono::milliseconds busy_timeout{500};
};

// One start of cellvisord.
struct JournalRun {
  std::int64_t id = 0;
  std::string started_at;  // wall clock, ISO 8601 UTC
  std::string cell;        // the cell's name
  std::string cell_file;
  std::string version;    // of cellvisord
  std::string cell_hash;  // what the run was started with (cellvisord: SHA-256); empty: unknown

  Json to_json() const;
};

// The newest run of a journal when it did not end (its last state is not Complete, Stopped or
// Aborted, and it was not abandoned): what a restarted cellvisord resumes from.
struct UnfinishedRun {
  JournalRun run;
  std::uint64_t last_seq = 0;
  std::optional<std::uint64_t> snapshot_seq;  // the newest snapshot, taken after this event
  Json snapshot;                              // null without one
  std::vector<Event> tail;                    // the events after the snapshot (all without one)
};

// Which events of one run journal.query returns. Filters combine with "and".
struct JournalQuery {
  static constexpr std::size_t kDefaultLimit = 1000;
  static constexpr std::size_t kMaxLimit = 10000;  // a larger limit is cut to this

  std::optional<std::int64_t> run;     // default: the current run
  std::uint64_t since = 0;             // events with seq > since
  std::optional<std::uint64_t> until;  // and seq <= until
  std::set<std::string>
      kinds;  // a kind matches itself and those below it: "step" matches step.start
  std::set<std::string> devices;                // events whose data names one of these devices
  std::set<std::string> transitions;            // ... or transitions
  std::optional<TimePoint> from_time, to_time;  // cell clock, both inclusive
  std::size_t limit = kDefaultLimit;
  bool descending = false;  // newest first
};

struct JournalPage {
  JournalRun run;
  std::vector<Event> events;
  bool more = false;  // more events match than the limit let through
};

class Journal {
 public:
  static constexpr int kSchemaVersion = 2;                     // PRAGMA user_version
  static constexpr std::int32_t kApplicationId = 0x4356'4A4E;  // PRAGMA application_id, "CVJN"

  // Opens `file`, creating it (and its schema) if it does not exist or is empty. Throws
  // JournalError for a file that is not a cellvisor journal or has another schema version.
  explicit Journal(std::filesystem::path file, JournalOptions options = {});
  ~Journal();
  Journal(const Journal&) = delete;
  Journal& operator=(const Journal&) = delete;

  // Starts a new run; the events appended from now on belong to it. Returns its id.
  std::int64_t begin_run(const std::string& cell, const std::string& cell_file,
                         const std::string& version, const std::string& cell_hash = {});
  // Appends one event to the current run, and with `snapshot` the supervisor's state after it,
  // both in one transaction. Throws JournalError (nothing written) if the file cannot take it:
  // no run begun, locked, disk full, removed or replaced since it was opened.
  void append(const Event& e, const Json* snapshot = nullptr);
  // The newest run if it did not end, with its newest snapshot and the events after it.
  std::optional<UnfinishedRun> unfinished_run() const;
  // Appends from now on go to run `id` again (resuming it), numbered on from its last event.
  void continue_run(std::int64_t id) { run_ = id; }
  // Records in `run` that it will not be resumed: a `run.abandoned` event after its last one.
  void abandon_run(const UnfinishedRun& run, const std::string& reason);
  // Whether this file was changed from an older schema version when it was opened.
  int migrated_from() const { return migrated_from_; }
  // Throws JournalUnknownRun (naming the runs there are) or JournalError for a read failure.
  JournalPage query(const JournalQuery& q) const;
  std::vector<JournalRun> runs() const;
  // Deletes every run but the newest `keep` (at least one: the current run stays) with their
  // events. Returns how many runs went.
  std::size_t keep_runs(std::size_t keep);

  std::int64_t current_run() const { return run_; }
  const std::filesystem::path& file() const { return file_; }

 private:
  void append_event(const Event& e);
  void exec(const char* sql) const;
  [[noreturn]] void fail(const std::string& what) const;
  void create_or_check_schema();
  std::optional<JournalRun> find_run(std::int64_t id) const;

  std::filesystem::path file_;
  sqlite3* db_ = nullptr;
  sqlite3_stmt* insert_ = nullptr;
  std::int64_t run_ = 0;
  int migrated_from_ = 0;
};

}  // namespace cellvisor::server
