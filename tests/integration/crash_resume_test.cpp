// cellvisord killed with SIGKILL in the middle of a real-time run of the light-machining cell,
// at seeded moments, and started again on the same journal each time: it resumes the run from
// the journal's snapshot and tail, the operator unholds it, and at the end every workpiece has
// gone through every step exactly once, counted from the simulated devices' own logs of what
// they executed as well as from the journal; the journal is one run without a gap in its
// sequence numbers and passes PRAGMA integrity_check. Also: a changed cell is refused, and
// --new-run abandons the old run; steps no device can account for hold the cell until the
// operator resolves each over the API (a retry is sent exactly once).
#include <gtest/gtest.h>
#include <sqlite3.h>

#include <algorithm>
#include <map>
#include <random>
#include <set>

#include "api_harness.hpp"
#include "support/scratch.hpp"
#include "support/journal_file.hpp"
#include "support/run.hpp"

using namespace apitest;
using cellvisor::server::api::ApiClient;
using cellvisor::test::read_journal;
using cellvisor::test::Stored;
using cellvisor::test::StoredEvent;

namespace {

fs::path light_machining() {
  return fs::path(CELLVISOR_SOURCE_DIR) / "cells/light-machining.json";
}

constexpr int kWorkpieces = 4;

struct Scratch : cellvisor::test::Scratch {
  Scratch() : cellvisor::test::Scratch("cellvisor-crash") {}
};

// The cell in real time with its durations scaled down and a log per device.
std::vector<std::string> daemon_args(const fs::path& dir, bool logs = true,
                                     std::vector<std::string> more = {}) {
  std::vector<std::string> a = {"--journal", (dir / "journal.db").string(), "--param",
                                "workpieces=" + std::to_string(kWorkpieces)};
  const std::pair<const char*, double> durations[] = {
      {"/devices/robotA/instructions/pick/duration_s", 0.03},
      {"/devices/robotA/instructions/place/duration_s", 0.03},
      {"/devices/robotA/instructions/shift/duration_s", 0.06},
      {"/devices/robotB/instructions/mill/duration_s", 0.4},
      {"/devices/stage/instructions/move/duration_s", 0.04}};
  for (const auto& [ptr, s] : durations)
    a.insert(a.end(), {"--set", std::string(ptr) + "=" + json(s).dump()});
  for (const char* dev : {"robotA", "robotB", "stage"})
    if (logs)
      a.insert(a.end(), {"--set", std::string("/devices/") + dev + "/log=" +
                                      json((dir / (std::string(dev) + ".log")).string()).dump()});
  a.insert(a.end(), more.begin(), more.end());
  return a;
}

// What a device's own log says it finished: (instruction, args) -> how many, and every id once.
std::map<std::string, int> device_done(const fs::path& log, std::vector<std::string>& problems) {
  std::map<std::uint64_t, json> started;
  std::set<std::uint64_t> done;
  std::map<std::string, int> out;
  for (const auto& j : cellvisor::test::read_json_lines(log.string())) {
    const auto id = j.at("id").get<std::uint64_t>();
    if (j["event"] == "start") {
      if (started.contains(id))
        problems.push_back(log.filename().string() + ": instruction " + std::to_string(id) +
                           " started twice");
      started[id] = j;
    } else if (j["event"] == "done") {
      if (!done.insert(id).second)
        problems.push_back(log.filename().string() + ": instruction " + std::to_string(id) +
                           " done twice");
      if (!started.contains(id)) {
        problems.push_back(log.filename().string() + ": instruction " + std::to_string(id) +
                           " done, never started");
        continue;
      }
      ++out[started[id]["instruction"].get<std::string>() + " " + started[id]["args"].dump()];
    }
  }
  return out;
}

// The journal of a run that completed: every event of run 1 numbered without a gap, and every
// workpiece through every step of its path exactly once (A_shift between workpieces).
void expect_every_step_once(const Stored& j, int& completions) {
  const std::vector<std::string> path = {"A_pick_raw",  "A_place_stage",  "S_to_B",
                                         "B_mill",      "B_finish",       "S_to_A",
                                         "A_pick_done", "A_place_fixture"};
  std::map<std::pair<std::string, int>, int> completed;
  int shifts = 0;
  completions = 0;
  for (const auto& e : j.events)
    if (e.kind == "step.complete") {
      ++completions;
      const std::string t = e.data.value("transition", "");
      if (t == "A_shift")
        ++shifts;
      else
        ++completed[{t, e.data.value("workpiece", 0)}];
    }
  std::set<int> workpieces;
  for (const auto& [key, n] : completed) {
    EXPECT_EQ(n, 1) << key.first << " workpiece " << key.second;
    workpieces.insert(key.second);
  }
  EXPECT_EQ(workpieces.size(), static_cast<std::size_t>(kWorkpieces));
  for (const auto& t : path)
    for (int wp : workpieces)
      EXPECT_EQ(completed[std::make_pair(t, wp)], 1) << t << " workpiece " << wp;
  EXPECT_EQ(shifts, kWorkpieces - 1);
}

}  // namespace

