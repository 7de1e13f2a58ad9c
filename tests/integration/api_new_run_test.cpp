// cell.new_run against the real cellvisord over its TCP API: a fresh batch from the initial
// marking after Complete, Stopped or Aborted without a reload, refused elsewhere with words; the
// interrupted step and the old marking that Stop -> Reset keeps are dropped; each batch is a run
// of its own in the journal, read back with SQLite; cellctl new-run does the same.
#include <gtest/gtest.h>
#include <sqlite3.h>

#include <cellvisor/server/api/errors.hpp>

#include "api_harness.hpp"
#include "support/journal_file.hpp"
#include "support/run.hpp"

using namespace apitest;
namespace code = cellvisor::server::api::code;
using cellvisor::server::api::ApiClient;

namespace {

fs::path scratch(const std::string& name) {
  fs::path p = fs::path(::testing::TempDir()) / ("api_new_run_" + name);
  for (const char* suffix : {"", "-wal", "-shm"}) fs::remove(p.string() + suffix);
  return p;
}

int error_code(const json& reply) {
  return reply.contains("error") ? reply["error"].value("code", 0) : 0;
}

std::vector<json> events_until(ApiClient& c, const std::string& state) {
  std::vector<json> seen;
  for (;;) {
    auto n = c.next_notification(std::chrono::milliseconds(30000));
    if (!n) throw std::runtime_error("no event for 30 s while waiting for " + state);
    if (n->value("method", "") != "event") continue;
    seen.push_back((*n)["params"]);
    if (seen.back()["kind"] == "state" && seen.back()["state"] == state) return seen;
  }
}

int count(const std::vector<json>& events, const std::string& kind, const std::string& transition) {
  int n = 0;
  for (const auto& e : events) n += e["kind"] == kind && e.value("transition", "") == transition;
  return n;
}

// Every run in the journal file, with its events (kind and data as stored), read with SQLite.
struct StoredRun {
  std::int64_t id = 0;
  std::vector<std::pair<std::int64_t, json>> events;  // seq, data with "kind" added
};

std::vector<StoredRun> read_runs(const fs::path& file, std::string& integrity) {
  using cellvisor::test::JournalDb;
  JournalDb db(file);
  std::vector<StoredRun> runs;
  db.each("SELECT id FROM runs ORDER BY id", [&](sqlite3_stmt* s) {
    runs.push_back({sqlite3_column_int64(s, 0), {}});
  });
  for (auto& r : runs)
    db.each("SELECT seq, kind, data FROM events WHERE run = " + std::to_string(r.id) + " ORDER BY seq",
            [&](sqlite3_stmt* s) {
              json e = json::parse(JournalDb::text(s, 2));
              e["kind"] = JournalDb::text(s, 1);
              r.events.emplace_back(sqlite3_column_int64(s, 0), std::move(e));
            });
  db.each("PRAGMA integrity_check", [&](sqlite3_stmt* s) { integrity = JournalDb::text(s, 0); });
  return runs;
}

}  // namespace

