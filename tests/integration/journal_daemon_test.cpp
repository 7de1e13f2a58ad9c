// cellvisord --journal as a separate process: the file it leaves holds every event of the run,
// gap-free and identical to --event-log; journal.query answers over the API during and after a
// run, with its filters; a daemon killed with SIGKILL leaves a readable journal whose events are
// a gap-free prefix; a journal that cannot be written holds the cell; cellctl journal prints it.
// The journal file is read with SQLite on its own, as an operator's sqlite3 shell would.
#include <gtest/gtest.h>
#include <sqlite3.h>

#include <cellvisor/server/api/errors.hpp>
#include <cellvisor/server/journal.hpp>

#include "api_harness.hpp"
#include "support/journal_file.hpp"
#include "support/run.hpp"

using namespace apitest;
namespace code = cellvisor::server::api::code;

namespace {

fs::path light_machining() {
  return fs::path(CELLVISOR_SOURCE_DIR) / "cells/light-machining.json";
}

fs::path scratch(const std::string& name) {
  fs::path p = fs::path(::testing::TempDir()) / ("journal_daemon_" + name);
  for (const char* suffix : {"", "-wal", "-shm"}) fs::remove(p.string() + suffix);
  return p;
}

// The events of one run as stored, each turned into the JSON an event notification carries
// (its data, plus seq, time in seconds and kind) without the cellvisor library.
struct Stored {
  std::vector<json> events;
  std::string integrity;
  std::vector<std::string> runs;  // "id cell"
};

Stored read_journal(const fs::path& file, int run = 1) {
  using cellvisor::test::JournalDb;
  JournalDb db(file);
  Stored out;
  db.each("SELECT seq, time_ns, kind, data FROM events WHERE run = " + std::to_string(run) +
              " ORDER BY seq",
          [&](sqlite3_stmt* s) {
            json e = json::parse(JournalDb::text(s, 3));
            e["seq"] = sqlite3_column_int64(s, 0);
            e["time"] = static_cast<double>(sqlite3_column_int64(s, 1)) / 1e9;
            e["kind"] = JournalDb::text(s, 2);
            out.events.push_back(std::move(e));
          });
  db.each("PRAGMA integrity_check", [&](sqlite3_stmt* s) { out.integrity = JournalDb::text(s, 0); });
  db.each("SELECT id || ' ' || cell FROM runs ORDER BY id",
          [&](sqlite3_stmt* s) { out.runs.push_back(JournalDb::text(s, 0)); });
  return out;
}

void expect_gap_free(const std::vector<json>& events) {
  for (std::size_t i = 0; i < events.size(); ++i)
    ASSERT_EQ(events[i]["seq"], i + 1) << "at index " << i;
}

int error_code(const json& reply) {
  return reply.contains("error") ? reply["error"].value("code", 0) : 0;
}

// Notifications until the cell reaches `state` (or none come for 30 s); returns the events seen.
std::vector<json> events_until(cellvisor::server::api::ApiClient& c, const std::string& state) {
  std::vector<json> seen;
  for (;;) {
    auto n = c.next_notification(std::chrono::milliseconds(30000));
    if (!n) throw std::runtime_error("no event for 30 s while waiting for " + state);
    if (n->value("method", "") != "event") continue;
    seen.push_back((*n)["params"]);
    if (seen.back()["kind"] == "state" && seen.back()["state"] == state) return seen;
  }
}

}  // namespace