TEST(CrashResume, KilledAtSeededMomentsTheRunResumesAndEveryStepRunsExactlyOnce) {
  Scratch scratch;
  // A snapshot every 3 events: kills land next to snapshot writes as well as between them, and
  // resumes replay short tails as well as none.
  const auto args = daemon_args(scratch.dir, true, {"--snapshot-every", "3"});
  const unsigned seed = 20261217;
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> run_ms(0, 160), after_ms(0, 3);
  constexpr int kKills = 30;
  // The moments a kill is aimed at, in turn: as a step is dispatched (its step.start seen),
  // between a step's end and the next firing (its step.complete seen), as the state that
  // opens production is recorded with its snapshot (Execute seen, the first dispatches right
  // behind it), and with an API command in flight.
  const char* const moments[] = {"dispatch", "after a step", "snapshot", "API command"};
  std::map<std::string, int> killed_at;
  int kills = 0, resumed = 0;
  bool complete = false;

  for (int round = 0; !complete; ++round) {
    ASSERT_LT(round, kKills + 5) << "the run did not complete (seed " << seed << ")";
    Daemon d(args, true, true, light_machining());
    auto op = d.client(kOperatorToken);
    const std::string s = wait_state(op, {"Idle", "Held", "Stopped", "Complete", "Aborted"},
                                     std::chrono::seconds(60));
    if (round > 0) {
      EXPECT_NE(d.stderr_text().find("resuming run 1 of light-machining: "), std::string::npos)
          << d.stderr_text();
      ++resumed;
    }
    json st = op.call("cell.state");
    EXPECT_FALSE(st.contains("steps_interrupted")) << "round " << round << ": " << st.dump();
    if (s == "Complete") break;
    // The operator's part: a fresh cell is started, a resumed one comes back Held and is unheld.
    ASSERT_TRUE(s == "Idle" || s == "Held") << "round " << round << ": " << st.dump() << "\n"
                                            << d.stderr_text();
    auto watch = d.client(kOperatorToken);
    watch.call("events.subscribe", {{"kinds", {"step", "state"}}});
    op.call("cell.command", {{"command", s == "Idle" ? "start" : "unhold"}});
    if (kills < kKills) {
      const std::string moment = moments[kills % 4];
      if (moment != "snapshot") std::this_thread::sleep_for(std::chrono::milliseconds(run_ms(rng)));
      // Waits for the next event of `kind` (state: `state`), or for the run to be complete.
      auto next = [&](const std::string& kind, const std::string& state = {}) {
        const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(30);
        while (std::chrono::steady_clock::now() < until) {
          auto n = watch.next_notification(std::chrono::milliseconds(500));
          if (!n) continue;
          const json& e = (*n)["params"];
          if (e["kind"] == "state" && e["state"] == "Complete") return false;
          if (e["kind"] == kind && (state.empty() || e["state"] == state)) return true;
        }
        return false;
      };
      bool aimed = true;
      std::optional<RawConnection> raw;
      if (moment == "dispatch")
        aimed = next("step.start");
      else if (moment == "after a step")
        aimed = next("step.complete");
      else if (moment == "snapshot")
        aimed = next("state", "Execute");
      else {
        raw.emplace(d.port());
        raw->send(rpc(1, "session.login", {{"token", kOperatorToken}}).dump() + "\n" +
                  rpc(2, "cell.command", {{"command", "hold"}}).dump() + "\n");
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(after_ms(rng)));
      // Killed only while the run is unfinished: a complete run is not resumed but followed
      // by a new one (what the second test shows).
      if (aimed && op.call("cell.state")["state"] != "Complete") {
        ::kill(d.pid(), SIGKILL);
        ASSERT_TRUE(d.wait_exit(std::chrono::seconds(30)));
        ++kills;
        ++killed_at[moment];
        continue;
      }
      kills = kKills;  // the run outpaced the kills
    }
    complete =
        wait_state(op, {"Complete", "Held", "Aborted"}, std::chrono::seconds(120)) == "Complete";
    ASSERT_TRUE(complete) << op.call("cell.state").dump() << "\n" << d.stderr_text();
    EXPECT_EQ(op.call("net.marking")["places"]["fixture.done"], kWorkpieces);
  }
  std::cout << "killed at:";
  for (const auto& [moment, n] : killed_at) std::cout << " " << moment << " " << n << ";";
  std::cout << "\n";
  EXPECT_EQ(resumed, kKills) << "the run completed before every kill (seed " << seed << ")";
  for (const char* m : moments) EXPECT_GE(killed_at[m], 5) << m;
  std::cout << "killed and resumed " << resumed << " times (seed " << seed << ")\n";

  // The journal: one run, every event numbered without a gap, the file intact.
  const Stored j = read_journal(scratch.dir / "journal.db");
  EXPECT_EQ(j.integrity, "ok");
  EXPECT_EQ(j.runs, 1);
  ASSERT_FALSE(j.events.empty());
  int resumes = 0;
  for (std::size_t i = 0; i < j.events.size(); ++i) {
    ASSERT_EQ(j.events[i].run, 1);
    ASSERT_EQ(j.events[i].seq, static_cast<std::int64_t>(i + 1))
        << j.events[i].kind << " " << j.events[i].data.dump();
    resumes += j.events[i].kind == "run.resumed";
  }
  EXPECT_EQ(resumes, resumed);

  // From the journal: every workpiece completed every step of its path exactly once.
  int journal_completions = 0;
  expect_every_step_once(j, journal_completions);

  // From the devices' own logs: what each executed to the end, exactly what the path needs.
  std::map<std::string, std::map<std::string, int>>
      expected;  // device -> "instruction args" -> count
  const json cell = json::parse(slurp(light_machining()));
  for (const auto& [name, t] : cell["net"]["transitions"].items()) {
    if (!t.contains("do")) continue;
    const int n = name == "A_shift" ? kWorkpieces - 1 : kWorkpieces;
    expected[t["do"]["device"]]
            [t["do"]["instruction"].get<std::string>() + " " + t["do"]["args"].dump()] += n;
  }
  std::vector<std::string> problems;
  int device_completions = 0;
  for (const auto& [dev, want] : expected) {
    const auto got = device_done(scratch.dir / (dev + ".log"), problems);
    EXPECT_EQ(got, want) << dev;
    for (const auto& [k, n] : got) device_completions += n;
  }
  EXPECT_TRUE(problems.empty()) << ::testing::PrintToString(problems);
  EXPECT_EQ(device_completions, journal_completions);
}