TEST(ApiNewRun, AFreshBatchBeginsAfterStopCompleteAndAbortWithoutAReload) {
  const auto journal = scratch("batches.db");
  // The press's second form fails: the cell holds with that step kept to be sent again.
  Daemon d({"--virtual-time", "--journal", journal.string(), "--set",
            "/devices/press/instructions/form/fail_on=[2]"});
  auto op = d.client(kOperatorToken);
  auto obs = d.client(kObserverToken);
  auto sub = d.client(kObserverToken);
  sub.call("events.subscribe");

  op.call("cell.command", {{"command", "start"}});
  events_until(sub, "Held");
  json st = op.call("cell.state");
  EXPECT_EQ(st["run"], 1);
  EXPECT_EQ(st["steps_to_retry"], 1);

  // Refused while the batch is only held, with words naming the states it is accepted in.
  json refused = op.request("cell.new_run");
  ASSERT_EQ(error_code(refused), code::kInvalidState) << refused.dump();
  const std::string words = refused["error"]["message"];
  EXPECT_NE(words.find("cell.new_run: a new run can begin only in Idle, Stopped, Complete or "
                       "Aborted; the cell is Held"),
            std::string::npos)
      << words;
  EXPECT_EQ(refused["error"]["data"]["state"], "Held");
  // An observer may not begin one at all.
  EXPECT_EQ(error_code(obs.request("cell.new_run")), code::kForbidden);

  // Stop -> Reset keeps the batch: the interrupted step and the marking stay where they were.
  op.call("cell.command", {{"command", "stop"}});
  events_until(sub, "Stopped");
  op.call("cell.command", {{"command", "reset"}});
  events_until(sub, "Idle");
  st = op.call("cell.state");
  EXPECT_EQ(st["steps_to_retry"], 1);
  json marking = op.call("net.marking");
  EXPECT_LT(marking["places"]["raw"].get<int>(), 3) << marking.dump();

  // new_run drops both: the initial marking, nothing to retry, statistics cleared, Idle.
  json r = op.call("cell.new_run");
  EXPECT_EQ(r["run"], 2);
  EXPECT_EQ(r["cell"], "api-test");
  EXPECT_EQ(r["state"], "Idle");
  EXPECT_EQ(r["parameters"]["workpieces"], 3);
  EXPECT_EQ(r["generation"], 1);  // the same cell, not reloaded
  st = op.call("cell.state");
  EXPECT_EQ(st["steps_to_retry"], 0);
  EXPECT_EQ(st["steps_running"], 0);
  EXPECT_EQ(st["run"], 2);
  marking = op.call("net.marking");
  EXPECT_EQ(marking["places"]["raw"], 3);
  EXPECT_EQ(marking["places"]["in_press"], 0);
  EXPECT_EQ(marking["places"]["formed"], 0);
  EXPECT_EQ(marking["places"]["done"], 0);
  EXPECT_EQ(marking["places"]["robot.idle"], 1);
  std::vector<json> seen = events_until(sub, "Idle");  // what new_run published
  ASSERT_FALSE(seen.empty());
  EXPECT_EQ(seen.front()["kind"], "run");
  EXPECT_EQ(seen.front()["run"], 2);
  EXPECT_EQ(seen.front()["previous"], 1);
  EXPECT_NE(seen.front().value("by", "").find("operator"), std::string::npos)
      << seen.front().dump();

  // The fresh batch runs to Complete: every workpiece once, none of the old one.
  op.call("cell.command", {{"command", "start"}});
  seen = events_until(sub, "Complete");
  EXPECT_EQ(count(seen, "step.start", "load"), 3);
  EXPECT_EQ(count(seen, "step.complete", "unload"), 3);
  EXPECT_EQ(op.call("net.marking")["places"]["done"], 3);

  // After Complete, with another parameter: the cell is read again with it, as one more run.
  r = op.call("cell.new_run", {{"params", {{"workpieces", 5}}}});
  EXPECT_EQ(r["run"], 3);
  EXPECT_EQ(r["parameters"]["workpieces"], 5);
  EXPECT_EQ(r["state"], "Idle");
  EXPECT_EQ(op.call("net.marking")["places"]["raw"], 5);
  op.call("cell.command", {{"command", "start"}});
  // Read again, the cell has fresh devices: the press's second form fails once more, and this
  // time the batch is aborted with that step kept.
  events_until(sub, "Held");
  op.call("cell.command", {{"command", "abort"}});
  events_until(sub, "Aborted");
  EXPECT_EQ(op.call("cell.state")["steps_to_retry"], 1);

  // A parameter the cell does not have is refused with the cell's diagnostics; nothing changes.
  refused = op.request("cell.new_run", {{"params", {{"workpiecez", 2}}}});
  ASSERT_EQ(error_code(refused), code::kInvalidCell) << refused.dump();
  EXPECT_EQ(refused["error"]["message"].get<std::string>().rfind("cell.new_run: ", 0), 0u)
      << refused.dump();
  EXPECT_EQ(op.call("cell.state")["run"], 3);
  EXPECT_EQ(op.call("cell.state")["state"], "Aborted");

  // After Abort, from the operator's command line.
  const auto ctl = cellvisor::test::run(
      "CELLVISOR_TOKEN=" + kOperatorToken + " " + bin("cellctl").string() +
          " --host 127.0.0.1:" + std::to_string(d.port()) + " new-run --param workpieces=2",
      (d.dir() / "cellctl").string());
  EXPECT_EQ(ctl.exit_code, 0) << ctl.err;
  EXPECT_NE(ctl.out.find("run 4 of api-test begins, now Idle workpieces=2"), std::string::npos)
      << ctl.out;
  EXPECT_EQ(op.call("net.marking")["places"]["raw"], 2);
  EXPECT_EQ(op.call("cell.state")["steps_to_retry"], 0);

  // The journal: one run per batch, each beginning with its run event, numbered on without a
  // gap from the run before, so a subscriber sees one sequence.
  std::string integrity;
  auto runs = read_runs(journal, integrity);
  EXPECT_EQ(integrity, "ok");
  ASSERT_EQ(runs.size(), 4u);
  std::int64_t next = 1;
  for (std::size_t i = 0; i < runs.size(); ++i) {
    ASSERT_FALSE(runs[i].events.empty()) << "run " << runs[i].id;
    EXPECT_EQ(runs[i].id, static_cast<std::int64_t>(i + 1));
    for (const auto& [seq, e] : runs[i].events)
      ASSERT_EQ(seq, next++) << "run " << runs[i].id << " " << e.dump();
    if (i > 0) {
      EXPECT_EQ(runs[i].events.front().second["kind"], "run");
      EXPECT_EQ(runs[i].events.front().second["run"], runs[i].id);
    }
  }
  int unloads = 0;
  for (const auto& [seq, e] : runs[1].events)
    unloads += e["kind"] == "step.complete" && e.value("transition", "") == "unload";
  EXPECT_EQ(unloads, 3);
  // journal.query reads the current run by default: the fourth.
  json page = op.call("journal.query", {{"kinds", {"run"}}});
  EXPECT_EQ(page["run"]["id"], 4);
}