TEST(JournalDaemon, ALightMachiningRunIsJournalledEventForEventAsTheEventLog) {
  const auto journal = scratch("lm.db"), log = scratch("lm.jsonl"), summary = scratch("lm.json");
  Daemon d({"--virtual-time", "--autostart", "--exit-when-complete", "--journal", journal.string(),
            "--event-log", log.string(), "--summary-json", summary.string()},
           true, false, light_machining());
  ASSERT_EQ(d.wait_exit(std::chrono::seconds(120)), 0) << d.stderr_text();
  EXPECT_NE(d.stderr_text().find("journal: recording run 1 in " + journal.string()),
            std::string::npos)
      << d.stderr_text();

  const auto stored = read_journal(journal);
  const auto logged = cellvisor::test::read_json_lines(log.string());
  EXPECT_EQ(stored.integrity, "ok");
  EXPECT_EQ(stored.runs, (std::vector<std::string>{"1 light-machining"}));
  ASSERT_GT(stored.events.size(), 50u);
  expect_gap_free(stored.events);
  ASSERT_EQ(stored.events.size(), logged.size());
  for (std::size_t i = 0; i < logged.size(); ++i)
    ASSERT_EQ(stored.events[i], logged[i]) << "seq " << i + 1;
  int completed = 0;
  for (const auto& e : stored.events) completed += e["kind"] == "step.complete";
  EXPECT_EQ(completed, json::parse(slurp(summary))["steps_completed"]);
  EXPECT_GT(completed, 0);
}

TEST(JournalDaemon, JournalQueryAnswersDuringAndAfterARunWithItsFilters) {
  const auto journal = scratch("api.db");
  Daemon d({"--journal", journal.string(), "--param",
            "workpieces=30"});  // real time: the run takes seconds
  auto op = d.client(kOperatorToken);
  const json sub = op.call("events.subscribe");
  op.call("cell.command", {{"command", "start"}});

  // During the run: what the journal holds already is a prefix of the run.
  auto obs = d.client(kObserverToken);
  json during;
  for (int i = 0; i < 3000; ++i) {
    during = obs.call("journal.query", {{"kinds", {"step.complete"}}});
    if (during["events"].size() >= 3) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  ASSERT_GE(during["events"].size(), 3u);
  const json state_then = obs.call("cell.state");

  const auto seen = events_until(op, "Complete");
  const json all = obs.call("journal.query", {{"since", sub["seq"]}, {"limit", 10000}});
  EXPECT_FALSE(all["more"].get<bool>());
  EXPECT_EQ(all["run"]["id"], 1);
  EXPECT_EQ(all["run"]["cell"], "api-test");
  EXPECT_EQ(all["run"]["current"], true);
  // The journal holds exactly what subscribers got, in the same form.
  ASSERT_GE(all["events"].size(), seen.size());
  for (std::size_t i = 0; i < seen.size(); ++i)
    ASSERT_EQ(all["events"][i], seen[i]) << "event " << i;

  EXPECT_EQ(state_then["state"], "Execute") << "the first query did not run during the run";
  const json completions = obs.call("journal.query", {{"kinds", {"step.complete"}}});
  for (std::size_t i = 0; i < during["events"].size(); ++i)
    EXPECT_EQ(during["events"][i], completions["events"][i]);
  EXPECT_EQ(completions["events"].size(), 90u);

  const json press = obs.call("journal.query", {{"devices", {"press"}}, {"kinds", {"step"}}});
  EXPECT_EQ(press["events"].size(), 60u);
  for (const auto& e : press["events"]) EXPECT_EQ(e["device"], "press");

  const json newest =
      obs.call("journal.query", {{"transitions", {"unload"}}, {"order", "desc"}, {"limit", 5}});
  ASSERT_EQ(newest["events"].size(), 5u);
  EXPECT_TRUE(newest["more"].get<bool>());
  for (std::size_t i = 1; i < 5; ++i)
    EXPECT_GT(newest["events"][i - 1]["seq"], newest["events"][i]["seq"]);
  EXPECT_EQ(newest["events"][0]["kind"], "step.complete");
  EXPECT_EQ(newest["events"][0]["workpiece"], 30);

  const json window = obs.call("journal.query", {{"since", 10}, {"until", 20}});
  ASSERT_EQ(window["events"].size(), 10u);
  EXPECT_EQ(window["events"][0]["seq"], 11);
  const double t0 = window["events"][0]["time"], t1 = window["events"][9]["time"];
  const json timed = obs.call("journal.query", {{"from_time", t0}, {"to_time", t1}});
  for (const auto& e : timed["events"]) {
    EXPECT_GE(e["time"].get<double>(), t0);
    EXPECT_LE(e["time"].get<double>(), t1);
  }
  EXPECT_GE(timed["events"].size(), 10u);

  EXPECT_EQ(error_code(obs.request("journal.query", {{"run", 2}})), code::kInvalidParams);
  EXPECT_EQ(obs.request("journal.query", {{"run", 2}})["error"]["data"]["pointer"], "/params/run");
  EXPECT_EQ(error_code(obs.request("journal.query", {{"limit", 10001}})), code::kInvalidParams);
  EXPECT_EQ(error_code(obs.request("journal.query", {{"order", "sideways"}})),
            code::kInvalidParams);
  EXPECT_EQ(error_code(obs.request("journal.query", {{"since", -1}})), code::kInvalidParams);
  const json unknown = obs.request("journal.query", {{"seq", 1}});
  EXPECT_EQ(unknown["error"]["data"]["pointer"], "/params/seq");
  auto anonymous = d.client();
  EXPECT_EQ(error_code(anonymous.request("journal.query")), code::kNotAuthenticated);

  // cellctl journal: one line per event, seq first, as watch prints them.
  const std::string cellctl = bin("cellctl").string() +
                              " --host 127.0.0.1:" + std::to_string(d.port()) + " --token " +
                              kObserverToken;
  auto lines = cellvisor::test::run(
      cellctl + " journal --kind step.complete --device press --limit 3", scratch("ctl").string());
  EXPECT_EQ(lines.exit_code, 0) << lines.err;
  EXPECT_NE(lines.out.find("done     form              press.form          workpiece 1"),
            std::string::npos)
      << lines.out;
  EXPECT_EQ(std::count(lines.out.begin(), lines.out.end(), '\n'), 3) << lines.out;
  EXPECT_NE(lines.err.find("more events match; the next page: --since "), std::string::npos)
      << lines.err;
  auto raw = cellvisor::test::run(cellctl + " --json journal --since 10 --until 20",
                                  scratch("ctl_json").string());
  EXPECT_EQ(raw.exit_code, 0) << raw.err;
  EXPECT_EQ(json::parse(raw.out)["events"], window["events"]);
  auto bad = cellvisor::test::run(cellctl + " journal --run 7", scratch("ctl_bad").string());
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.err.find("no run 7 (it holds runs 1 to 1)"), std::string::npos) << bad.err;
}