TEST(CrashResume, AnotherCellIsRefusedAndNewRunAbandonsTheOldRun) {
  Scratch scratch;
  const auto args = daemon_args(scratch.dir);
  {
    Daemon d(args, true, true, light_machining());
    auto op = d.client(kOperatorToken);
    wait_state(op, {"Idle"}, std::chrono::seconds(20));
    op.call("cell.command", {{"command", "start"}});
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    ::kill(d.pid(), SIGKILL);
    ASSERT_TRUE(d.wait_exit(std::chrono::seconds(10)));
  }
  // Other parameters are another cell: refused with words, nothing written.
  auto other = args;
  other[3] = "workpieces=5";
  {
    Daemon d(other, true, false, light_machining());
    ASSERT_EQ(d.wait_exit(std::chrono::seconds(30)), 3) << d.stderr_text();
    const std::string err = d.stderr_text();
    EXPECT_NE(err.find("run 1 of light-machining did not end, and it ran another cell"),
              std::string::npos)
        << err;
    EXPECT_NE(err.find("give --new-run to abandon run 1"), std::string::npos) << err;
  }
  // --new-run: the old run is recorded as abandoned and a second one begins from the start.
  other.push_back("--new-run");
  {
    Daemon d(other, true, true, light_machining());
    auto op = d.client(kOperatorToken);
    EXPECT_EQ(wait_state(op, {"Idle"}, std::chrono::seconds(20)), "Idle");
    EXPECT_EQ(op.call("cell.state")["run"], 2);
    EXPECT_EQ(op.call("net.marking")["places"]["fixture.raw"], 5);
    EXPECT_NE(
        d.stderr_text().find("run 1 of light-machining did not end; it is abandoned (--new-run)"),
        std::string::npos)
        << d.stderr_text();
  }
  const Stored j = read_journal(scratch.dir / "journal.db");
  EXPECT_EQ(j.integrity, "ok");
  EXPECT_EQ(j.runs, 2);
  std::string last_of_run1;
  for (const auto& e : j.events)
    if (e.run == 1) last_of_run1 = e.kind;
  EXPECT_EQ(last_of_run1, "run.abandoned");
}

TEST(CrashResume, StepsNoDeviceCanAccountForWaitForTheOperatorAndARetryIsSentOnce) {
  Scratch scratch;
  // No device logs: sim_device cannot tell what became of a step, as a device without a record.
  // Milling takes long enough that a step is certainly running when the process dies.
  const auto with_sets = daemon_args(scratch.dir, false,
                                     {"--set", "/devices/robotB/instructions/mill/duration_s=0.6"});
  {
    Daemon d(with_sets, true, true, light_machining());
    auto op = d.client(kOperatorToken);
    wait_state(op, {"Idle"}, std::chrono::seconds(20));
    op.call("cell.command", {{"command", "start"}});
    std::this_thread::sleep_for(std::chrono::milliseconds(400));
    ::kill(d.pid(), SIGKILL);
    ASSERT_TRUE(d.wait_exit(std::chrono::seconds(10)));
  }
  Daemon d(with_sets, true, true, light_machining());
  auto op = d.client(kOperatorToken);
  auto obs = d.client(kObserverToken);
  ASSERT_EQ(wait_state(op, {"Held", "Idle", "Stopped"}, std::chrono::seconds(20)), "Held")
      << d.stderr_text();
  json st = op.call("cell.state");
  ASSERT_TRUE(st.contains("steps_interrupted")) << st.dump();
  const json interrupted = st["steps_interrupted"];
  ASSERT_GE(interrupted.size(), 1u);
  EXPECT_NE(d.stderr_text().find("resuming run 1 of light-machining: "), std::string::npos);

  // Unhold is refused, naming each step; an observer may not decide; an unknown step is refused.
  json refused = op.request("cell.command", {{"command", "unhold"}});
  ASSERT_TRUE(refused.contains("error")) << refused.dump();
  const std::string words = refused["error"]["message"];
  for (const auto& s : interrupted)
    EXPECT_NE(words.find("step " + std::to_string(s["id"].get<int>()) + " (" +
                         s["device"].get<std::string>()),
              std::string::npos)
        << words;
  EXPECT_EQ(obs.request("journal.resolve",
                        {{"step", interrupted[0]["id"]}, {"outcome", "retry"}})["error"]["code"],
            -32002);
  EXPECT_EQ(
      op.request("journal.resolve", {{"step", 999999}, {"outcome", "retry"}})["error"]["code"],
      -32602);

  // The first is sent again; the others the operator saw finish (cellctl for those).
  const std::uint64_t before =
      op.call("journal.query", {{"order", "desc"}, {"limit", 1}})["events"][0]["seq"];
  op.call("journal.resolve", {{"step", interrupted[0]["id"]}, {"outcome", "retry"}});
  for (std::size_t i = 1; i < interrupted.size(); ++i) {
    const auto r =
        cellvisor::test::run("CELLVISOR_TOKEN=" + kOperatorToken + " " + bin("cellctl").string() +
                                 " --host 127.0.0.1:" + std::to_string(d.port()) + " resolve " +
                                 std::to_string(interrupted[i]["id"].get<int>()) + " done",
                             (scratch.dir / "cellctl").string());
    EXPECT_EQ(r.exit_code, 0) << r.err;
    EXPECT_NE(r.out.find("resolved as done"), std::string::npos) << r.out;
  }
  EXPECT_FALSE(op.call("cell.state").contains("steps_interrupted"));
  op.call("cell.command", {{"command", "unhold"}});
  ASSERT_EQ(wait_state(op, {"Complete", "Held", "Aborted"}, std::chrono::seconds(40)), "Complete")
      << op.call("cell.state").dump();

  // After the decisions: the retried step started exactly once more, the done ones never again,
  // and each decision is recorded with who made it.
  json after = op.call("journal.query", {{"since", before}, {"limit", 10000}})["events"];
  const std::string retried = interrupted[0]["transition"];
  const int retried_wp = interrupted[0]["workpiece"];
  int retried_starts = 0, resolved = 0;
  for (const auto& e : after) {
    if (e["kind"] == "step.start" && e["transition"] == retried &&
        e.value("workpiece", 0) == retried_wp) {
      ++retried_starts;
      EXPECT_TRUE(e.value("retry", false)) << e.dump();
    }
    for (std::size_t i = 1; i < interrupted.size(); ++i)
      EXPECT_FALSE(e["kind"] == "step.start" && e["transition"] == interrupted[i]["transition"] &&
                   e.value("workpiece", 0) == interrupted[i].value("workpiece", 0))
          << "a step resolved as done was sent again: " << e.dump();
    if (e.contains("resolved")) {
      ++resolved;
      EXPECT_NE(e["resolved"]["by"].get<std::string>().find("operator"), std::string::npos)
          << e.dump();
    }
  }
  EXPECT_EQ(retried_starts, 1);
  EXPECT_EQ(resolved, static_cast<int>(interrupted.size()));
  EXPECT_EQ(op.call("net.marking")["places"]["fixture.done"], kWorkpieces);
}