TEST(JournalDaemon, WithoutAJournalTheQuerySaysHowToEnableIt) {
  Daemon d;
  auto obs = d.client(kObserverToken);
  const json r = obs.request("journal.query");
  EXPECT_EQ(error_code(r), code::kNotAvailable);
  EXPECT_EQ(r["error"]["message"],
            "journal.query: this cellvisord keeps no journal (start it with --journal FILE)");
}

TEST(JournalDaemon, ADaemonKilledMidRunLeavesAGapFreePrefix) {
  const auto journal = scratch("killed.db"), log = scratch("killed.jsonl");
  // Real time, and a press slow enough that the run lasts seconds.
  Daemon d({"--journal", journal.string(), "--event-log", log.string(), "--autostart", "--param",
            "workpieces=30", "--set", "/devices/press/instructions/form/duration_s=0.2"});
  auto obs = d.client(kObserverToken);
  for (int i = 0; i < 6000; ++i) {
    if (obs.call("journal.query", {{"kinds", {"step.complete"}}})["events"].size() >= 10) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  ASSERT_EQ(obs.call("cell.state")["state"], "Execute");
  ::kill(d.pid(), SIGKILL);
  ASSERT_EQ(d.wait_exit(std::chrono::seconds(10)), 128 + SIGKILL);

  const auto stored = read_journal(journal);
  EXPECT_EQ(stored.integrity, "ok");
  ASSERT_GE(stored.events.size(), 30u);
  expect_gap_free(stored.events);
  // Everything the event log (a subscriber) got was in the journal first.
  const auto logged = cellvisor::test::read_json_lines(log.string());
  ASSERT_LE(logged.size(), stored.events.size());
  ASSERT_GE(logged.size() + 1, stored.events.size());
  for (std::size_t i = 0; i < logged.size(); ++i)
    ASSERT_EQ(stored.events[i], logged[i]) << "seq " << i + 1;

  // The next start opens the same file and begins run 2.
  cellvisor::server::Journal reopened(journal);
  EXPECT_EQ(reopened.begin_run("api-test", "again", "test"), 2);
  cellvisor::server::JournalQuery q;
  q.run = 1;
  q.limit = cellvisor::server::JournalQuery::kMaxLimit;
  EXPECT_EQ(reopened.query(q).events.size(), stored.events.size());
}

TEST(JournalDaemon, AJournalThatCannotBeWrittenHoldsTheCell) {
  const auto journal = scratch("locked.db");
  Daemon d({"--virtual-time", "--journal", journal.string()});
  auto op = d.client(kOperatorToken);
  for (int i = 0; i < 2000 && op.call("cell.state")["state"] != "Idle"; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  const json sub = op.call("events.subscribe", {{"kinds", {"state"}}});

  // Another program takes the journal's write lock, and keeps it past the daemon's busy timeout.
  sqlite3* other = nullptr;
  ASSERT_EQ(sqlite3_open(journal.c_str(), &other), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(other, "BEGIN IMMEDIATE", nullptr, nullptr, nullptr), SQLITE_OK);
  op.call("cell.command", {{"command", "start"}});
  const auto seen = events_until(op, "Held");
  sqlite3_exec(other, "ROLLBACK", nullptr, nullptr, nullptr);
  sqlite3_close(other);

  const std::string reason = seen.back()["reason"];
  EXPECT_EQ(reason, "journal " + journal.string() + ": cannot append event " +
                        std::to_string(sub["seq"].get<int>() + 1) + " (state): database is locked");
  EXPECT_EQ(op.call("cell.state")["recording_error"], reason);
  const json unhold = op.request("cell.command", {{"command", "unhold"}});
  EXPECT_EQ(error_code(unhold), code::kInvalidState);
  EXPECT_NE(unhold["error"]["message"].get<std::string>().find(
                "command Unhold refused: the cell does not run unrecorded"),
            std::string::npos)
      << unhold.dump();
  EXPECT_NE(d.stderr_text().find("are not recorded, the cell holds"), std::string::npos)
      << d.stderr_text();

  // The journal holds the events up to the one it could not take, and no more.
  const auto stored = read_journal(journal);
  expect_gap_free(stored.events);
  EXPECT_EQ(stored.events.size(), sub["seq"].get<std::size_t>());
  // journal.query still reads that prefix.
  EXPECT_EQ(op.call("journal.query")["events"].size(), stored.events.size());
}

TEST(JournalDaemon, RefusesAFileThatIsNotAJournalAndKeepsTheNewestRuns) {
  const auto text = scratch("notes.txt");
  std::ofstream(text) << "not a journal\n";
  Daemon refused({"--virtual-time", "--journal", text.string()}, true, false);
  EXPECT_EQ(refused.wait_exit(std::chrono::seconds(30)), 3);
  EXPECT_NE(refused.stderr_text().find("cellvisord: journal " + text.string() +
                                       ": not a cellvisor journal"),
            std::string::npos)
      << refused.stderr_text();

  const auto journal = scratch("keep.db");
  for (int i = 0; i < 3; ++i) {
    Daemon d({"--virtual-time", "--autostart", "--exit-when-complete", "--journal",
              journal.string(), "--journal-keep-runs", "2"},
             true, false);
    ASSERT_EQ(d.wait_exit(std::chrono::seconds(30)), 0) << d.stderr_text();
  }
  const auto stored = read_journal(journal, 3);
  EXPECT_EQ(stored.runs, (std::vector<std::string>{"2 api-test", "3 api-test"}));
  expect_gap_free(stored.events);
  EXPECT_EQ(read_journal(journal, 1).events.size(), 0u);
}