// What a crash of the machine leaves on disk is the journal file and its WAL as they were at one
// instant. With --journal-sync full, each commit is on disk before the event is acted on. The
// daemon is frozen (SIGSTOP) at seeded moments of a real-time run, both files are copied as they
// are, and it is let go; then every copy, started on as a crash would leave it, passes
// integrity_check, resumes the run with its events up to the last one it holds (no gap), and
// runs it to Complete with every step done exactly once.
TEST(CrashResume, TheJournalAsACrashLeavesItAtAnyMomentOpensAndResumes) {
  Scratch scratch;
  // Snapshots often, so that the copies end between snapshots as well as at one.
  const auto args =
      daemon_args(scratch.dir, false, {"--journal-sync", "full", "--snapshot-every", "7"});
  const unsigned seed = 20261218;
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> delay_ms(20, 250);
  std::vector<fs::path> copies;
  {
    Daemon d(args, true, true, light_machining());
    auto op = d.client(kOperatorToken);
    ASSERT_EQ(wait_state(op, {"Idle"}, std::chrono::seconds(20)), "Idle");
    op.call("cell.command", {{"command", "start"}});
    for (int i = 0; i < 6; ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(delay_ms(rng)));
      if (op.call("cell.state")["state"] != "Execute") break;
      ASSERT_EQ(::kill(d.pid(), SIGSTOP), 0);
      const fs::path copy = scratch.dir / ("cut" + std::to_string(i));
      fs::create_directories(copy);
      for (const char* f : {"journal.db", "journal.db-wal"})
        if (fs::exists(scratch.dir / f)) fs::copy_file(scratch.dir / f, copy / f);
      ASSERT_EQ(::kill(d.pid(), SIGCONT), 0);
      copies.push_back(copy);
    }
    wait_state(op, {"Complete", "Held", "Aborted"}, std::chrono::seconds(40));
  }
  ASSERT_GE(copies.size(), 2u) << "the run completed before the copies (seed " << seed << ")";
  for (const auto& copy : copies) {
    SCOPED_TRACE(copy.filename().string());
    auto resumed_args = args;
    resumed_args[1] = (copy / "journal.db").string();
    // As the crash left it: intact, one run, numbered without a gap.
    const Stored cut = read_journal(copy / "journal.db");
    EXPECT_EQ(cut.integrity, "ok");
    for (std::size_t i = 0; i < cut.events.size(); ++i)
      ASSERT_EQ(cut.events[i].seq, static_cast<std::int64_t>(i + 1)) << cut.events[i].kind;
    {
      Daemon d(resumed_args, true, true, light_machining());
      auto op = d.client(kOperatorToken);
      const std::string s = wait_state(op, {"Held", "Idle"}, std::chrono::seconds(20));
      ASSERT_EQ(s, "Held") << d.stderr_text();
      EXPECT_NE(d.stderr_text().find("resuming run 1 of light-machining: "), std::string::npos)
          << d.stderr_text();
      // sim_device without a log cannot say what became of the steps that were running: the
      // operator lets them run again (none of them had completed, or the journal would say so).
      json st = op.call("cell.state");
      for (const auto& step : st.value("steps_interrupted", json::array()))
        op.call("journal.resolve", {{"step", step["id"]}, {"outcome", "retry"}});
      op.call("cell.command", {{"command", "unhold"}});
      ASSERT_EQ(wait_state(op, {"Complete", "Held", "Aborted"}, std::chrono::seconds(40)),
                "Complete")
          << op.call("cell.state").dump() << "\n"
          << d.stderr_text();
      EXPECT_EQ(op.call("net.marking")["places"]["fixture.done"], kWorkpieces);
    }
    const Stored j = read_journal(copy / "journal.db");
    EXPECT_EQ(j.integrity, "ok");
    EXPECT_EQ(j.runs, 1);
    // What the crash left is kept as it was, and the resumed run goes on after it.
    ASSERT_GT(j.events.size(), cut.events.size());
    for (std::size_t i = 0; i < j.events.size(); ++i) {
      ASSERT_EQ(j.events[i].seq, static_cast<std::int64_t>(i + 1)) << j.events[i].kind;
      if (i < cut.events.size()) {
        EXPECT_EQ(j.events[i].data, cut.events[i].data);
      }
    }
    EXPECT_TRUE(std::any_of(j.events.begin() + std::ptrdiff_t(cut.events.size()), j.events.end(),
                            [](const StoredEvent& e) { return e.kind == "run.resumed"; }));
    int completions = 0;
    expect_every_step_once(j, completions);
  }
}

// A device fault routed into the net, in the real daemon in real time: Robot B's second milling
// call raises following_error, routed into robotB.fault; cellvisord is killed as soon as the
// fault is seen, started again, and the resumed run has the fault's token, resets and re-homes
// Robot B before it mills again, and completes with every step of every workpiece's path done
// exactly once (counted from Robot B's own log as well as from the journal). The new process's
// Robot B counts its calls afresh, so it may fault once more; that is routed the same way.
TEST(CrashResume, ARoutedDeviceFaultIsResumedAsItHappened) {
  Scratch scratch;
  const std::string reset = R"("do": {"device": "robotB", "instruction": "reset_fault"})";
  auto args = daemon_args(
      scratch.dir, true,
      {"--set",
       "/devices/robotB/instructions/mill/fault_on=[2]",
       "--set",
       R"(/devices/robotB/instructions/mill/fault_code="following_error")",
       "--set",
       R"(/devices/robotB/instructions/home={"duration_s": 0.05})",
       "--set",
       R"(/devices/robotB/on_fault={"following_error": {"robotB.fault": 1}})",
       "--set",
       R"(/net/places/B.retry={"kind": "workpiece"})",
       "--set",
       "/net/places/robotB.fault={}",
       "--set",
       "/net/places/robotB.rehome={}",
       "--set",
       R"(/net/places/robotB.rehome_busy={"kind": "workpiece"})",
       "--set",
       R"(/zones/stage/places/3="robotB.rehome_busy")",
       "--set",
       R"(/net/transitions/B_mill/on_failure={"following_error": {"B.retry": 1}})",
       "--set",
       R"(/net/transitions/B_finish/on_failure={"following_error": {"robotB.roughed": 1}})",
       "--set",
       R"(/net/transitions/B_again={"in": {"B.retry": 1}, "out": {"stage.raw_B": 1, "robotB.idle": 1}})",
       "--set",
       R"(/net/transitions/B_reset={"in": {"robotB.fault": 1, "robotB.idle": 1}, "out": {"robotB.rehome": 1}, )" +
           reset + "}",
       "--set",
       R"(/net/transitions/B_reset_again={"in": {"robotB.fault": 1, "robotB.rehome": 1}, "out": {"robotB.rehome": 1}, )" +
           reset + "}",
       "--set",
       R"(/net/transitions/B_home={"in": {"robotB.rehome": 1}, "out": {"robotB.idle": 1}, "do": {"device": "robotB", "instruction": "home"}})",
       "--set",
       R"(/net/transitions/B_reset_busy={"in": {"robotB.fault": 1, "robotB.roughed": 1}, "out": {"robotB.rehome_busy": 1}, )" +
           reset + "}",
       "--set",
       R"(/net/transitions/B_reset_busy_again={"in": {"robotB.fault": 1, "robotB.rehome_busy": 1}, "out": {"robotB.rehome_busy": 1}, )" +
           reset + "}",
       "--set",
       R"(/net/transitions/B_home_busy={"in": {"robotB.rehome_busy": 1}, "out": {"robotB.roughed": 1}, "do": {"device": "robotB", "instruction": "home"}})"});
  {
    Daemon d(args, true, true, light_machining());
    auto op = d.client(kOperatorToken);
    ASSERT_EQ(wait_state(op, {"Idle"}, std::chrono::seconds(60)), "Idle") << d.stderr_text();
    auto watch = d.client(kOperatorToken);
    watch.call("events.subscribe", {{"kinds", {"device.fault"}}});
    op.call("cell.command", {{"command", "start"}});
    auto n = watch.next_notification(std::chrono::seconds(60));
    ASSERT_TRUE(n) << d.stderr_text();
    EXPECT_EQ((*n)["params"]["routed"], "following_error") << n->dump();
    ::kill(d.pid(), SIGKILL);
    ASSERT_TRUE(d.wait_exit(std::chrono::seconds(30)));
  }
  {
    Daemon d(args, true, true, light_machining());
    auto op = d.client(kOperatorToken);
    ASSERT_EQ(wait_state(op, {"Held"}, std::chrono::seconds(60)), "Held") << d.stderr_text();
    EXPECT_NE(d.stderr_text().find("resuming run 1 of light-machining: "), std::string::npos)
        << d.stderr_text();
    // Killed as the fault was seen, the recovery may have begun already; a fault token still
    // waiting means Robot B is still recovering.
    if (op.call("net.marking")["places"]["robotB.fault"] == 1) {
      EXPECT_TRUE(op.call("device.status", {{"device", "robotB"}}).value("recovering", false));
    }
    op.call("cell.command", {{"command", "unhold"}});
    ASSERT_EQ(wait_state(op, {"Complete", "Held", "Aborted"}, std::chrono::seconds(120)),
              "Complete")
        << op.call("cell.state").dump() << "\n"
        << d.stderr_text();
    EXPECT_EQ(op.call("net.marking")["places"]["fixture.done"], kWorkpieces);
  }
  const Stored j = read_journal(scratch.dir / "journal.db");
  EXPECT_EQ(j.integrity, "ok");
  for (std::size_t i = 0; i < j.events.size(); ++i)
    ASSERT_EQ(j.events[i].seq, static_cast<std::int64_t>(i + 1));
  const std::set<std::string> path = {"A_pick_raw",  "A_place_stage",  "S_to_B",
                                      "B_mill",      "B_finish",       "S_to_A",
                                      "A_pick_done", "A_place_fixture"};
  std::map<std::pair<std::string, int>, int> completed;
  int faults = 0, resets = 0, homes = 0, reset_starts_before_mill = 0;
  bool recovering = false;
  for (const auto& e : j.events) {
    if (e.kind == "device.fault") {
      ++faults;
      EXPECT_EQ(e.data["routed"], "following_error") << e.data.dump();
      recovering = true;
    }
    if (e.kind == "step.start" && e.data.value("device", "") == "robotB" && recovering) {
      // After a fault (and after the restart) Robot B's first step is its reset.
      EXPECT_EQ(e.data.value("transition", "").rfind("B_reset", 0), 0u) << e.data.dump();
      ++reset_starts_before_mill;
      recovering = false;
    }
    if (e.kind != "step.complete") continue;
    const std::string t = e.data.value("transition", "");
    if (path.contains(t)) ++completed[{t, e.data.value("workpiece", 0)}];
    if (t.rfind("B_reset", 0) == 0) ++resets;
    if (t.rfind("B_home", 0) == 0) ++homes;
  }
  EXPECT_GE(faults, 1);
  EXPECT_EQ(resets, faults);
  EXPECT_EQ(homes, faults);
  EXPECT_EQ(reset_starts_before_mill, faults);
  for (const auto& t : path)
    for (int wp = 1; wp <= kWorkpieces; ++wp)
      EXPECT_EQ((completed[{t, wp}]), 1) << t << " workpiece " << wp;
  // Robot B's own log: every milling pass of every workpiece done once, one home per fault.
  std::vector<std::string> problems;
  const auto got = device_done(scratch.dir / "robotB.log", problems);
  EXPECT_TRUE(problems.empty()) << ::testing::PrintToString(problems);
  int mills = 0, logged_homes = 0;
  for (const auto& [k, n] : got) {
    if (k.rfind("mill ", 0) == 0) mills += n;
    if (k.rfind("home ", 0) == 0) logged_homes += n;
  }
  EXPECT_EQ(mills, 2 * kWorkpieces);
  EXPECT_EQ(logged_homes, faults);
}
